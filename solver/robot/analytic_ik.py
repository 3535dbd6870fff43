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

:meth:`AnalyticIK.nearest` gives the first solution of ``solve(..., limit=1)``
(what the hybrid seed uses) by branch and bound: the squared seed distance
over the joints found first (UR: 1, 5 and 6; SRS: 1-4) bounds a branch's
distance from below, so the branches whose bound exceeds the best one found
are not completed.

Singularities: at the UR wrist singularity (axes 4 and 6 parallel) joint 6
no longer follows from the orientation; it is taken from a ring of 36 values
around the seed's (each completed by joints 2-4). At the stretched SRS elbow
the arm angle is measured from ``h_4 x (W - S)``. Candidates that miss the FK
check by round-off near a singularity are returned as ``near`` (a start for
a numerical refinement) and make the result not ``certain``.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Callable
from typing import Literal, NamedTuple

import numpy as np
import pinocchio as pin

from cstr.solver.errors import InputError
from cstr.solver.geometry.vec3 import Vec
from cstr.solver.geometry.vec3 import add as _add
from cstr.solver.geometry.vec3 import cross as _cross
from cstr.solver.geometry.vec3 import dot as _dot
from cstr.solver.geometry.vec3 import matmul as _mm
from cstr.solver.geometry.vec3 import sub as _sub
from cstr.solver.geometry.vec3 import transpose_matmul as _mtm
from cstr.solver.robot.model import frame_index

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
_VERIFY_LOW = (0.9 * VERIFY_TOLERANCE) ** 2  # squared errors below: within the tolerance
_VERIFY_HIGH = (1.1 * VERIFY_TOLERANCE) ** 2  # above: not (between: log3 decides)
_MARGINAL = 1e-6  # |cos| within this of 1: a solution may be lost to round-off (not certain)
_CLIP = _MARGINAL  # |cos| up to 1 + this is taken as 1 (the FK check rejects what misses)
_DEGENERATE = 1e-9  # amplitudes below this: the angle is free or undefined
_WRIST_SINGULAR = 1e-6  # |axis 6 x u| below this: joints 4 and 6 (nearly) parallel
_ARM_ANGLES = 36  # arm angles tried (evenly around the circle) when the seed's fails
_ARM_COARSE = 3  # ... every third of them first (a feasible arc is usually wider than 30 deg)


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
            is out of the elbow's reach or its elbow angles are outside joint 4's
            limits). False means a numerical IK may still find one.
        near: (j, n) closed-form configurations within the limits that missed the
            FK check by round-off (near singularities), nearest the seed first: a
            start for a numerical refinement.
    """

    q: np.ndarray
    certain: bool
    near: np.ndarray


# ------------------------------------------------------------------ geometry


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
    fid = frame_index(model, frame)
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
# Scalar code on 3-tuples of floats: a solve has at most 8 branches, for which
# Python floats are several times faster than numpy's per-call overhead.

Mat = tuple[Vec, Vec, Vec]  # rows


def _v(a: np.ndarray) -> Vec:
    x, y, z = (float(c) for c in a)
    return (x, y, z)


def _scale(a: Vec, s: float) -> Vec:
    return (a[0] * s, a[1] * s, a[2] * s)


def _unit(a: Vec) -> Vec:
    return _scale(a, 1.0 / math.sqrt(_dot(a, a)))


def _rot(k: Vec, theta: float, p: Vec) -> Vec:
    """``Rot(k, theta) p`` for a unit axis ``k`` (Rodrigues)."""
    c, s = math.cos(theta), math.sin(theta)
    kx, ky, kz = k
    px, py, pz = p
    t = (kx * px + ky * py + kz * pz) * (1.0 - c)
    return (
        px * c + (ky * pz - kz * py) * s + kx * t,
        py * c + (kz * px - kx * pz) * s + ky * t,
        pz * c + (kx * py - ky * px) * s + kz * t,
    )


def _rot2(k: Vec, theta: float, p: Vec, r: Vec) -> tuple[Vec, Vec]:
    """``Rot(k, theta)`` applied to ``p`` and to ``r``: :func:`_rot` twice, the same floats."""
    c, s = math.cos(theta), math.sin(theta)
    kx, ky, kz = k
    px, py, pz = p
    rx, ry, rz = r
    t = (kx * px + ky * py + kz * pz) * (1.0 - c)
    v = (kx * rx + ky * ry + kz * rz) * (1.0 - c)
    return (
        (
            px * c + (ky * pz - kz * py) * s + kx * t,
            py * c + (kz * px - kx * pz) * s + ky * t,
            pz * c + (kx * py - ky * px) * s + kz * t,
        ),
        (
            rx * c + (ky * rz - kz * ry) * s + kx * v,
            ry * c + (kz * rx - kx * rz) * s + ky * v,
            rz * c + (kx * ry - ky * rx) * s + kz * v,
        ),
    )


def _mv(R: Mat, x: Vec) -> Vec:
    """``R x`` (:func:`_dot` of each row, written out)."""
    (a, b, c), (d, e, f), (g, h, i) = R
    x0, x1, x2 = x
    return (a * x0 + b * x1 + c * x2, d * x0 + e * x1 + f * x2, g * x0 + h * x1 + i * x2)


def _mtv(R: Mat, x: Vec) -> Vec:
    """``R^T x``."""
    a, b, c = R
    return (
        a[0] * x[0] + b[0] * x[1] + c[0] * x[2],
        a[1] * x[0] + b[1] * x[1] + c[1] * x[2],
        a[2] * x[0] + b[2] * x[1] + c[2] * x[2],
    )


def _mat_rot(k: Vec, theta: float) -> Mat:
    """The rotation matrix about ``k`` by ``theta`` (rows)."""
    cols = (_rot(k, theta, (1.0, 0.0, 0.0)), _rot(k, theta, (0.0, 1.0, 0.0)))
    cols += (_cross(cols[0], cols[1]),)
    return tuple(zip(*cols, strict=True))  # type: ignore[return-value]


@functools.lru_cache(maxsize=64)
def _normal(k: Vec) -> Vec:
    """A unit vector normal to the unit ``k``."""
    w = _cross(k, (1.0, 0.0, 0.0))
    if _dot(w, w) < 0.25:
        w = _cross(k, (0.0, 1.0, 0.0))
    return _unit(w)


def _sp1(k: Vec, p: Vec, q: Vec) -> tuple[float, bool]:
    """Subproblem 1: ``theta`` with ``Rot(k, theta) p`` along ``q`` in the plane normal to ``k``.

    Returns:
        ``(theta, degenerate)``: degenerate when ``p`` or ``q`` lies on the axis.
    """
    kx, ky, kz = k
    px, py, pz = p
    qx, qy, qz = q
    kp = kx * px + ky * py + kz * pz
    kq = kx * qx + ky * qy + kz * qz
    y = (py * qz - pz * qy) * kx + (pz * qx - px * qz) * ky + (px * qy - py * qx) * kz
    x = px * qx + py * qy + pz * qz - kp * kq
    small = _DEGENERATE**2
    degenerate = px * px + py * py + pz * pz - kp * kp <= small or (
        qx * qx + qy * qy + qz * qz - kq * kq <= small
    )
    return math.atan2(y, x), degenerate


def _sp4(h: Vec, k: Vec, p: Vec, d: float) -> tuple[tuple[float, ...], bool]:
    """Subproblem 4: the roots ``theta`` of ``h . Rot(k, theta) p = d``.

    Returns:
        ``(roots, marginal)``: zero or two roots (equal at a tangency); marginal
        when round-off could change their number or the equation does not
        depend on ``theta``.
    """
    return _sp4_at(_sp4_fixed(h, k, p), d)


Sp4Fixed = tuple[float, float, float]  # what subproblem 4 computes from h, k, p alone


def _sp4_fixed(h: Vec, k: Vec, p: Vec) -> Sp4Fixed:
    """The part of :func:`_sp4` that does not depend on ``d``: ``(kp hk, r, phi)``."""
    kp = _dot(k, p)
    hk = _dot(h, k)
    A = _dot(h, p) - kp * hk
    B = _dot(h, _cross(k, p))
    return kp * hk, math.hypot(A, B), math.atan2(B, A)


def _sp4_at(fixed: Sp4Fixed, d: float) -> tuple[tuple[float, ...], bool]:
    """:func:`_sp4` for fixed ``h``, ``k`` and ``p`` (:func:`_sp4_fixed`): the same floats."""
    khk, r, phi = fixed
    C = d - khk
    if r <= _DEGENERATE:
        return (), True
    x = C / r
    marginal = abs(abs(x) - 1.0) <= _MARGINAL
    if abs(x) > 1.0 + _CLIP:
        return (), marginal
    a = math.acos(-1.0 if x < -1.0 else 1.0 if x > 1.0 else x)
    return (phi + a, phi - a), marginal


class _EulerSplit:
    """The angles of ``Rot(h1, a) Rot(h2, b) Rot(h3, c) = R`` for fixed axes (a spherical joint).

    What depends on the axes alone (subproblem 4's amplitude and phase, a normal of
    ``h3``) is computed once.
    """

    def __init__(self, h1: Vec, h2: Vec, h3: Vec) -> None:
        self.h1, self.h2, self.h3 = h1, h2, h3
        self._sp4 = _sp4_fixed(h1, h2, h3)
        self._w = _normal(h3)

    def split(self, R: Mat, a_free: float) -> tuple[list[tuple[float, float, float]], bool]:
        """Up to two triples ``(a, b, c)`` and whether the split was marginal.

        ``a_free`` is used for ``a`` where the first and third axes line up (only
        ``a + c`` is then defined).
        """
        h1, h2, h3 = self.h1, self.h2, self.h3
        Rh3 = _mv(R, h3)
        bs, marginal = _sp4_at(self._sp4, _dot(h1, Rh3))
        w = self._w
        Rw = _mv(R, w)
        out = []
        for b in bs:
            a, degenerate = _sp1(h1, _rot(h2, b, h3), Rh3)
            if degenerate:
                a, marginal = a_free, True
            c, _ = _sp1(h3, w, _rot(h2, -b, _rot(h1, -a, Rw)))
            out.append((a, b, c))
        return out, marginal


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
        self._lo = [float(x) for x in lower[j]]
        self._hi = [float(x) for x in upper[j]]
        self._h = [_v(a) for a in geometry.axes]
        self._p = [_v(p) for p in geometry.points]
        locked = upper <= lower
        self._locked = locked
        self._lock_values = lower[locked]

    def solve(
        self, T_world_frame: np.ndarray, seed: np.ndarray, limit: int | None = None
    ) -> AnalyticSolutions:
        """The closed-form solutions for a full frame pose within the limits.

        ``"ur6"`` returns every solution; ``"srs7"`` those at the seed's arm
        angle, or, when none of them is within the limits, those at the first
        of 35 other arm angles around the circle (every 30 degrees first, nearest
        first, then the 10-degree steps between) that has one.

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

    def nearest(self, T_world_frame: np.ndarray, seed: np.ndarray) -> np.ndarray | None:
        """The first solution of ``solve(T_world_frame, seed, limit=1)``, or None without one.

        Args:
            T_world_frame: (4, 4) target pose of the frame in the world (m).
            seed: (n,) configuration (as in :meth:`solve`).

        Returns:
            (n,) the verified solution within the limits nearest the seed, or None.
        """
        found = self.solve(T_world_frame, seed, limit=1)
        return found.q[0] if found.q.shape[0] else None

    def _first_verified(
        self, groups: list[tuple[float, Callable[[], list]]], base: np.ndarray, T: np.ndarray
    ) -> np.ndarray | None:
        """:meth:`_finish`'s first verified solution, expanding branch groups lazily.

        Branch and bound on :meth:`_finish`'s order: a group's ``bound`` is at most
        the squared seed distance of each of its branches, so a group whose bound
        exceeds the best branch found so far cannot hold an earlier one and stays
        unexpanded. A best branch that misses the FK check is dropped and the
        search goes on (as :meth:`_finish` goes on to the next).

        Args:
            groups: ``(bound, expand)`` pairs; ``expand()`` gives the group's branches
                as ``(key, q)``, ``key = (distance, *enumeration index)`` (distinct
                keys: ties keep the enumeration order) and ``q`` the chain joints.
            base: (n,) the seed with the locked joints at their values.
            T: (4, 4) the target pose.

        Returns:
            (n,) the first verified solution in the order of the keys, or None.
        """
        groups = sorted(groups, key=lambda g: g[0])  # stable: enumeration order on ties
        found: list[tuple[tuple, list[float]]] = []
        least = math.inf  # the least distance in found (inf: found is empty)
        g = 0
        while True:
            while g < len(groups) and groups[g][0] <= least:
                branches = groups[g][1]()
                found.extend(branches)
                least = min(least, min((key[0] for key, _ in branches), default=math.inf))
                g += 1
            if not found:
                return None
            best = min(found)
            full = base.copy()
            full[self.geometry.joints] = best[1]
            if self._verify(full, T):
                return full
            found.remove(best)
            least = min((key[0] for key, _ in found), default=math.inf)

    # shared steps ----------------------------------------------------------

    def _target(self, T_world_frame: np.ndarray) -> tuple[Mat, Vec]:
        """``G = T T_ref^-1`` (the product of the joint motions) as rows and translation."""
        G = (np.asarray(T_world_frame, dtype=float) @ self._T_ref_inv).tolist()
        RG = (tuple(G[0][:3]), tuple(G[1][:3]), tuple(G[2][:3]))
        return RG, (G[0][3], G[1][3], G[2][3])  # type: ignore[return-value]

    def _in(self, i: int, t: float, s: float) -> float | None:
        """Joint ``i``'s representative of ``t`` (mod 2 pi) in its limits nearest ``s``, or None."""
        lo, hi = self._lo[i], self._hi[i]
        t = t + _TWO_PI * round((s - t) / _TWO_PI)
        if not lo - 1e-12 <= t <= hi + 1e-12:
            step = _TWO_PI if t < s else -_TWO_PI  # the other side of the seed first
            for c in (t + step, t - step, t + 2 * step, t - 2 * step):
                if lo - 1e-12 <= c <= hi + 1e-12:
                    t = c
                    break
            else:
                return None
        return lo if t < lo else hi if t > hi else t  # min(max(t, lo), hi)

    def _base(self, seed: np.ndarray) -> np.ndarray:
        """The seed with the locked joints at their values."""
        base = np.array(seed, dtype=float)
        base[self._locked] = self._lock_values
        return base

    def _finish(
        self,
        inside: list[list[float]],
        base: np.ndarray,
        T: np.ndarray,
        certain: bool,
        limit: int | None = None,
    ) -> AnalyticSolutions:
        """Order chain solutions (already in the limits) by distance to the seed, verify by FK.

        At most ``limit`` solutions are verified and returned (all by default).
        """
        g = self.geometry
        s = base[g.joints].tolist()
        n = base.size
        inside.sort(key=lambda q: sum((a - b) ** 2 for a, b in zip(q, s, strict=True)))
        verified: list[np.ndarray] = []
        near: list[np.ndarray] = []
        for q in inside:
            if limit is not None and len(verified) >= limit:
                break
            full = base.copy()
            full[g.joints] = q
            if any(np.abs(full - v).max() <= 1e-9 for v in verified):
                continue  # a branch repeated at a singularity
            if self._verify(full, T):
                verified.append(full)
            else:
                near.append(full)
                certain = False  # failed FK by round-off: a numerical IK may find it
        return AnalyticSolutions(_rows(verified, n), certain, _rows(near, n))

    def _verify(self, q: np.ndarray, T: np.ndarray) -> bool:
        """Whether the frame's pose at ``q`` is ``T`` within :data:`VERIFY_TOLERANCE`.

        Decided in floats from the rotation's antisymmetric part (``|phi| ~ sin |phi|``
        at these angles) and the squared distance, except within 10 % of the
        tolerance, where pinocchio's ``log3`` decides as it always did.
        """
        pin.forwardKinematics(self.model, self.data, q)
        M = pin.updateFramePlacement(self.model, self.data, self.frame_id)  # as framesFK's
        (a, b, c, x), (d, e, f, y), (g, h, i, z), _ = M.homogeneous.tolist()
        (A, B, C, X), (D, E, F, Y), (G, H, K, Z), _ = T.tolist()
        dx, dy, dz = x - X, y - Y, z - Z
        p2 = dx * dx + dy * dy + dz * dz
        if p2 > _VERIFY_HIGH:
            return False
        if p2 < _VERIFY_LOW:
            # R_M R_T^T: its trace and its antisymmetric part (sin of the angle)
            trace = a * A + b * B + c * C + d * D + e * E + f * F + g * G + h * H + i * K
            wx = (g * D + h * E + i * F) - (d * G + e * H + f * K)
            wy = (a * G + b * H + c * K) - (g * A + h * B + i * C)
            wz = (d * A + e * B + f * C) - (a * D + b * E + c * F)
            s2 = 0.25 * (wx * wx + wy * wy + wz * wz)
            if trace < 2.5 or s2 > _VERIFY_HIGH:
                return False  # an angle above 0.7 rad, or above 1.1 x the tolerance
            if s2 < _VERIFY_LOW:
                return True
        dp = M.translation - T[:3, 3]
        if float(dp @ dp) > VERIFY_TOLERANCE**2:
            return False
        phi = pin.log3(M.rotation @ T[:3, :3].T)
        return float(phi @ phi) <= VERIFY_TOLERANCE**2


def _rows(rows: list[np.ndarray], n: int) -> np.ndarray:
    """(k, n) array of configurations (k may be 0)."""
    return np.array(rows) if rows else np.empty((0, n))


class _UR6(AnalyticIK):
    """UR-type 6R arm: axes 2-4 parallel, axes 5 and 6 meeting."""

    kind = "ur6"

    def __init__(self, model, frame_id, geometry, lower, upper, wrist: np.ndarray) -> None:
        super().__init__(model, frame_id, geometry, lower, upper)
        h = geometry.axes
        self._signs = [float(x) for x in np.sign(h[1:4] @ h[1])]  # each along +u or -u
        self._W = _v(wrist)
        self._x = _normal(self._h[1])
        P = self._p
        self._a3 = _sub(P[3], P[2])  # axis-4 point about axis 3
        self._b3 = _sub(P[1], P[2])  # axis-2 point about axis 3
        self._ab = _dot(self._a3, self._a3) + _dot(self._b3, self._b3)
        h = self._h
        self._sp4_q5 = _sp4_fixed(h[1], h[4], h[5])  # joint 5: u . Rot(h5, q5) h6 = d
        self._sp4_q3 = _sp4_fixed(self._b3, h[2], self._a3)  # joint 3: the elbow distance
        self._neg_h1 = _scale(h[0], -1.0)  # joint 1's subproblem: its axis, reversed ...
        self._uW = _dot(h[1], _sub(self._W, P[0]))  # ... and its right-hand side
        self._p43 = _sub(P[3], P[4])  # the axis-4 point from axis 5's

    def solve(self, T_world_frame, seed, limit=None) -> AnalyticSolutions:  # noqa: D102
        T = np.asarray(T_world_frame, dtype=float)
        base = self._base(seed)
        sd = base[self.geometry.joints].tolist()
        RG, tG = self._target(T)
        wrists, marginal = self._wrists(RG, tG, sd)
        branches: list[list[float]] = []
        for wrist in wrists:
            marginal |= self._joints_234(branches, RG, tG, *wrist, sd)
        return self._finish(branches, base, T, not marginal, limit)

    def nearest(self, T_world_frame, seed) -> np.ndarray | None:  # noqa: D102
        # a wrist triple's squared distance over joints 1, 5, 6, summed in joint order
        # as _finish sums all six, bounds its branches' distances from below (a float
        # sum of non-negative terms only grows as terms are added)
        T = np.asarray(T_world_frame, dtype=float)
        base = self._base(seed)
        sd = base[self.geometry.joints].tolist()
        RG, tG = self._target(T)
        wrists, _ = self._wrists(RG, tG, sd)
        s0, s4, s5 = sd[0], sd[4], sd[5]

        def expand(i: int) -> list:
            branches: list[list[float]] = []
            self._joints_234(branches, RG, tG, *wrists[i], sd)
            return [
                ((sum((a - b) ** 2 for a, b in zip(q, sd, strict=True)), i, j), q)
                for j, q in enumerate(branches)
            ]

        groups = [
            ((r1 - s0) ** 2 + (r5 - s4) ** 2 + (r6 - s5) ** 2, functools.partial(expand, i))
            for i, (_, _, _, r1, r5, r6) in enumerate(wrists)
        ]
        return self._first_verified(groups, base, T)

    def _wrists(
        self, RG: Mat, tG: Vec, sd: list[float]
    ) -> tuple[list[tuple[float, float, float, float, float, float]], bool]:
        """Joints 1, 5 and 6 of every branch within the limits, in enumeration order.

        Args:
            RG: rows of the rotation of ``G = T T_ref^-1``.
            tG: its translation (m).
            sd: the seed's chain joints.

        Returns:
            ``(triples, marginal)``: each ``(q1, q5, q6, r1, r5, r6)`` (angles and their
            in-limit values) and whether a subproblem was marginal.
        """
        h, P, W = self._h, self._p, self._W
        u = h[1]
        into = self._in
        W_d = _add(_mv(RG, W), tG)
        RGh6 = _mv(RG, h[5])
        # joint 1: u . (e1^-1 W_d) = u . W (joints 2-4 keep u-coordinates, 5-6 keep W)
        q1s, marginal = _sp4(u, self._neg_h1, _sub(W_d, P[0]), self._uW)
        out = []
        for q1 in q1s:
            r1 = into(0, q1, sd[0])
            if r1 is None:
                continue
            R1u = _rot(h[0], q1, u)
            # joint 5: u^T R1^T RG h6 = u^T R5 h6
            q5s, m = _sp4_at(self._sp4_q5, _dot(R1u, RGh6))
            marginal |= m
            v = _mtv(RG, R1u)
            for q5 in q5s:
                r5 = into(4, q5, sd[4])
                if r5 is None:
                    continue
                # joint 6: Rot(h6, q6) RG^T R1 u = R5^T u
                w = _rot(h[4], -q5, u)
                q6, _ = _sp1(h[5], v, w)
                q6s = [q6]
                wh = _dot(w, h[5])
                if _dot(w, w) - wh * wh < _WRIST_SINGULAR**2:
                    # wrist singular: axis 6 along u, so q6 is not fixed by the orientation
                    # but by the reach of joints 2-3; try the seed's value and a ring of others
                    marginal = True
                    q6s += [sd[5] + k * _TWO_PI / _ARM_ANGLES for k in range(_ARM_ANGLES)]
                for q6 in q6s:
                    r6 = into(5, q6, sd[5])
                    if r6 is not None:
                        out.append((q1, q5, q6, r1, r5, r6))
        return out, marginal

    def _joints_234(self, branches, RG, tG, q1, q5, q6, r1, r5, r6, sd) -> bool:
        """Append the solutions for joints 1, 5, 6 (angles; ``r``: in-limit values).

        Returns:
            Whether the distance subproblem of joint 3 was marginal.
        """
        h, P, x = self._h, self._p, self._x
        u = h[1]
        into = self._in
        s2, s3, s4 = self._signs
        # y: the sum of the parallel rotations, Rot(u, t) = R1^T RG R6^T R5^T applied to x;
        # p: a point of axis 4 after joints 2 and 3, e2 e3 p4 = e1^-1 G e6^-1 e5^-1 p4
        # (each turn applied to both at once)
        y, p = _rot2(h[4], -q5, x, self._p43)
        y, p = _rot2(h[5], -q6, y, _sub(_add(P[4], p), P[5]))
        p = _add(_mv(RG, _add(P[5], p)), tG)
        y, p = _rot2(h[0], -q1, _mv(RG, y), _sub(p, P[0]))
        t234, _ = _sp1(u, x, y)
        p4_d = _add(P[0], p)
        # joint 3: |e3 p4 - p2| = |p4_d - p2|
        a3 = self._a3
        e = _sub(p4_d, P[1])
        q3s, marginal = _sp4_at(self._sp4_q3, 0.5 * (self._ab - _dot(e, e)))
        for q3 in q3s:
            r3 = into(2, q3, sd[2])
            if r3 is None:
                continue
            # joint 2: Rot(h2, q2) (e3 p4 - p2) = p4_d - p2
            e3p4 = _add(P[2], _rot(h[2], q3, a3))
            q2, _ = _sp1(h[1], _sub(e3p4, P[1]), e)
            r2 = into(1, q2, sd[1])
            r4 = into(3, (t234 - s2 * q2 - s3 * q3) / s4, sd[3])
            if r2 is not None and r4 is not None:
                branches.append([r1, r2, r3, r4, r5, r6])
        return marginal


class _SRS7(AnalyticIK):
    """7R arm with a spherical shoulder (axes 1-3) and wrist (axes 5-7)."""

    kind = "srs7"

    def __init__(
        self, model, frame_id, geometry, lower, upper, shoulder: np.ndarray, wrist: np.ndarray
    ) -> None:
        super().__init__(model, frame_id, geometry, lower, upper)
        self._S, self._W = _v(shoulder), _v(wrist)
        h, P = geometry.axes, geometry.points
        d = shoulder - P[3]
        self._E = _v(P[3] + (d @ h[3]) * h[3])  # elbow point: the axis-4 point nearest S
        hv, Pv = self._h, self._p
        self._a4, self._c4 = _sub(self._W, Pv[3]), _sub(self._S, Pv[3])
        self._sp4_q4 = _sp4_fixed(self._c4, hv[3], self._a4)  # joint 4: |e4 W - S|
        self._shoulder_split = _EulerSplit(hv[0], hv[1], hv[2])
        self._wrist_split = _EulerSplit(hv[4], hv[5], hv[6])

    def _frame(self, b: Vec) -> tuple[Vec, Vec]:
        """A reference direction ``r`` normal to the unit ``b`` and ``b x r`` (psi = 0, pi/2)."""
        h1 = self._h[0]
        r = _sub(h1, _scale(b, _dot(h1, b)))
        if _dot(r, r) < 1e-12:
            h2 = self._h[1]
            r = _sub(h2, _scale(b, _dot(h2, b)))
        r = _unit(r)
        return r, _cross(b, r)

    def _wrist_line(self, T: np.ndarray) -> tuple[Mat, Vec, Vec, float]:
        RG, tG = self._target(T)
        bvec = _sub(_add(_mv(RG, self._W), tG), self._S)
        return RG, tG, bvec, math.sqrt(_dot(bvec, bvec))

    def arm_angle(self, q: np.ndarray, T_world_frame: np.ndarray | None = None) -> float:
        """The arm angle (rad) of configuration ``q``.

        Args:
            q: (n,) configuration.
            T_world_frame: (4, 4) pose whose wrist position defines the shoulder-wrist
                line; the pose of ``q`` by default.

        Returns:
            The angle about the shoulder-wrist line of ``q``'s elbow point, from the
            reference direction (module docstring); 0 when the wrist is at the shoulder.
        """
        g = self.geometry
        q = np.asarray(q, dtype=float)
        if T_world_frame is None:
            pin.framesForwardKinematics(self.model, self.data, q)
            T_world_frame = self.data.oMf[self.frame_id].homogeneous
        _, _, bvec, blen = self._wrist_line(np.asarray(T_world_frame, dtype=float))
        if blen < _DEGENERATE:
            return 0.0
        return self._psi(q[g.joints].tolist(), _scale(bvec, 1.0 / blen))

    def _psi(self, qc: list[float], b: Vec, frame: tuple[Vec, Vec] | None = None) -> float:
        """Arm angle of chain joints ``qc`` about the unit line ``b``.

        ``frame`` is ``self._frame(b)`` when the caller has it.
        """
        h = self._h
        elbow = _rot(h[0], qc[0], _rot(h[1], qc[1], _rot(h[2], qc[2], _sub(self._E, self._S))))
        r, rs = self._frame(b) if frame is None else frame
        return math.atan2(_dot(elbow, rs), _dot(elbow, r))

    def _seed_psi(self, T: np.ndarray, seed: np.ndarray) -> float:
        """The seed's arm angle about the target's shoulder-wrist line (0 if degenerate)."""
        _, _, bvec, blen = self._wrist_line(T)
        if blen < _DEGENERATE:
            return 0.0
        return self._psi(seed[self.geometry.joints].tolist(), _scale(bvec, 1.0 / blen))

    def solve(self, T_world_frame, seed, limit=None) -> AnalyticSolutions:  # noqa: D102
        T = np.asarray(T_world_frame, dtype=float)
        seed = np.asarray(seed, dtype=float)
        psi = self._seed_psi(T, seed)
        first = self.solve_arm_angles(T, [psi], seed, limit)
        if first.q.shape[0] or first.certain:
            return first
        return self.solve_arm_angles(T, _arm_angle_sweep(psi), seed, limit, first_only=True)

    def nearest(self, T_world_frame, seed) -> np.ndarray | None:  # noqa: D102
        # solve()'s first solution: the nearest verified branch at the first arm angle
        # (the seed's, then the sweep) that has one; an elbow's least squared distance
        # over joints 1-4 (the prefix of _finish's sum) bounds its branches' from below,
        # so an elbow farther than the best branch found is not split into wrist angles
        T = np.asarray(T_world_frame, dtype=float)
        seed = np.asarray(seed, dtype=float)
        state = self._elbows(T, seed)
        if state.elbows is None:
            return None  # out of reach or of joint 4's limits: at every arm angle
        qs = state.qs
        psi = self._psi(qs, state.bh, (state.r, state.rs))  # the seed's arm angle (_seed_psi)

        def expand(e: int, elbow: tuple, R123: Mat, shoulder: list) -> list:
            out = []
            for w, (r5, r6, r7) in enumerate(self._wrist_angles(state, elbow, R123)):
                for j, (r1, r2, r3) in enumerate(shoulder):
                    q = [r1, r2, r3, elbow[0], r5, r6, r7]
                    out.append(
                        ((sum((a - b) ** 2 for a, b in zip(q, qs, strict=True)), e, w, j), q)
                    )
            return out

        sweep = (psi + k * _SWEEP_STEP for k in _SWEEP)  # _arm_angle_sweep(psi), when needed
        for p in itertools.chain((psi,), sweep):
            groups = []
            for e, elbow in enumerate(state.elbows):
                R123, shoulder = self._shoulders(state, elbow, p)
                if shoulder:
                    q4 = elbow[0]
                    bound = min(
                        (r1 - qs[0]) ** 2
                        + (r2 - qs[1]) ** 2
                        + (r3 - qs[2]) ** 2
                        + (q4 - qs[3]) ** 2
                        for r1, r2, r3 in shoulder
                    )
                    groups.append((bound, functools.partial(expand, e, elbow, R123, shoulder)))
            found = self._first_verified(groups, state.base, T)
            if found is not None:
                return found
        return None

    def solve_arm_angles(
        self,
        T_world_frame: np.ndarray,
        psi: list[float] | np.ndarray,
        seed: np.ndarray,
        limit: int | None = None,
        *,
        first_only: bool = False,
    ) -> AnalyticSolutions:
        """The closed-form solutions at given arm angles.

        Args:
            T_world_frame: (4, 4) target pose of the frame.
            psi: (a,) arm angles (rad).
            seed: (n,) configuration (as in :meth:`solve`).
            limit: Return at most this many solutions.
            first_only: Stop at the first arm angle (in the order of ``psi``) that
                has a solution.

        Returns:
            Up to 8 solutions per arm angle, ordered by the arm angle's position in
            ``psi`` first, then by their distance to the seed. ``certain`` is True
            only when the wrist is out of the elbow's reach or joint 4's limits
            (no arm angle has a solution).
        """
        T = np.asarray(T_world_frame, dtype=float)
        state = self._elbows(T, seed)
        base = state.base
        n = base.size
        if state.elbows is None:
            return AnalyticSolutions(np.empty((0, n)), state.certain, np.empty((0, n)))
        parts, near = [], []
        count = 0
        for p in psi:
            branches = []
            for elbow in state.elbows:
                R123, shoulder = self._shoulders(state, elbow, p)
                if not shoulder:
                    continue
                for r5, r6, r7 in self._wrist_angles(state, elbow, R123):
                    for r1, r2, r3 in shoulder:
                        branches.append([r1, r2, r3, elbow[0], r5, r6, r7])
            left = None if limit is None else limit - count
            res = self._finish(branches, base, T, False, left)
            parts.append(res.q)
            near.append(res.near)
            count += res.q.shape[0]
            if (limit is not None and count >= limit) or (first_only and count):
                break
        return AnalyticSolutions(np.concatenate(parts), False, np.concatenate(near))

    def _elbows(self, T: np.ndarray, seed: np.ndarray) -> _SRSState:
        """The arm-angle-free part of a solve: joint 4's solutions and the shoulder-wrist line.

        Returns:
            The state; its ``elbows`` is None when no arm angle has a solution (the
            wrist out of the elbow's reach or joint 4's limits), ``certain`` then
            telling whether round-off could change that.
        """
        base = self._base(seed)
        h, P = self._h, self._p
        S, E0 = self._S, self._E
        qs = base[self.geometry.joints].tolist()
        into = self._in
        RG, _, bvec, blen = self._wrist_line(T)
        # joint 4: |e4 W - S| = |W_d - S|
        a4, c4 = self._a4, self._c4
        q4s, m4 = _sp4_at(self._sp4_q4, 0.5 * (_dot(a4, a4) + _dot(c4, c4) - blen * blen))
        if not q4s or blen < _DEGENERATE:
            return _SRSState(base, qs, RG, None, None, None, None, not m4)
        bh = _scale(bvec, 1.0 / blen)
        r, rs = self._frame(bh)
        C = _sub(E0, S)  # the elbow point is on axis 4: e4 keeps it
        elbows = []
        outside = 0  # elbow angles outside joint 4's limits (the distance fixes them)
        for q4 in q4s:
            r4 = into(3, q4, qs[3])
            if r4 is None:
                outside += 1
                continue
            A = _unit(_sub(_add(P[3], _rot(h[3], q4, a4)), S))  # e4 W - S
            cy = _sub(C, _scale(A, _dot(C, A)))
            ny = math.sqrt(_dot(cy, cy))
            if ny < 1e-9:  # stretched: the elbow point on the shoulder-wrist line, so the
                cy = _cross(h[3], A)  # arm angle moves nothing; measure it from h4 x A
                ny = math.sqrt(_dot(cy, cy))
                if ny < 1e-9:
                    continue
            cy = _scale(cy, 1.0 / ny)
            elbows.append((r4, A, cy, _cross(A, cy), _mat_rot(h[3], q4)))
        if outside == len(q4s):
            return _SRSState(base, qs, RG, None, None, None, None, not m4)
        return _SRSState(base, qs, RG, bh, r, rs, elbows, False)

    def _shoulders(
        self, state: _SRSState, elbow: tuple, p: float
    ) -> tuple[Mat, list[tuple[float, float, float]]]:
        """The shoulder rotation at arm angle ``p`` and its joint triples within the limits."""
        bh, qs, into = state.bh, state.qs, self._in
        d = _add(_scale(state.r, math.cos(p)), _scale(state.rs, math.sin(p)))
        bd = _cross(bh, d)
        _, A, cy, az, _ = elbow
        # R123 maps (A, cy, A x cy) to (bh, d, bh x d)
        R123 = tuple(
            (
                b * A[0] + e * cy[0] + f * az[0],
                b * A[1] + e * cy[1] + f * az[1],
                b * A[2] + e * cy[2] + f * az[2],
            )
            for b, e, f in zip(bh, d, bd, strict=True)
        )
        shoulder, _ = self._shoulder_split.split(R123, qs[0])
        inside = [
            (r1, r2, r3)
            for r1, r2, r3 in (
                (into(0, a, qs[0]), into(1, b, qs[1]), into(2, c, qs[2])) for a, b, c in shoulder
            )
            if r1 is not None and r2 is not None and r3 is not None
        ]
        return R123, inside  # type: ignore[return-value]

    def _wrist_angles(
        self, state: _SRSState, elbow: tuple, R123: Mat
    ) -> list[tuple[float, float, float]]:
        """Joints 5-7 within the limits for an elbow and its shoulder rotation ``R123``."""
        qs, into = state.qs, self._in
        R567 = _mtm(_mm(R123, elbow[4]), state.RG)  # (R123 R4)^T RG
        wrist, _ = self._wrist_split.split(R567, qs[4])
        out = []
        for a, b, c in wrist:
            r5, r6, r7 = into(4, a, qs[4]), into(5, b, qs[5]), into(6, c, qs[6])
            if r5 is None or r6 is None or r7 is None:
                continue
            out.append((r5, r6, r7))
        return out


class _SRSState(NamedTuple):
    """The arm-angle-free part of an SRS solve (:meth:`_SRS7._elbows`)."""

    base: np.ndarray  # (n,) the seed with the locked joints at their values
    qs: list[float]  # the seed's chain joints
    RG: Mat  # rows of the rotation of G = T T_ref^-1
    bh: Vec | None  # unit shoulder-wrist direction
    r: Vec | None  # arm angle 0 direction
    rs: Vec | None  # arm angle pi/2 direction
    elbows: list[tuple] | None  # (r4, A, cy, A x cy, Rot(h4, q4)) per in-limit elbow; None: none
    certain: bool  # with elbows None: whether no solution can be missing


_SWEEP = [
    k if k <= _ARM_ANGLES // 2 else k - _ARM_ANGLES
    for k in sorted(
        range(1, _ARM_ANGLES), key=lambda k: (k % _ARM_COARSE != 0, min(k, _ARM_ANGLES - k))
    )
]  # the sweep's steps from the seed's arm angle, in the order tried
_SWEEP_STEP = _TWO_PI / _ARM_ANGLES


def _arm_angle_sweep(psi: float) -> list[float]:
    """The other arm angles to try after ``psi``: a coarse ring nearest first, then the rest."""
    return [psi + k * _SWEEP_STEP for k in _SWEEP]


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
    fid = frame_index(model, frame)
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
