"""A kinematics state shared by the robot/environment terms evaluated at one configuration.

Several constraint and objective terms (Table 2.6 of the thesis) need the
placement and Jacobian of a few frames at the same ``q`` in every iteration of
the configuration-space solver (Section 3.5.2). :class:`Kinematics` runs
pinocchio's forward kinematics once per distinct ``q`` (the cache key is
``q``'s bytes) and keeps, per frame, the placement, the world-aligned Jacobian
and that Jacobian's derivative, each computed on first request; terms may
keep their own derived quantities there too (:meth:`Kinematics.memo`), all
dropped when ``q`` changes. Give every term built for one robot the same
:class:`Kinematics` object.

Conventions: ``n = model.nv``; every joint has one degree of freedom (revolute
or prismatic, ``nq == nv``). Frame Jacobians are pinocchio's
``LOCAL_WORLD_ALIGNED`` ones: ``J = [J_lin; J_ang]`` (6, n), ``J_lin`` maps
joint velocities to the world-frame velocity of the frame's origin (m/s per
unit joint velocity), ``J_ang`` to its world-frame angular velocity (rad/s).

Returned arrays are read-only views of the cache; copy them before editing.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Hashable
from typing import Any

import numpy as np
import pinocchio as pin

from cstr.solver.errors import InputError, UnknownFrame

__all__ = ["Kinematics", "point_jacobian", "jacobian_derivative", "skew_matrices"]


def _frozen(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


def skew_matrices(vectors: np.ndarray) -> np.ndarray:
    """Cross-product matrices ``[v]x`` (..., 3, 3) of vectors (..., 3): ``[v]x w = v x w``."""
    x, y, z = vectors[..., 0], vectors[..., 1], vectors[..., 2]
    out = np.zeros(vectors.shape + (3,))
    out[..., 0, 1] = -z
    out[..., 0, 2] = y
    out[..., 1, 0] = z
    out[..., 1, 2] = -x
    out[..., 2, 0] = -y
    out[..., 2, 1] = x
    return out


def point_jacobian(jacobian: np.ndarray, offset_world: np.ndarray) -> np.ndarray:
    """Linear Jacobian of a point fixed to a frame.

    The point sits at ``p_frame + offset_world``; its velocity is
    ``v_frame + omega x offset_world = v_frame - [offset_world]x omega``.

    Args:
        jacobian: (6, n) world-aligned frame Jacobian ``[J_lin; J_ang]``.
        offset_world: (3,) offset of the point from the frame origin, in world axes (m).

    Returns:
        (3, n) world-frame linear Jacobian of the point.
    """
    return jacobian[:3] - skew_matrices(np.asarray(offset_world, dtype=float)) @ jacobian[3:]


def jacobian_derivative(jacobian: np.ndarray) -> np.ndarray:
    """Derivative of a serial chain's world-aligned point Jacobian with respect to ``q``.

    Closed form for one-DoF joints (revolute or prismatic) along the chain
    that carries the point, columns ordered root to tip (pinocchio's order).
    With ``a_k`` the angular column (the joint's world axis for a revolute
    joint, zero for a prismatic one) and ``l_k`` the linear column,

    - ``dl_j/dq_i = a_min(i,j) x l_max(i,j)`` (symmetric in ``i, j``: it is
      the second derivative of the point's position),
    - ``da_j/dq_i = a_i x a_j`` for ``i < j`` and 0 for ``i >= j``.

    Columns of joints that do not move the point are zero and stay zero.
    The formula follows from the spatial Jacobian's Lie bracket
    ``dS_j/dq_i = ad(S_i) S_j`` (``i`` an ancestor of ``j``) moved to the point.

    Args:
        jacobian: (6, n) world-aligned Jacobian ``[J_lin; J_ang]`` of the point.

    Returns:
        (6, n, n) array ``H`` with ``H[:, j, i] = dJ[:, j] / dq_i``.
    """
    n = jacobian.shape[1]
    i_le_j, i_lt_j = _triangles(n)
    # One product: rows (3i..3i+2) hold [a_i]x [J_lin | J_ang], i.e. a_i x c_j for every column.
    crossed = (
        skew_matrices(jacobian[3:].T).reshape(3 * n, 3)
        @ jacobian.reshape(2, 3, n).transpose(1, 0, 2).reshape(3, 2 * n)
    ).reshape(n, 3, 2, n)
    a_cross_l = crossed[:, :, 0, :].transpose(1, 2, 0)  # [:, j, i] = a_i x l_j
    a_cross_a = crossed[:, :, 1, :].transpose(1, 2, 0)  # [:, j, i] = a_i x a_j
    out = np.empty((6, n, n))
    out[:3] = np.where(i_le_j, a_cross_l, a_cross_l.transpose(0, 2, 1))
    out[3:] = np.where(i_lt_j, a_cross_a, 0.0)
    return out


@functools.lru_cache(maxsize=16)
def _triangles(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Masks indexed ``[j, i]``: ``i <= j`` and ``i < j``."""
    return (
        _frozen(np.tril(np.ones((n, n), dtype=bool))),
        _frozen(np.tril(np.ones((n, n), dtype=bool), -1)),
    )


class Kinematics:
    """Forward kinematics of one pinocchio model, cached for the last configuration.

    Args:
        model: a fixed-base pinocchio model whose joints all have one DoF.
        data: a ``pin.Data`` reserved for this cache (created when omitted);
            nothing else may write to it.

    Raises:
        InputError: the model has a joint with more than one DoF or ``nq != nv``.
    """

    def __init__(self, model: pin.Model, data: pin.Data | None = None) -> None:
        bad = [
            model.names[j]
            for j in range(1, model.njoints)
            if model.joints[j].nv != 1 or model.joints[j].nq != 1
        ]
        if bad:
            raise InputError(
                "robot terms support one-DoF joints (revolute or prismatic) only; "
                "joints with other types: " + ", ".join(bad)
            )
        self.model = model
        self.data = model.createData() if data is None else data
        self._oMf = self.data.oMf  # a live view of the frame placements (one lookup less)
        self.n = int(model.nv)
        self._names = {model.frames[i].name: i for i in range(len(model.frames))}
        self._key: bytes | None = None
        self._q = np.zeros(self.n)
        self._placements: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._poses: dict[int, np.ndarray] = {}
        self._jacobians: dict[int, np.ndarray] = {}
        self._derivatives: dict[int, np.ndarray] = {}
        self._memo: dict[Hashable, Any] = {}
        self.evaluations = 0

    def frame_id(self, frame: str | int) -> int:
        """Index of a frame given by name or index.

        Raises:
            UnknownFrame: no frame of that name (the error lists the frame names).
        """
        if isinstance(frame, (int, np.integer)):
            if 0 <= int(frame) < len(self.model.frames):
                return int(frame)
            raise UnknownFrame(str(frame), list(self._names))
        try:
            return self._names[frame]
        except KeyError:
            raise UnknownFrame(frame, list(self._names)) from None

    def update(self, q: np.ndarray) -> np.ndarray:
        """Run forward kinematics at ``q`` unless it is the cached configuration.

        Args:
            q: (n,) joint configuration (rad or m).

        Returns:
            The cached (n,) configuration (read-only copy of ``q``).

        Raises:
            InputError: ``q`` does not have shape (n,).
        """
        q = np.asarray(q, dtype=float)
        key = q.tobytes()
        if key == self._key:
            return self._q
        if q.shape != (self.n,):
            raise InputError(f"configuration has shape {q.shape}, expected ({self.n},)")
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        self._q = _frozen(q.copy())
        self._key = key
        self._placements.clear()
        self._poses.clear()
        self._jacobians.clear()
        self._derivatives.clear()
        self._memo.clear()
        self.evaluations += 1
        return self._q

    def _homogeneous(self, q: np.ndarray, frame: int) -> np.ndarray:
        """(4, 4) read-only ``T_world_frame`` at ``q`` (one conversion of pinocchio's SE3)."""
        self.update(q)
        cached = self._poses.get(frame)
        if cached is None:
            cached = self._poses[frame] = _frozen(self._oMf[frame].homogeneous)
        return cached

    def placement(self, q: np.ndarray, frame: int) -> tuple[np.ndarray, np.ndarray]:
        """World rotation (3, 3) and position (3,) (m) of frame ``frame`` at ``q``."""
        self.update(q)
        cached = self._placements.get(frame)
        if cached is None:
            T = self._homogeneous(q, frame)
            cached = (_frozen(T[:3, :3].copy()), _frozen(T[:3, 3].copy()))
            self._placements[frame] = cached
        return cached

    def pose(self, q: np.ndarray, frame: int) -> np.ndarray:
        """(4, 4) homogeneous transform ``T_world_frame`` at ``q`` (a new array)."""
        return self._homogeneous(q, frame).copy()

    def jacobian(self, q: np.ndarray, frame: int) -> np.ndarray:
        """(6, n) world-aligned Jacobian ``[J_lin; J_ang]`` of frame ``frame`` at ``q``."""
        self.update(q)
        cached = self._jacobians.get(frame)
        if cached is None:
            cached = _frozen(
                pin.getFrameJacobian(self.model, self.data, frame, pin.LOCAL_WORLD_ALIGNED).copy()
            )
            self._jacobians[frame] = cached
        return cached

    def jacobian_derivative(self, q: np.ndarray, frame: int) -> np.ndarray:
        """(6, n, n) derivative ``H[:, j, i] = dJ[:, j]/dq_i`` of :meth:`jacobian`.

        Computed in closed form (:func:`jacobian_derivative`). pinocchio's own
        ``getFrameKinematicHessian`` is not used: its Python binding (4.1.0)
        returns the column-major tensor buffer with C strides.
        """
        self.update(q)
        cached = self._derivatives.get(frame)
        if cached is None:
            cached = _frozen(jacobian_derivative(self.jacobian(q, frame)))
            self._derivatives[frame] = cached
        return cached
        return cached

    def placements(self, q: np.ndarray, frames: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
        """Rotations (N, 3, 3) and positions (N, 3) (m) of several frames at ``q``."""
        return self.memo(q, ("placements", frames), lambda: self._stack_placements(q, frames))

    def jacobians(self, q: np.ndarray, frames: tuple[int, ...]) -> np.ndarray:
        """World-aligned Jacobians (N, 6, n) of several frames at ``q``."""
        return self.memo(
            q,
            ("jacobians", frames),
            lambda: _frozen(np.array([self.jacobian(q, f) for f in frames])),
        )

    def memo(self, q: np.ndarray, key: Hashable, compute: Callable[[], Any]) -> Any:
        """A value derived from the kinematics at ``q``, computed once per configuration.

        Terms use it to share work between ``value`` and ``jacobian`` at one
        ``q`` (e.g. a rotation logarithm or a singular value decomposition).

        Args:
            q: (n,) configuration.
            key: identifies the quantity; include the owner (e.g. ``(term, "svd")``;
                the cache holds the key until the next configuration).
            compute: called without arguments after forward kinematics at ``q``.
        """
        self.update(q)
        try:
            return self._memo[key]
        except KeyError:
            value = self._memo[key] = compute()
            return value

    def _stack_placements(
        self, q: np.ndarray, frames: tuple[int, ...]
    ) -> tuple[np.ndarray, np.ndarray]:
        pairs = [self.placement(q, f) for f in frames]
        rotations = _frozen(np.array([r for r, _ in pairs]))
        positions = _frozen(np.array([p for _, p in pairs]))
        return rotations, positions
