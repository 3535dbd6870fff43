"""Closed-form inverse kinematics of UR-type 6R arms and SRS 7R arms.

The thesis' hybrid seed (Section 3.6, Algorithm 4) calls an iterative IK,
which Section 4.7.3 names as the largest part of the hybrid time and
suggests replacing by an analytical one. This module gives closed forms for
the two arm structures it finds in a pinocchio model's geometry (never from
the robot's name), with the kinematics written as a product of exponentials
at the reference configuration ``q_ref`` (free joints 0, locked joints at
their value)::

    T(q) = exp(xi_1 q_1) ... exp(xi_m q_m) T_ref,

``xi_i`` the screw of free joint ``i`` (unit axis ``h_i`` through point
``p_i``, world frame, at ``q_ref``) and ``T_ref`` the frame's pose there, so a
fixed transform after the last joint (a tool frame) is part of ``T_ref``.

- ``"ur6"``: six revolute joints, axes 2, 3, 4 parallel (direction ``u``),
  axes 5 and 6 meeting in a point ``W`` (the wrist of the UR arms), axis 1
  not parallel to ``u``. The point ``W`` is fixed by joints 5 and 6, so its
  target ``W_d`` gives joint 1 from ``u . W`` (invariant under 2-4); the
  orientation gives joint 5 from ``u^T R`` and then joint 6; the planar
  2-link 2-3 gives joints 2 and 3 from a point of axis 4, and joint 4 closes
  the sum of the parallel rotations: up to 8 solutions, all found.
- ``"srs7"``: seven revolute joints, axes 1-3 meeting in the shoulder ``S``,
  axes 5-7 in the wrist ``W``, axis 4 (the elbow) through neither. The
  elbow angle follows from ``|W_d - S|``; the shoulder rotation is then
  defined up to a turn about ``S W_d``, the *arm angle* ``psi``: the angle,
  about ``S W_d``, of the elbow point (a point of axis 4) from a reference
  direction. For each ``psi`` the shoulder and wrist rotations are split into
  their three joint angles: up to 8 solutions per arm angle.

Every subproblem is one of Paden-Kahan's: the rotation of a vector about an
axis onto another (subproblem 1) and ``h . Rot(k, theta) p = d``
(subproblem 4; the distance subproblem 3 is of this form). Solutions are
mapped into the joint limits (joints with ranges over 2 pi: the
representative nearest the seed) and every returned solution is checked by
pinocchio's forward kinematics to :data:`VERIFY_TOLERANCE`.
"""

from __future__ import annotations

import math
from typing import Literal, NamedTuple

import numpy as np
import pinocchio as pin

from cstr.solver.errors import InputError, UnknownFrame

__all__ = [
    "GEOMETRY_TOLERANCE",
    "VERIFY_TOLERANCE",
    "AnalyticIK",
    "AnalyticSolutions",
    "ChainGeometry",
    "analytic_ik",
    "chain_geometry",
]

#: Axes within this (unit-vector cross product, or line distance in m) are parallel/meeting.
GEOMETRY_TOLERANCE = 1e-9
#: Largest position (m) and rotation (rad) error of a returned solution, by pinocchio FK.
VERIFY_TOLERANCE = 1e-9

_TWO_PI = 2.0 * math.pi
_MARGINAL = 1e-6  # |cos| within this of 1: a solution may be lost to round-off (not certain)
_CLIP = 1e-9  # |cos| up to 1 + this is taken as 1
_DEGENERATE = 1e-9  # amplitudes below this: the angle is free or undefined
_WRAPS = np.arange(-2, 3) * _TWO_PI  # 2 pi shifts tried when mapping into the limits
_ARM_ANGLES = 36  # arm angles tried (evenly around the circle) when the seed's fails


class ChainGeometry(NamedTuple):
    """The free joints of a frame's chain in the product-of-exponentials form.

    Attributes:
        joints: (m,) configuration indices of the free chain joints, base to tip.
        axes: (m, 3) unit joint axes in the world frame at ``q_ref``.
        points: (m, 3) a point of each axis (the closest to the world origin), m.
        T_ref: (4, 4) the frame's world pose at ``q_ref``.
        q_ref: (n,) the reference configuration: 0 for the free joints, the
            locked value (``lower == upper``) for the others.
    """

    joints: np.ndarray
    axes: np.ndarray
    points: np.ndarray
    T_ref: np.ndarray
    q_ref: np.ndarray


class AnalyticSolutions(NamedTuple):
    """Outcome of a closed-form solve.

    Attributes:
        q: (k, n) verified solutions within the limits, nearest to the seed first
            (off-chain joints at the seed's values); ``k`` may be 0.
        certain: True when no solution within the limits can be missing
            (``"ur6"`` away from round-off margins; ``"srs7"`` only when the wrist
            is out of the elbow's reach). False means a numerical IK may still
            find one.
        candidates: (j, n) solutions of the closed form before the limit and FK
            checks (for diagnosis and for seeding a numerical refinement).
    """

    q: np.ndarray
    certain: bool
    candidates: np.ndarray


# ------------------------------------------------------------------ geometry


def _frame_id(model: pin.Model, frame: int | str) -> int:
    names = [f.name for f in model.frames]
    if isinstance(frame, str):
        if frame not in names:
            raise UnknownFrame(frame, names)
        return model.getFrameId(frame)
    fid = int(frame)
    if not 0 <= fid < len(names):
        raise UnknownFrame(str(frame), names)
    return fid


def chain_geometry(
    model: pin.Model,
    frame: int | str,
    lower: np.ndarray | None = None,
    upper: np.ndarray | None = None,
) -> ChainGeometry | None:
    """Axes and points of the free revolute joints between the root and ``frame``.

    Joints with ``lower == upper`` are locked (part of the fixed geometry).

    Args:
        model: Pinocchio model with ``nq == nv``.
        frame: Frame id or name.
        lower: (n,) lower limits (the model's by default).
        upper: (n,) upper limits.

    Returns:
        The :class:`ChainGeometry`, or None when a free chain joint is not a
        1-DoF revolute joint with a unit axis.

    Raises:
        UnknownFrame: ``frame`` is not a frame of ``model``.
        InputError: limits of the wrong size or a model with ``nq != nv``.
    """
    if model.nq != model.nv:
        raise InputError(f"analytic IK needs nq == nv (got nq={model.nq}, nv={model.nv})")
    fid = _frame_id(model, frame)
    n = model.nq
    lo = np.asarray(model.lowerPositionLimit if lower is None else lower, dtype=float).ravel()
    hi = np.asarray(model.upperPositionLimit if upper is None else upper, dtype=float).ravel()
    if lo.shape != (n,) or hi.shape != (n,):
        raise InputError(f"joint limits must have {n} values, got {lo.size} and {hi.size}")
    chain = []
    j = model.frames[fid].parentJoint
    while j > 0:
        chain.append(j)
        j = model.parents[j]
    chain.reverse()
    locked = hi <= lo
    q_ref = np.where(locked, lo, 0.0)
    free = []
    for j in chain:
        joint = model.joints[j]
        if joint.nq == 0:
            continue
        if joint.nq != 1:
            return None
        if not locked[joint.idx_q]:
            if not joint.shortname().removeprefix("JointModel").startswith("R"):
                return None  # a prismatic (or other) free joint
            free.append(joint.idx_q)
    data = model.createData()
    pin.computeJointJacobians(model, data, q_ref)
    pin.updateFramePlacements(model, data)
    J = np.array(data.J)  # (6, n): linear velocity of the world origin, angular velocity
    axes = J[3:, free].T.copy()
    if free and np.abs(np.linalg.norm(axes, axis=1) - 1.0).max() > GEOMETRY_TOLERANCE:
        return None
    points = np.cross(axes, J[:3, free].T)  # w x (p x w): the axis point nearest the origin
    return ChainGeometry(
        joints=np.array(free, dtype=int),
        axes=axes,
        points=points,
        T_ref=data.oMf[fid].homogeneous.copy(),
        q_ref=q_ref,
    )


def _parallel(a: np.ndarray, b: np.ndarray) -> bool:
    return float(np.linalg.norm(np.cross(a, b))) <= GEOMETRY_TOLERANCE


def _meet(pa: np.ndarray, ha: np.ndarray, pb: np.ndarray, hb: np.ndarray) -> np.ndarray | None:
    """The point where two non-parallel lines meet (within the tolerance), else None."""
    n = np.cross(ha, hb)
    nn = float(n @ n)
    if math.sqrt(nn) <= GEOMETRY_TOLERANCE:
        return None
    d = pb - pa
    if abs(float(d @ n)) / math.sqrt(nn) > GEOMETRY_TOLERANCE:
        return None  # skew lines
    ta = float(np.cross(d, hb) @ n) / nn
    tb = float(np.cross(d, ha) @ n) / nn
    a, b = pa + ta * ha, pb + tb * hb
    return 0.5 * (a + b)


def _line_distance(point: np.ndarray, p: np.ndarray, h: np.ndarray) -> float:
    d = point - p
    return float(np.linalg.norm(d - (d @ h) * h))


# ------------------------------------------------------------- subproblems


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("...i,...i->...", a, b)


_NEXT = [1, 2, 0]
_PREV = [2, 0, 1]


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross products of (..., 3) arrays (broadcasting; cheaper than ``np.cross`` on small ones)."""
    a, b = np.asarray(a), np.asarray(b)
    return a[..., _NEXT] * b[..., _PREV] - a[..., _PREV] * b[..., _NEXT]


def _rotate(k: np.ndarray, theta: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``Rot(k, theta) p`` for a unit axis (3,), angles (N,) and vectors (N, 3) or (3,)."""
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    kp = _dot(p, k)[..., None]
    return p * c + _cross(k, p) * s + k * kp * (1.0 - c)


def _rotmat(k: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations about the unit axis ``k`` (3,) by ``theta`` (N,) (Rodrigues)."""
    K = pin.skew(k)
    K2 = K @ K
    c, s = np.cos(theta)[:, None, None], np.sin(theta)[:, None, None]
    return np.eye(3) + s * K + (1.0 - c) * K2


def _sp1(k: np.ndarray, p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Subproblem 1: ``theta`` with ``Rot(k, theta) p`` along ``q`` (in the plane normal to k).

    Returns:
        ``(theta (N,), degenerate (N,))``: degenerate where ``p`` lies on the axis.
    """
    kp, kq = _dot(p, k), _dot(q, k)
    y = _dot(_cross(p, q), k)
    x = _dot(p, q) - kp * kq
    perp2 = _dot(p, p) - kp * kp
    return np.arctan2(y, x), perp2 <= _DEGENERATE**2


def _sp4(
    h: np.ndarray, k: np.ndarray, p: np.ndarray, d: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Subproblem 4: ``h . Rot(k, theta) p = d`` (``h``, ``p`` (N, 3) or (3,), ``d`` (N,)).

    Returns:
        ``(theta (N, 2), valid (N,), marginal (N,), degenerate (N,))``: the two
        roots, whether they exist, whether the equation was within the round-off
        margin of losing or gaining roots, and whether it does not depend on
        ``theta`` (amplitude zero; no roots returned).
    """
    kp = _dot(p, k)
    hk = _dot(h, k)
    A = _dot(h, p) - kp * hk
    B = _dot(h, _cross(k, p))
    C = d - kp * hk
    r = np.hypot(A, B)
    degenerate = r <= _DEGENERATE
    x = C / np.where(degenerate, 1.0, r)
    valid = (np.abs(x) <= 1.0 + _CLIP) & ~degenerate
    marginal = (np.abs(np.abs(x) - 1.0) <= _MARGINAL) | degenerate
    phi = np.arctan2(B, A)
    a = np.arccos(np.clip(x, -1.0, 1.0))
    return np.stack([phi + a, phi - a], axis=-1), valid, marginal, degenerate


def _wrap(theta: np.ndarray) -> np.ndarray:
    """Angles mapped into (-pi, pi]."""
    return np.pi - np.mod(np.pi - theta, _TWO_PI)


def _split_rotation(
    h1: np.ndarray, h2: np.ndarray, h3: np.ndarray, R: np.ndarray, q1_free: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``Rot(h1, a) Rot(h2, b) Rot(h3, c) = R`` for (N, 3, 3) rotations: two branches each.

    ``q1_free`` (N,) is used for ``a`` where the first and third axes line up
    (the sum ``a + c`` is then all that is defined).

    Returns:
        ``(a, b, c, valid, marginal)``, each (2N,), the branches of ``b`` stacked
        as ``[all N first roots, all N second roots]``.
    """
    N = R.shape[0]
    d = _dot(h1, R @ h3)
    b2, valid, marginal, _ = _sp4(h1, h2, h3, d)
    b = np.concatenate([b2[:, 0], b2[:, 1]])
    RR = np.concatenate([R, R])
    valid = np.concatenate([valid, valid])
    marginal = np.concatenate([marginal, marginal])
    v = _rotate(h2, b, h3)  # Rot(h2, b) h3, which Rot(h1, a) takes to R h3
    a, degenerate = _sp1(h1, v, RR @ h3)
    a = np.where(degenerate, np.concatenate([q1_free, q1_free]), a)
    # c from the rest: Rot(h3, c) = Rot(h2, -b) Rot(h1, -a) R, applied to a vector normal to h3
    w = _cross(h3, [1.0, 0.0, 0.0])
    if np.linalg.norm(w) < 0.5:
        w = _cross(h3, [0.0, 1.0, 0.0])
    w = w / np.linalg.norm(w)
    rest = _rotate(h2, -b, _rotate(h1, -a, RR @ w))
    c, _ = _sp1(h3, np.broadcast_to(w, rest.shape), rest)
    _ = N
    return a, b, c, valid, marginal | degenerate


def _screw(h: np.ndarray, p: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """(N, 4, 4) rigid motions: rotation by ``theta`` (N,) about the line (p, h)."""
    R = _rotmat(h, theta)
    T = np.zeros((theta.size, 4, 4))
    T[:, :3, :3] = R
    T[:, :3, 3] = p - R @ p
    T[:, 3, 3] = 1.0
    return T


def _apply(T: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Points ``x`` (N, 3) or (3,) moved by (N, 4, 4) or (4, 4) motions."""
    return (T[..., :3, :3] @ x[..., None])[..., 0] + T[..., :3, 3]


# ----------------------------------------------------------------- solvers


class AnalyticIK:
    """Closed-form IK of one frame of a pinocchio model (build with :func:`analytic_ik`).

    Attributes:
        kind: ``"ur6"`` or ``"srs7"`` (module docstring).
        geometry: The chain's :class:`ChainGeometry`.
        lower: (n,) lower joint limits; ``upper`` the upper ones.
    """

    kind: Literal["ur6", "srs7"]

    def __init__(
        self,
        model: pin.Model,
        frame_id: int,
        geometry: ChainGeometry,
        lower: np.ndarray,
        upper: np.ndarray,
    ) -> None:
        self.model = model
        self.data = model.createData()
        self.frame_id = frame_id
        self.geometry = geometry
        self.lower = lower
        self.upper = upper
        self._T_ref_inv = np.linalg.inv(geometry.T_ref)
        j = geometry.joints
        self._lo, self._hi = lower[j], upper[j]

    def solve(
        self, T_world_frame: np.ndarray, seed: np.ndarray, limit: int | None = None
    ) -> AnalyticSolutions:
        """The closed-form solutions for a full frame pose within the limits.

        ``"ur6"`` returns every solution; ``"srs7"`` those at the seed's arm
        angle, or, when none of them is within the limits, at the first of
        :data:`_ARM_ANGLES` arm angles around the circle (nearest first) that has one.

        Args:
            T_world_frame: (4, 4) target pose of the frame in the world (m).
            seed: (n,) configuration: the off-chain and locked joints are taken
                from it (locked ones at their lock value), solutions are ordered
                by their distance to it and wide joints moved towards it.
            limit: Return at most this many solutions (the nearest; all by default).

        Returns:
            The :class:`AnalyticSolutions`.
        """
        raise NotImplementedError

    # shared steps ----------------------------------------------------------

    def _finish(
        self,
        Q: np.ndarray,
        ok: np.ndarray,
        seed: np.ndarray,
        T: np.ndarray,
        certain: bool,
        limit: int | None = None,
    ) -> AnalyticSolutions:
        """Map chain angles (N, m) into the limits, order by distance, verify by FK.

        At most ``limit`` solutions are verified and returned (all by default).
        """
        g = self.geometry
        base = np.array(seed, dtype=float)
        locked = self.upper <= self.lower
        base[locked] = self.lower[locked]
        Q = Q[ok]
        cand = np.repeat(base[None], Q.shape[0], axis=0)
        cand[:, g.joints] = Q
        if Q.size == 0:
            return AnalyticSolutions(np.empty((0, base.size)), certain, cand)
        s = base[g.joints]
        shifted = Q[None] + _WRAPS[:, None, None]  # (5, N, m)
        inside = (shifted >= self._lo - 1e-12) & (shifted <= self._hi + 1e-12)
        distance = np.where(inside, np.abs(shifted - s), np.inf)
        pick = np.argmin(distance, axis=0)  # (N, m)
        Qs = np.take_along_axis(shifted, pick[None], axis=0)[0]
        keep = np.all(np.isfinite(np.min(distance, axis=0)), axis=1)
        Qs = np.clip(Qs[keep], self._lo, self._hi)
        out = np.repeat(base[None], Qs.shape[0], axis=0)
        out[:, g.joints] = Qs
        order = np.argsort(np.sum((Qs - s) ** 2, axis=1), kind="stable")
        verified = []
        for q in out[order]:
            if limit is not None and len(verified) >= limit:
                break
            if self._verify(q, T):
                verified.append(q)
            else:
                certain = False  # failed FK by round-off: a numerical IK may find it
        q = np.array(verified) if verified else np.empty((0, base.size))
        return AnalyticSolutions(_unique(q), certain, cand)

    def _verify(self, q: np.ndarray, T: np.ndarray) -> bool:
        pin.framesForwardKinematics(self.model, self.data, q)
        M = self.data.oMf[self.frame_id]
        dp = M.translation - T[:3, 3]
        if float(dp @ dp) > VERIFY_TOLERANCE**2:
            return False
        phi = pin.log3(M.rotation @ T[:3, :3].T)
        return float(phi @ phi) <= VERIFY_TOLERANCE**2


def _unique(q: np.ndarray) -> np.ndarray:
    """Rows of ``q`` without repeats (branches that coincide at a singularity)."""
    if q.shape[0] < 2:
        return q
    keep = [0]
    for i in range(1, q.shape[0]):
        if all(np.abs(q[i] - q[j]).max() > 1e-9 for j in keep):
            keep.append(i)
    return q[keep]


class _UR6(AnalyticIK):
    """UR-type 6R arm: axes 2-4 parallel, axes 5 and 6 meeting."""

    kind = "ur6"

    def __init__(self, model, frame_id, geometry, lower, upper, wrist: np.ndarray) -> None:
        super().__init__(model, frame_id, geometry, lower, upper)
        h = geometry.axes
        self._u = h[1]
        self._signs = np.sign(h[1:4] @ h[1])  # the parallel axes, each along +u or -u
        self._W = wrist

    def solve(self, T_world_frame, seed, limit=None) -> AnalyticSolutions:  # noqa: D102
        T = np.asarray(T_world_frame, dtype=float)
        g = self.geometry
        h, P = g.axes, g.points
        u, W = self._u, self._W
        s_seed = np.asarray(seed, dtype=float)[g.joints]
        G = T @ self._T_ref_inv  # exp(xi_1 q_1) ... exp(xi_6 q_6)
        RG = G[:3, :3]
        W_d = RG @ W + G[:3, 3]
        # joint 1: u . (e1^-1 W_d) = u . W (joints 2-4 keep u-coordinates, 5-6 keep W)
        q1, ok1, m1, _ = _sp4(u, -h[0], (W_d - P[0])[None], np.array([u @ (W - P[0])]))
        q1 = q1[0]  # (2,)
        ok = np.repeat(ok1, 2)
        marginal = bool(m1[0])
        R1 = _rotmat(h[0], q1)  # (2, 3, 3)
        # joint 5: u^T R1^T RG h6 = u^T R5 h6
        d5 = _dot(u, np.einsum("nji,j->ni", R1, RG @ h[5]))
        q5, ok5, m5, _ = _sp4(u, h[4], h[5], d5)
        marginal |= bool(np.any(m5))
        q1 = np.repeat(q1, 2)
        R1 = np.repeat(R1, 2, axis=0)
        q5 = q5.reshape(-1)
        ok = np.repeat(ok & ok5, 2)
        R5 = _rotmat(h[4], q5)
        # joint 6: Rot(h6, q6) RG^T R1 u = R5^T u
        v = np.einsum("ji,njk,k->ni", RG, R1, u)
        w = np.einsum("nji,j->ni", R5, u)
        q6, deg6 = _sp1(h[5], v, w)
        q6 = np.where(deg6, s_seed[5], q6)
        marginal |= bool(np.any(deg6 & ok))
        R6 = _rotmat(h[5], q6)
        # sum of the parallel rotations: Rot(u, t) = R1^T RG R6^T R5^T
        R234 = np.transpose(R1, (0, 2, 1)) @ RG @ np.transpose(R6, (0, 2, 1)) @ np.transpose(
            R5, (0, 2, 1)
        )
        x = _cross(u, [1.0, 0.0, 0.0])
        if np.linalg.norm(x) < 0.5:
            x = _cross(u, [0.0, 1.0, 0.0])
        x /= np.linalg.norm(x)
        t234, _ = _sp1(u, np.broadcast_to(x, (q1.size, 3)), R234 @ x)
        # a point of axis 4 after joints 2 and 3: e2 e3 p4 = e1^-1 G e6^-1 e5^-1 p4
        E = _screw(h[0], P[0], -q1) @ G @ _screw(h[5], P[5], -q6) @ _screw(h[4], P[4], -q5)
        p4_d = _apply(E, P[3])  # (4, 3)
        # joint 3: |e3 p4 - p2| = |p4_d - p2| (distance subproblem about axis 3)
        a = P[3] - P[2]
        b = P[1] - P[2]
        delta2 = _dot(p4_d - P[1], p4_d - P[1])
        q3, ok3, m3, _ = _sp4(b, h[2], a, 0.5 * (a @ a + b @ b - delta2))
        marginal |= bool(np.any(m3 & ok))
        rep = np.repeat
        q1, q5, q6, t234, p4_d = (rep(x_, 2, axis=0) for x_ in (q1, q5, q6, t234, p4_d))
        ok = rep(ok & ok3, 2)
        q3 = q3.reshape(-1)
        # joint 2: Rot(h2, q2) (e3 p4 - p2) = p4_d - p2
        e3p4 = P[2] + _rotate(h[2], q3, a)
        q2, _ = _sp1(h[1], e3p4 - P[1], p4_d - P[1])
        sg = self._signs
        q4 = (t234 - sg[0] * q2 - sg[1] * q3) / sg[2]
        Q = _wrap(np.stack([q1, q2, q3, q4, q5, q6], axis=1))
        return self._finish(Q, ok, seed, T, not marginal, limit)


class _SRS7(AnalyticIK):
    """7R arm with a spherical shoulder (axes 1-3) and wrist (axes 5-7)."""

    kind = "srs7"

    def __init__(
        self, model, frame_id, geometry, lower, upper, shoulder: np.ndarray, wrist: np.ndarray
    ) -> None:
        super().__init__(model, frame_id, geometry, lower, upper)
        self._S, self._W = shoulder, wrist
        h, P = geometry.axes, geometry.points
        d = shoulder - P[3]
        self._E = P[3] + (d @ h[3]) * h[3]  # elbow point: the axis-4 point nearest the shoulder

    def _frame(self, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A reference direction ``r`` normal to the unit ``b`` and ``b x r`` (psi = 0, pi/2)."""
        h1 = self.geometry.axes[0]
        r = h1 - (h1 @ b) * b
        if np.linalg.norm(r) < 1e-6:
            h2 = self.geometry.axes[1]
            r = h2 - (h2 @ b) * b
        r = r / np.linalg.norm(r)
        return r, _cross(b, r)

    def arm_angle(self, q: np.ndarray, T_world_frame: np.ndarray | None = None) -> float:
        """The arm angle (rad) of configuration ``q``.

        Args:
            q: (n,) configuration.
            T_world_frame: (4, 4) pose whose wrist position defines the shoulder-wrist
                line; the pose of ``q`` by default.

        Returns:
            The angle about the shoulder-wrist line of ``q``'s elbow point, from the
            reference direction (module docstring).
        """
        g = self.geometry
        q = np.asarray(q, dtype=float)
        dq = q[g.joints] - g.q_ref[g.joints]
        R = np.eye(3)
        for i in range(3):
            R = R @ _rotmat(g.axes[i], dq[i : i + 1])[0]
        elbow = R @ (self._E - self._S)
        if T_world_frame is None:
            pin.framesForwardKinematics(self.model, self.data, q)
            T_world_frame = self.data.oMf[self.frame_id].homogeneous
        G = np.asarray(T_world_frame, dtype=float) @ self._T_ref_inv
        b = G[:3, :3] @ self._W + G[:3, 3] - self._S
        b = b / np.linalg.norm(b)
        r, s = self._frame(b)
        return math.atan2(float(elbow @ s), float(elbow @ r))

    def solve(self, T_world_frame, seed, limit=None) -> AnalyticSolutions:  # noqa: D102
        T = np.asarray(T_world_frame, dtype=float)
        seed = np.asarray(seed, dtype=float)
        psi = self.arm_angle(seed, T)
        first = self.solve_arm_angles(T, np.array([psi]), seed, limit)
        if first.q.shape[0] or first.certain:
            return first
        step = _TWO_PI / _ARM_ANGLES
        k = np.arange(1, _ARM_ANGLES // 2 + 1)
        others = psi + np.stack([k * step, -k * step], axis=1).reshape(-1)[: _ARM_ANGLES - 1]
        rest = self.solve_arm_angles(T, others, seed, limit, first_group_only=True)
        return AnalyticSolutions(rest.q, False, np.concatenate([first.candidates, rest.candidates]))

    def solve_arm_angles(
        self,
        T_world_frame: np.ndarray,
        psi: np.ndarray,
        seed: np.ndarray,
        limit: int | None = None,
        *,
        first_group_only: bool = False,
    ) -> AnalyticSolutions:
        """The closed-form solutions at given arm angles.

        Args:
            T_world_frame: (4, 4) target pose of the frame.
            psi: (a,) arm angles (rad).
            seed: (n,) configuration (as in :meth:`solve`).
            limit: Return at most this many solutions.
            first_group_only: Stop at the first arm angle (in the order of ``psi``)
                that has a solution.

        Returns:
            Up to ``8 a`` solutions; ordered by the arm angle's position in ``psi``
            first, then by their distance to the seed. ``certain`` is True only when
            the wrist is out of the elbow's reach (no arm angle has a solution).
        """
        T = np.asarray(T_world_frame, dtype=float)
        seed = np.asarray(seed, dtype=float)
        g = self.geometry
        h, P = g.axes, g.points
        S, W, E0 = self._S, self._W, self._E
        s_seed = seed[g.joints] - g.q_ref[g.joints]
        G = T @ self._T_ref_inv
        RG = G[:3, :3]
        W_d = RG @ W + G[:3, 3]
        bvec = W_d - S
        blen = float(np.linalg.norm(bvec))
        # joint 4: |e4 W - S| = |W_d - S|
        a = W - P[3]
        c = S - P[3]
        q4, ok4, m4, _ = _sp4(c, h[3], a[None], np.array([0.5 * (a @ a + c @ c - blen**2)]))
        if not ok4[0] or blen < _DEGENERATE:
            n = seed.size
            return AnalyticSolutions(np.empty((0, n)), not m4[0], np.empty((0, n)))
        q4 = q4[0]  # (2,)
        bh = bvec / blen
        r, rs = self._frame(bh)
        A_vec = P[3] + _rotate(h[3], q4, a) - S  # (2, 3): e4 W - S
        C_vec = E0 - S  # the elbow point is on axis 4: e4 keeps it
        npsi = psi.size
        # frames: x along S->wrist, y the elbow's normal component
        ax = A_vec / np.linalg.norm(A_vec, axis=1, keepdims=True)
        cy = C_vec - _dot(C_vec, ax)[:, None] * ax
        cyn = np.linalg.norm(cy, axis=1)
        stretched = cyn < 1e-9
        cy = cy / np.where(stretched, 1.0, cyn)[:, None]
        F_a = np.stack([ax, cy, _cross(ax, cy)], axis=2)  # (2, 3, 3) columns
        d = np.cos(psi)[:, None] * r + np.sin(psi)[:, None] * rs  # (a, 3)
        F_b = np.stack([np.broadcast_to(bh, d.shape), d, _cross(bh, d)], axis=2)  # (a, 3, 3)
        R123 = F_b[:, None] @ np.transpose(F_a, (0, 2, 1))[None]  # (a, 2, 3, 3)
        R123 = R123.reshape(-1, 3, 3)
        q4r = np.tile(q4, npsi)
        N = R123.shape[0]
        q1, q2, q3, ok_s, m_s = _split_rotation(h[0], h[1], h[2], R123, np.full(N, s_seed[0]))
        q4r = np.concatenate([q4r, q4r])
        R4 = _rotmat(h[3], q4r)
        R1234 = np.concatenate([R123, R123]) @ R4
        R567 = np.transpose(R1234, (0, 2, 1)) @ RG
        q5, q6, q7, ok_w, m_w = _split_rotation(
            h[4], h[5], h[6], R567, np.full(2 * N, s_seed[4])
        )
        Q = np.stack(
            [
                np.concatenate([q1, q1]),
                np.concatenate([q2, q2]),
                np.concatenate([q3, q3]),
                np.concatenate([q4r, q4r]),
                q5,
                q6,
                q7,
            ],
            axis=1,
        )
        ok = np.concatenate([ok_s, ok_s]) & ok_w & ~np.tile(np.repeat(stretched, 1), 4 * npsi)
        Q = _wrap(Q)
        # order: arm angle first (rows are [wrist branch][shoulder branch][psi][elbow])
        psi_index = np.tile(np.repeat(np.arange(npsi), 2), 4)
        return self._finish_ordered(Q, ok, seed, T, psi_index, limit, first_group_only)

    def _finish_ordered(self, Q, ok, seed, T, group, limit, first_only) -> AnalyticSolutions:
        """:meth:`_finish` per group (arm angle) in order, concatenated."""
        parts, cands = [], []
        count = 0
        for k in range(int(group.max()) + 1):
            sel = group == k
            left = None if limit is None else limit - count
            res = self._finish(Q[sel], ok[sel], seed, T, False, left)
            parts.append(res.q)
            cands.append(res.candidates)
            count += res.q.shape[0]
            if (limit is not None and count >= limit) or (first_only and count):
                break
        return AnalyticSolutions(np.concatenate(parts), False, np.concatenate(cands))


def analytic_ik(
    model: pin.Model,
    frame: int | str,
    lower: np.ndarray | None = None,
    upper: np.ndarray | None = None,
) -> AnalyticIK | None:
    """A closed-form IK for ``frame`` when its chain has one of the two structures.

    The structure is read from the model's joint axes at the reference
    configuration (module docstring): six free revolute joints with axes 2-4
    parallel, 5 and 6 meeting and 1 not parallel to 2 give ``"ur6"``; seven
    with axes 1-3 meeting in one point, 5-7 in another and axis 4 through
    neither give ``"srs7"``.

    Args:
        model: Pinocchio model with ``nq == nv``.
        frame: Frame id or name.
        lower: (n,) lower limits (the model's by default); ``lower == upper`` locks.
        upper: (n,) upper limits.

    Returns:
        The solver, or None when the chain admits neither closed form.

    Raises:
        UnknownFrame: ``frame`` is not a frame of ``model``.
        InputError: limits of the wrong size or a model with ``nq != nv``.
    """
    geometry = chain_geometry(model, frame, lower, upper)
    if geometry is None:
        return None
    fid = _frame_id(model, frame)
    lo = np.asarray(model.lowerPositionLimit if lower is None else lower, dtype=float).ravel()
    hi = np.asarray(model.upperPositionLimit if upper is None else upper, dtype=float).ravel()
    h, P = geometry.axes, geometry.points
    m = len(geometry.joints)
    if m == 6:
        if not (_parallel(h[1], h[2]) and _parallel(h[1], h[3])) or _parallel(h[0], h[1]):
            return None
        wrist = _meet(P[4], h[4], P[5], h[5])
        if wrist is None or _parallel(h[4], h[1]):
            return None
        return _UR6(model, fid, geometry, lo, hi, wrist)
    if m == 7:
        s12 = _meet(P[0], h[0], P[1], h[1])
        s23 = _meet(P[1], h[1], P[2], h[2])
        w56 = _meet(P[4], h[4], P[5], h[5])
        w67 = _meet(P[5], h[5], P[6], h[6])
        if any(x is None for x in (s12, s23, w56, w67)):
            return None
        if np.linalg.norm(s12 - s23) > GEOMETRY_TOLERANCE:
            return None
        if np.linalg.norm(w56 - w67) > GEOMETRY_TOLERANCE:
            return None
        shoulder, wrist = s12, w56
        if min(_line_distance(shoulder, P[3], h[3]), _line_distance(wrist, P[3], h[3])) < 1e-6:
            return None  # the elbow axis through the shoulder or the wrist: no elbow
        return _SRS7(model, fid, geometry, lo, hi, shoulder, wrist)
    return None
