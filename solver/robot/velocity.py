"""Cartesian velocity limit of a robot frame over one control period (eq. 2.4, Table 2.6).

``|x_dot| <= v`` over a control period ``dt`` becomes, around the frame's pose
at the previous configuration ``q_prev``,

- linear: ``||p(q) - p(q_prev)|| <= v dt``,
- angular (optional): ``||log(R(q_prev)^T R(q))|| <= omega dt``.

Each row is written squared, ``g = ||.||^2 <= (v dt)^2``: a norm has no
derivative at ``q = q_prev``, where the solver starts, and its square does.
The gradients are exact. For the angular row, with ``r = log(R_prev^T R(q))``
(rad, ``||r|| < pi``) and ``J_ang`` the world angular Jacobian,
``d||r||^2/dq = 2 r^T J_r^{-1}(r) R^T J_ang = 2 (R r)^T J_ang`` because ``r``
is an eigenvector of the inverse right Jacobian of SO(3) with eigenvalue 1
(``r^T J_r^{-1}(r) = r^T``), so no Jacobian of the logarithm is formed.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from cstr.solver.errors import InputError
from cstr.solver.robot.kinematics import Kinematics
from cstr.solver.robot.terms import Term

__all__ = ["CartesianVelocityLimit", "rotation_error"]


def rotation_error(rotation_ref: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """``log(R_ref^T R)`` as a rotation vector (3,) (rad), in the axes of ``R``.

    Args:
        rotation_ref: (3, 3) reference rotation ``R_world_ref``.
        rotation: (3, 3) rotation ``R_world_frame``.
    """
    return pin.log3(rotation_ref.T @ rotation)


class CartesianVelocityLimit(Term):
    """Linear (and optionally angular) speed limit of one frame over a control period.

    Rows: ``||p(q) - p(q_prev)||^2`` if ``linear`` is given, then
    ``||log(R_prev^T R(q))||^2`` if ``angular`` is given; bounds
    ``-inf <= g <= (limit * dt)^2``.

    Args:
        kinematics: the robot's shared kinematics state.
        frame: the frame's name or index.
        q_prev: (n,) configuration at the start of the control period.
        dt: control period (s), > 0.
        linear: linear speed limit of the frame origin (m/s), or None.
        angular: angular speed limit of the frame (rad/s), or None.
        name: the name reported for the term.

    Raises:
        InputError: neither limit given, a limit that is negative, or ``dt <= 0``.
        UnknownFrame: ``frame`` is not a frame of the model.
    """

    def __init__(
        self,
        kinematics: Kinematics,
        frame: str | int,
        q_prev: np.ndarray,
        dt: float,
        linear: float | None = None,
        angular: float | None = None,
        name: str | None = None,
    ) -> None:
        if linear is None and angular is None:
            raise InputError("a Cartesian velocity limit needs a linear or an angular limit")
        for label, limit in (("linear", linear), ("angular", angular)):
            if limit is not None and not limit >= 0:
                raise InputError(f"{label} speed limit must be >= 0, got {limit}")
        if not dt > 0:
            raise InputError(f"control period dt must be positive, got {dt}")
        self.kinematics = kinematics
        self.frame = kinematics.frame_id(frame)
        self.linear = linear
        self.angular = angular
        self.dt = float(dt)
        self.name = name or f"cartesian_velocity({kinematics.model.frames[self.frame].name})"
        limits = [limit for limit in (linear, angular) if limit is not None]
        self._rows = [k for k, limit in enumerate((linear, angular)) if limit is not None]
        self.size = len(limits)
        self.lower = np.full(self.size, -np.inf)
        self.upper = (np.asarray(limits, dtype=float) * self.dt) ** 2
        self.set_previous(q_prev)

    def set_previous(self, q_prev: np.ndarray) -> None:
        """Start a new control period at ``q_prev`` (n,)."""
        rotation, position = self.kinematics.placement(q_prev, self.frame)
        self.q_prev = np.array(q_prev, dtype=float)
        self.rotation_prev = rotation.copy()
        self.position_prev = position.copy()

    def _error(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(p(q) - p_prev, R(q) log(R_prev^T R(q)))``, once per ``q``."""

        def compute() -> tuple[np.ndarray, np.ndarray]:
            rotation, position = self.kinematics.placement(q, self.frame)
            r_world = (
                rotation @ rotation_error(self.rotation_prev, rotation)
                if self.angular is not None
                else np.zeros(3)
            )
            return position - self.position_prev, r_world

        return self.kinematics.memo(q, (self, "error"), compute)

    def value(self, q: np.ndarray) -> np.ndarray:
        """Squared linear displacement (m^2) and/or squared rotation angle (rad^2): (size,)."""
        delta, r_world = self._error(q)
        both = np.array([delta @ delta, r_world @ r_world])
        return both[self._rows]

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """(size, n) exact gradients of the rows (see the module docstring)."""
        delta, r_world = self._error(q)
        jac = self.kinematics.jacobian(q, self.frame)
        if self.size == 2:
            return 2.0 * np.array([delta @ jac[:3], r_world @ jac[3:]])
        if self.linear is not None:
            return 2.0 * (delta @ jac[:3])[None, :]
        return 2.0 * (r_world @ jac[3:])[None, :]
