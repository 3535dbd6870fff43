"""The robot/environment terms of thesis Section 2.5 and Table 2.6, in one import.

Each concept lives in its own module; this one gathers their public names for
the configuration-space solver:

- :mod:`~cstr.solver.robot.kinematics`: :class:`Kinematics`, the per-``q``
  cache of placements, Jacobians and Jacobian derivatives that every term of
  one robot shares.
- :mod:`~cstr.solver.robot.terms`: the bases :class:`Term`
  (``lower <= g(q) <= upper``) and :class:`Objective` (``f(q)``).
- :mod:`~cstr.solver.robot.limits`: joint position and velocity limits (eq. 2.4).
- :mod:`~cstr.solver.robot.velocity`: Cartesian velocity limit of a frame (eq. 2.4).
- :mod:`~cstr.solver.robot.zones`: whole-body zones with their own speed limits (Fig. 2.4).
- :mod:`~cstr.solver.robot.manipulability`: Yoshikawa's measure (Section 2.5.4).
- :mod:`~cstr.solver.robot.objectives`: closest configuration (eq. 3.8) and
  smallest Cartesian motion.

Collision distances (eq. 2.3) are in their own module, written separately.
"""

from __future__ import annotations

from cstr.solver.robot.kinematics import Kinematics, jacobian_derivative, point_jacobian
from cstr.solver.robot.limits import JointLimits, JointVelocityLimits
from cstr.solver.robot.manipulability import (
    MANIPULABILITY_FORMS,
    ManipulabilityObjective,
    MinManipulability,
    manipulability,
    manipulability_gradient,
)
from cstr.solver.robot.objectives import ClosestConfiguration, SmallestCartesianMotion
from cstr.solver.robot.terms import Objective, Term, WeightedSum
from cstr.solver.robot.velocity import CartesianVelocityLimit, rotation_error
from cstr.solver.robot.zones import (
    BoxZone,
    MonitoredPoint,
    SphereZone,
    WholeBodyZones,
    Zone,
    body_origins,
)

__all__ = [
    "Kinematics",
    "jacobian_derivative",
    "point_jacobian",
    "Term",
    "Objective",
    "WeightedSum",
    "JointLimits",
    "JointVelocityLimits",
    "CartesianVelocityLimit",
    "rotation_error",
    "MonitoredPoint",
    "SphereZone",
    "BoxZone",
    "Zone",
    "WholeBodyZones",
    "body_origins",
    "manipulability",
    "manipulability_gradient",
    "ManipulabilityObjective",
    "MinManipulability",
    "MANIPULABILITY_FORMS",
    "ClosestConfiguration",
    "SmallestCartesianMotion",
]
