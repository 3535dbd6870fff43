"""Inverse-kinematics targets: which parts of a frame's pose are constrained.

A :class:`PoseTarget` constrains a robot frame's position, its orientation
(all of it, or only the direction of one tool axis), or both. The IK solver
(:mod:`cstr.solver.robot.ik`) asks the target for a residual ``e(q)`` and its
Jacobian from the frame's placement and world-aligned frame Jacobian; it is
the goal ``g(FK(q)) = 0`` of the configuration-space formulation (thesis
Section 3.5.2, eq. 3.8), written for one frame.

Residual rows, all in the world frame:

- position: ``p(q) - p_target`` (m), Jacobian the linear rows of ``J``;
- full rotation: ``log(R(q) R_target^T)`` (rad), Jacobian the angular rows of
  ``J``. The rotation Jacobian's ``Jl^-1(phi)`` factor is left out: it is the
  identity at the solution (so Newton steps stay quadratic) and
  ``Jl^-T(phi) phi = phi`` makes ``J^T e`` the exact gradient of ``|e|^2 / 2``;
- axis: ``a(q) - d`` with ``a(q) = R(q) a_frame`` the tool axis and ``d`` the
  target direction (both unit), Jacobian ``-[a]x J_angular``; the rotation
  about the axis is left free. Its zero is only at ``a = d`` (``a = -d`` is a
  maximum of ``|e|``, which a cross-product residual would not give).

The reported errors are the position distance (m) and the rotation angle
(rad): the angle of ``R(q) R_target^T``, or the angle between ``a(q)`` and
``d`` (``2 asin(|a - d| / 2)``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Literal

import numpy as np
import pinocchio as pin

from cstr.solver.errors import InputError

__all__ = ["AXES", "PoseTarget", "Residual", "as_target"]

#: Names of the frame axes an axis target may align, as unit vectors in the frame.
AXES: dict[str, np.ndarray] = {
    "x": np.array([1.0, 0.0, 0.0]),
    "y": np.array([0.0, 1.0, 0.0]),
    "z": np.array([0.0, 0.0, 1.0]),
}

_ROTATIONS = ("full", "axis", "none")
_EYE3 = np.eye(3)
_EYE3.setflags(write=False)

#: ``residual(oMf, J) -> (e, J_e)``: ``oMf`` the frame's placement (pin.SE3),
#: ``J`` its (6, n) world-aligned Jacobian; ``e`` is (m,), ``J_e`` is (m, n).
Residual = Callable[[pin.SE3, np.ndarray], tuple[np.ndarray, np.ndarray]]


def _sq(v: np.ndarray) -> float:
    return float(v @ v)


def _is_rotation(R: np.ndarray, tol: float = 1e-6) -> bool:
    """Whether the (3, 3) ``R`` is orthonormal with determinant +1 (within ``tol``).

    The largest entry of ``|R^T R - I|`` is computed in floats; within 10 % of
    ``tol`` numpy's product decides (the two may differ in the last bits). ``R``
    must be finite (:func:`_check_pose` tests that first).
    """
    (a, b, c), (d, e, f), (g, h, i) = R.tolist()
    worst = max(
        abs(a * a + d * d + g * g - 1.0),
        abs(b * b + e * e + h * h - 1.0),
        abs(c * c + f * f + i * i - 1.0),
        abs(a * b + d * e + g * h),
        abs(a * c + d * f + g * i),
        abs(b * c + e * f + h * i),
    )
    if not worst <= 0.9 * tol and (worst > 1.1 * tol or float(np.abs(R.T @ R - _EYE3).max()) > tol):
        return False
    # the triple product, not np.linalg.det: LAPACK's LU in OpenBLAS wakes its worker
    # threads, which then spin and steal the CPU from the solve (and from other threads)
    return a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g) > 0.0


def _finite(T: np.ndarray) -> bool:
    """Whether every entry of ``T`` is finite (a float sum first; numpy if it overflows)."""
    return math.isfinite(sum(map(sum, T.tolist()))) or bool(np.isfinite(T).all())


def _check_pose(T: np.ndarray, rotation: bool = True) -> None:
    """Raise InputError unless ``T`` is a finite (4, 4) matrix (with a rotation block).

    Args:
        T: the target pose.
        rotation: also require ``T[:3, :3]`` to be a rotation (a full-pose target).
    """
    if T.shape != (4, 4) or not _finite(T):
        raise InputError(f"target pose must be a finite (4, 4) matrix, got shape {T.shape}")
    if rotation and not _is_rotation(T[:3, :3]):
        raise InputError("target pose rotation is not a rotation matrix")


def _unit(vector: np.ndarray, name: str) -> np.ndarray:
    norm = float(np.linalg.norm(vector))
    if not np.isfinite(norm) or norm < 1e-12:
        raise InputError(f"{name} must be a finite non-zero 3-vector, got {vector.tolist()}")
    return vector / norm


class PoseTarget:
    """Constraints on one frame's pose: position, rotation (full, one axis) or both.

    Args:
        T_world_target: (4, 4) homogeneous target pose in the world (model) frame,
            translation in metres. For ``rotation="axis"`` only its rotation's
            column of the same axis (the target direction ``d = R_target a``) is
            used; for ``rotation="none"`` its rotation is ignored.
        position: Whether the frame origin must reach the target position.
        rotation: ``"full"`` (the whole orientation), ``"axis"`` (the frame axis
            ``axis`` parallel to the target's, the rotation about it free) or
            ``"none"`` (orientation free).
        axis: For ``rotation="axis"``: ``"x"``, ``"y"``, ``"z"`` or a (3,) vector in
            the frame; the target direction is the same axis of ``T_world_target``.
        direction: Optional (3,) world direction for the axis instead of the
            target rotation's axis.

    Raises:
        InputError: Malformed pose, unknown ``rotation`` or ``axis``, or a target
            that constrains nothing.
    """

    __slots__ = ("T_world_target", "position", "rotation", "axis_frame", "direction")

    def __init__(
        self,
        T_world_target: np.ndarray,
        position: bool = True,
        rotation: Literal["full", "axis", "none"] = "full",
        axis: str | np.ndarray = "z",
        direction: np.ndarray | None = None,
    ) -> None:
        T = np.array(T_world_target, dtype=float)
        _check_pose(T, rotation == "full")
        R = T[:3, :3]
        if rotation not in _ROTATIONS:
            raise InputError(f"unknown rotation '{rotation}'; available: " + ", ".join(_ROTATIONS))
        if not position and rotation == "none":
            raise InputError("the target constrains nothing (position=False, rotation='none')")
        if isinstance(axis, str):
            if axis not in AXES:
                raise InputError(f"unknown axis '{axis}'; available: " + ", ".join(AXES))
            axis_frame = AXES[axis]
        else:
            axis_frame = _unit(np.asarray(axis, dtype=float).reshape(3), "axis")
        if direction is None:
            target_direction = R @ axis_frame
            if rotation == "axis":
                target_direction = _unit(target_direction, "target axis direction")
        else:
            target_direction = _unit(np.asarray(direction, dtype=float).reshape(3), "direction")
        T.setflags(write=False)
        axis_frame = axis_frame.copy()
        axis_frame.setflags(write=False)
        target_direction.setflags(write=False)
        self.T_world_target = T
        self.position = bool(position)
        self.rotation = rotation
        self.axis_frame = axis_frame
        self.direction = target_direction

    def __repr__(self) -> str:
        p = np.round(self.T_world_target[:3, 3], 6).tolist()
        return f"PoseTarget(p={p}, position={self.position}, rotation={self.rotation!r})"

    @property
    def rows(self) -> int:
        """Number of residual rows ``m`` (3 per constrained part)."""
        return 3 * (int(self.position) + int(self.rotation != "none"))

    def errors(self, T_world_frame: np.ndarray) -> tuple[float, float]:
        """Position and rotation error of a frame pose against the target.

        Args:
            T_world_frame: (4, 4) frame pose in the world frame.

        Returns:
            ``(position_error, rotation_error)``: distance (m) of the origins if
            the position is constrained, else 0; rotation angle (rad) between the
            orientations (``"full"``) or between the axis and the target
            direction (``"axis"``), else 0.
        """
        T = np.asarray(T_world_frame, dtype=float)
        d = T[:3, 3] - self.T_world_target[:3, 3]
        position_error = math.sqrt(d @ d) if self.position else 0.0
        if self.rotation == "full":
            phi = pin.log3(T[:3, :3] @ self.T_world_target[:3, :3].T)
            rotation_error = math.sqrt(phi @ phi)
        elif self.rotation == "axis":
            a = T[:3, :3] @ self.axis_frame
            rotation_error = 2.0 * math.asin(min(1.0, 0.5 * math.sqrt(_sq(a - self.direction))))
        else:
            rotation_error = 0.0
        return position_error, rotation_error

    def residual(self) -> tuple[Residual, slice, slice]:
        """The residual function and where its position and rotation rows are.

        Returns:
            ``(residual, position_rows, rotation_rows)``: ``residual(oMf, J)`` gives
            ``(e, J_e)`` (module docstring), the slices select the position and
            rotation rows of ``e`` (empty when not constrained).
        """
        p_target = self.T_world_target[:3, 3].copy()
        R_target_T = self.T_world_target[:3, :3].T.copy()
        log3 = pin.log3
        position, rotation = self.position, self.rotation
        if rotation == "full" and position:

            def residual(oMf: pin.SE3, J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
                e = np.empty(6)
                e[:3] = oMf.translation - p_target
                e[3:] = log3(oMf.rotation @ R_target_T)
                return e, J

            return residual, slice(0, 3), slice(3, 6)
        if rotation == "full":

            def residual(oMf: pin.SE3, J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
                return log3(oMf.rotation @ R_target_T), J[3:]

            return residual, slice(0, 0), slice(0, 3)
        if rotation == "none":

            def residual(oMf: pin.SE3, J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
                return oMf.translation - p_target, J[:3]

            return residual, slice(0, 3), slice(3, 3)
        axis_frame = self.axis_frame.copy()
        direction = self.direction.copy()
        skew = pin.skew
        if position:

            def residual(oMf: pin.SE3, J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
                a = oMf.rotation @ axis_frame
                e = np.empty(6)
                e[:3] = oMf.translation - p_target
                e[3:] = a - direction
                Je = np.empty_like(J)
                Je[:3] = J[:3]
                np.matmul(skew(-a), J[3:], out=Je[3:])
                return e, Je

            return residual, slice(0, 3), slice(3, 6)

        def residual(oMf: pin.SE3, J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            a = oMf.rotation @ axis_frame
            return a - direction, skew(-a) @ J[3:]

        return residual, slice(0, 0), slice(0, 3)


def as_target(target: PoseTarget | np.ndarray) -> PoseTarget:
    """A :class:`PoseTarget` from itself or from a (4, 4) pose (full pose target)."""
    if isinstance(target, PoseTarget):
        return target
    return PoseTarget(np.asarray(target, dtype=float))
