"""Joint position and joint velocity limits (thesis Section 2.5.2, eq. 2.4, Table 2.6).

Both are box bounds on ``q``: give :meth:`JointLimits.bounds` (or
:meth:`JointVelocityLimits.bounds`) to the solver as its variable bounds
(NLopt ``set_lower_bounds``/``set_upper_bounds``); the term form
``g(q) = q`` reports violations like any other :class:`~cstr.solver.robot.terms.Term`.

A joint velocity limit ``|q_dot| <= v_max`` over one control period ``dt``
becomes ``|q - q_prev| <= v_max * dt`` around the previous configuration
``q_prev``; its box is intersected with the joint limits.
"""

from __future__ import annotations

import numpy as np

from cstr.solver.errors import InputError
from cstr.solver.robot.kinematics import Kinematics
from cstr.solver.robot.terms import Term

__all__ = ["JointLimits", "JointVelocityLimits"]


def _vector(value: np.ndarray | float, n: int, what: str) -> np.ndarray:
    """``value`` as a fresh (n,) float array; a scalar is repeated."""
    array = np.asarray(value, dtype=float)
    if array.ndim == 0:
        array = np.full(n, float(array))
    if array.shape != (n,):
        raise InputError(f"{what} has shape {array.shape}, expected ({n},)")
    return array.copy()


class _Box(Term):
    """``lower <= q <= upper``; identity Jacobian."""

    def __init__(self, kinematics: Kinematics, lower: np.ndarray, upper: np.ndarray) -> None:
        self.kinematics = kinematics
        self.size = kinematics.n
        self.lower = lower
        self.upper = upper
        self._identity = np.eye(self.size)
        self._identity.flags.writeable = False

    def value(self, q: np.ndarray) -> np.ndarray:
        """``g(q) = q``: (n,)."""
        return np.array(q, dtype=float)

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """Identity (n, n)."""
        return self._identity

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Box bounds ``(lower, upper)`` on ``q`` (each (n,)) for the solver."""
        return self.lower.copy(), self.upper.copy()


class JointLimits(_Box):
    """Joint position limits ``q_min <= q <= q_max`` (eq. 2.4, first row; always on).

    Args:
        kinematics: the robot's shared kinematics state.
        lower: (n,) lower limits (rad or m); the model's when omitted.
        upper: (n,) upper limits; the model's when omitted.
        name: the name reported for the term.

    Raises:
        InputError: wrong shapes or ``lower > upper`` for a joint.
    """

    def __init__(
        self,
        kinematics: Kinematics,
        lower: np.ndarray | None = None,
        upper: np.ndarray | None = None,
        name: str = "joint_limits",
    ) -> None:
        model = kinematics.model
        n = kinematics.n
        lo = _vector(model.lowerPositionLimit if lower is None else lower, n, "lower")
        hi = _vector(model.upperPositionLimit if upper is None else upper, n, "upper")
        if np.any(lo > hi):
            bad = [model.names[int(j) + 1] for j in np.flatnonzero(lo > hi)]
            raise InputError("joint lower limit above upper limit for " + ", ".join(bad))
        super().__init__(kinematics, lo, hi)
        self.name = name


class JointVelocityLimits(_Box):
    """``|q - q_prev| <= v_max * dt`` within the joint limits (eq. 2.4, second row).

    ``lower = max(q_min, q_prev - v_max dt)``, ``upper = min(q_max, q_prev + v_max dt)``.

    Args:
        kinematics: the robot's shared kinematics state.
        q_prev: (n,) configuration at the start of the control period.
        dt: control period (s), > 0.
        velocity: (n,) or scalar joint speed limits (rad/s or m/s); the
            model's ``velocityLimit`` when omitted.
        limits: the joint limits to intersect with (the model's when omitted).
        name: the name reported for the term.

    Raises:
        InputError: ``dt <= 0``, a speed limit that is not positive, wrong
            shapes, or ``q_prev`` so far outside the joint limits that the
            box is empty for some joint.
    """

    def __init__(
        self,
        kinematics: Kinematics,
        q_prev: np.ndarray,
        dt: float,
        velocity: np.ndarray | float | None = None,
        limits: JointLimits | None = None,
        name: str = "joint_velocity_limits",
    ) -> None:
        n = kinematics.n
        if not dt > 0:
            raise InputError(f"control period dt must be positive, got {dt}")
        default = kinematics.model.velocityLimit
        speed = _vector(default if velocity is None else velocity, n, "velocity")
        if np.any(~(speed > 0)):
            bad = [kinematics.model.names[int(j) + 1] for j in np.flatnonzero(~(speed > 0))]
            raise InputError("joint speed limits must be positive; not for " + ", ".join(bad))
        self.limits = JointLimits(kinematics) if limits is None else limits
        self.velocity = speed
        self.dt = float(dt)
        super().__init__(kinematics, np.empty(n), np.empty(n))
        self.name = name
        self.set_previous(q_prev)

    def set_previous(self, q_prev: np.ndarray) -> None:
        """Move the box to a new start configuration ``q_prev`` (n,) (next control period)."""
        q_prev = _vector(q_prev, self.size, "q_prev")
        step = self.velocity * self.dt
        lo = np.maximum(self.limits.lower, q_prev - step)
        hi = np.minimum(self.limits.upper, q_prev + step)
        if np.any(lo > hi):
            bad = [self.kinematics.model.names[int(j) + 1] for j in np.flatnonzero(lo > hi)]
            raise InputError(
                "previous configuration is outside the joint limits by more than one "
                "control period of motion for " + ", ".join(bad)
            )
        self.q_prev = q_prev
        self.lower = lo
        self.upper = hi
