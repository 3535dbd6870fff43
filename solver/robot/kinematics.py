"""A kinematics state shared by the robot/environment terms evaluated at one configuration.

Several constraint and objective terms (Table 2.6 of the thesis) need the
placement and Jacobian of a few frames at the same ``q`` in every iteration of
the configuration-space solver (Section 3.5.2). :class:`Kinematics` runs
pinocchio's forward kinematics once per distinct ``q`` (the cache key is
``q``'s bytes) and keeps, per frame, the placement, the world-aligned Jacobian
and that Jacobian's derivative, each computed on first request. Give every
term built for one robot the same :class:`Kinematics` object.

Conventions: ``n = model.nv``; every joint has one degree of freedom (revolute
or prismatic, ``nq == nv``). Frame Jacobians are pinocchio's
``LOCAL_WORLD_ALIGNED`` ones: ``J = [J_lin; J_ang]`` (6, n), ``J_lin`` maps
joint velocities to the world-frame velocity of the frame's origin (m/s per
unit joint velocity), ``J_ang`` to its world-frame angular velocity (rad/s).

Returned arrays are read-only views of the cache; copy them before editing.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from cstr.solver.errors import InputError, UnknownFrame

__all__ = ["Kinematics", "point_jacobian", "jacobian_derivative"]


def _frozen(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


def point_jacobian(jacobian: np.ndarray, offset_world: np.ndarray) -> np.ndarray:
    """Linear Jacobian of a point fixed to a frame.

    The point sits at ``p_frame + offset_world``; its velocity is
    ``v_frame + omega x offset_world``.

    Args:
        jacobian: (6, n) world-aligned frame Jacobian ``[J_lin; J_ang]``.
        offset_world: (3,) offset of the point from the frame origin, in world axes (m).

    Returns:
        (3, n) world-frame linear Jacobian of the point.
    """
    ang = jacobian[3:]
    return jacobian[:3] + np.cross(ang.T, offset_world).T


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
    lin = jacobian[:3].T  # (n, 3)
    ang = jacobian[3:].T
    n = lin.shape[0]
    # a_i x l_j for every pair, then pick the (min, max) ordering.
    a_cross_l = np.cross(ang[:, None, :], lin[None, :, :])  # [i, j] = a_i x l_j
    upper = np.triu(np.ones((n, n), dtype=bool))  # i <= j
    d_lin = np.where(upper[:, :, None], a_cross_l, a_cross_l.transpose(1, 0, 2))  # [i, j]
    strict = np.triu(np.ones((n, n), dtype=bool), 1)
    d_ang = np.cross(ang[:, None, :], ang[None, :, :]) * strict[:, :, None]  # [i, j]
    out = np.empty((6, n, n))
    out[:3] = d_lin.transpose(2, 1, 0)
    out[3:] = d_ang.transpose(2, 1, 0)
    return out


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
        self.n = int(model.nv)
        self._names = {model.frames[i].name: i for i in range(len(model.frames))}
        self._key: bytes | None = None
        self._q = np.zeros(self.n)
        self._placements: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._jacobians: dict[int, np.ndarray] = {}
        self._derivatives: dict[int, np.ndarray] = {}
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
        self._jacobians.clear()
        self._derivatives.clear()
        self.evaluations += 1
        return self._q

    def placement(self, q: np.ndarray, frame: int) -> tuple[np.ndarray, np.ndarray]:
        """World rotation (3, 3) and position (3,) (m) of frame ``frame`` at ``q``."""
        self.update(q)
        cached = self._placements.get(frame)
        if cached is None:
            oMf = self.data.oMf[frame]
            cached = (_frozen(oMf.rotation.copy()), _frozen(oMf.translation.copy()))
            self._placements[frame] = cached
        return cached

    def pose(self, q: np.ndarray, frame: int) -> np.ndarray:
        """(4, 4) homogeneous transform ``T_world_frame`` at ``q``."""
        rotation, position = self.placement(q, frame)
        pose = np.eye(4)
        pose[:3, :3] = rotation
        pose[:3, 3] = position
        return pose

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
