"""Objectives of the configuration-space solver (thesis eq. 3.8, Section 3.5.2).

- :class:`ClosestConfiguration`: ``1/2 (q - q_ref)^T W (q - q_ref)``, ``W``
  diagonal. Eq. 3.8 minimises ``||q - q_current||``; its square has the same
  minimiser and a gradient everywhere, including at ``q_ref``.
- :class:`SmallestCartesianMotion`: ``1/2 ||p(q) - p_ref||^2 +
  1/2 w_rot ||log(R_ref^T R(q))||^2`` for one frame. The gradient
  ``(p - p_ref)^T J_lin + w_rot (R r)^T J_ang`` is exact for rotation angles
  below pi (see :mod:`cstr.solver.robot.velocity` for why no Jacobian of the
  logarithm appears).
"""

from __future__ import annotations

import numpy as np

from cstr.solver.errors import InputError
from cstr.solver.robot.kinematics import Kinematics
from cstr.solver.robot.terms import Objective
from cstr.solver.robot.velocity import rotation_error

__all__ = ["ClosestConfiguration", "SmallestCartesianMotion"]


class ClosestConfiguration(Objective):
    """``1/2 (q - q_ref)^T diag(weights) (q - q_ref)`` (eq. 3.8).

    Args:
        q_ref: (n,) reference configuration (usually the current one).
        weights: (n,) or scalar non-negative joint weights (1 when omitted).
        name: the name reported for the objective.

    Raises:
        InputError: wrong shapes or a negative weight.
    """

    def __init__(
        self,
        q_ref: np.ndarray,
        weights: np.ndarray | float | None = None,
        name: str = "closest_configuration",
    ) -> None:
        self.q_ref = np.array(q_ref, dtype=float)
        if self.q_ref.ndim != 1:
            raise InputError(f"q_ref has shape {self.q_ref.shape}, expected (n,)")
        n = self.q_ref.size
        w = np.ones(n) if weights is None else np.asarray(weights, dtype=float)
        w = np.broadcast_to(w, (n,)).copy() if w.ndim == 0 else w
        if w.shape != (n,) or np.any(~(w >= 0)):
            raise InputError(f"weights must be {n} non-negative numbers")
        self.weights = w
        self.name = name

    def value(self, q: np.ndarray) -> float:
        """The weighted squared distance / 2 (rad^2 or m^2)."""
        d = np.asarray(q, dtype=float) - self.q_ref
        return 0.5 * float(d @ (self.weights * d))

    def gradient(self, q: np.ndarray) -> np.ndarray:
        """``W (q - q_ref)``: (n,)."""
        return self.weights * (np.asarray(q, dtype=float) - self.q_ref)


class SmallestCartesianMotion(Objective):
    """Keep a frame close to a reference pose.

    Args:
        kinematics: the robot's shared kinematics state.
        frame: the frame's name or index.
        reference: (4, 4) reference pose ``T_world_ref`` of the frame.
        rotation_weight: ``w_rot`` (m^2/rad^2), >= 0; 0 (the default) counts
            the position only.
        name: the name reported for the objective.

    Raises:
        InputError: a reference that is not (4, 4) or a negative weight.
        UnknownFrame: ``frame`` is not a frame of the model.
    """

    def __init__(
        self,
        kinematics: Kinematics,
        frame: str | int,
        reference: np.ndarray,
        rotation_weight: float = 0.0,
        name: str | None = None,
    ) -> None:
        reference = np.asarray(reference, dtype=float)
        if reference.shape != (4, 4):
            raise InputError(f"reference pose has shape {reference.shape}, expected (4, 4)")
        if not rotation_weight >= 0:
            raise InputError(f"rotation weight must be >= 0, got {rotation_weight}")
        self.kinematics = kinematics
        self.frame = kinematics.frame_id(frame)
        self.rotation_ref = reference[:3, :3].copy()
        self.position_ref = reference[:3, 3].copy()
        self.rotation_weight = float(rotation_weight)
        self.name = name or f"smallest_motion({kinematics.model.frames[self.frame].name})"

    def value(self, q: np.ndarray) -> float:
        """The cost at ``q`` (m^2)."""
        rotation, position = self.kinematics.placement(q, self.frame)
        d = position - self.position_ref
        cost = 0.5 * float(d @ d)
        if self.rotation_weight:
            r = rotation_error(self.rotation_ref, rotation)
            cost += 0.5 * self.rotation_weight * float(r @ r)
        return cost

    def gradient(self, q: np.ndarray) -> np.ndarray:
        """Gradient of the cost (n,)."""
        rotation, position = self.kinematics.placement(q, self.frame)
        jac = self.kinematics.jacobian(q, self.frame)
        grad = (position - self.position_ref) @ jac[:3]
        if self.rotation_weight:
            r = rotation_error(self.rotation_ref, rotation)
            grad = grad + self.rotation_weight * (rotation @ r) @ jac[3:]
        return grad
