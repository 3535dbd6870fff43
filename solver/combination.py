"""Combination rules (thesis Table 3.2): reduce constraint parts to one manifold.

Rotation parts ``lo <= angle(w, R b) <= hi`` (``w`` world, ``b`` body) are
folded into a rotation manifold (:func:`combine_rotations`); translation
parts, for a given rotation, are translation manifolds of the anchor point
that are intersected (:func:`combine_translations`). Every rule also checks
consistency: a contradicting pair raises :class:`InconsistentConstraints`
naming both constraints; a part implied by the others is recorded as
redundant.

Translation: the affine parts (point, line, plane) and the slabs of distance
bands are intersected together first, equation by equation (Table 3.2's
plane-plane -> line, plane-line -> point, slab rows, Fig. 3.5); the curved
parts are then folded in pairwise through ``TRANSLATION_RULES``, a table
keyed by the two manifold types.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from types import MappingProxyType
from typing import NamedTuple

import numpy as np

from cstr.solver.affine import AffineAccumulator, affine_rows
from cstr.solver.errors import InconsistentConstraints, UnsupportedCombination
from cstr.solver.geometry import vec3 as v3
from cstr.solver.geometry.rotations import (
    axis_angle_matrix,
    cross,
    normalize,
    rotation_angle,
)
from cstr.solver.geometry.tolerances import ANGLE_TOL, LENGTH_TOL
from cstr.solver.manifolds.bounded import (
    Annulus,
    CylinderIntersection,
    Ellipse,
    Polytope,
    Shell,
    ThickCylinder,
)
from cstr.solver.manifolds.rotation import (
    SO3,
    FixedRotation,
    OneAngle,
    OneAngleMinMax,
    OneParallel,
    OneParallelArc,
    RotationManifold,
)
from cstr.solver.manifolds.translation import (
    R3,
    Circle,
    Cylinder,
    Line,
    Plane,
    Point,
    PointSet,
    Sphere,
    TranslationManifold,
    Union,
)

__all__ = [
    "Tagged",
    "DiscreteRotations",
    "combine_rotations",
    "combine_translations",
    "combine_slabs",
    "combine_affine",
    "TRANSLATION_RULES",
]


class Tagged(NamedTuple):
    """A part with the name of the constraint it came from."""

    item: object
    source: str


class DiscreteRotations(RotationManifold):
    """A finite set of rotations (0 DoF); projection picks the closest (Section 2.4.5)."""

    name = "TwoParallel"
    dof = 0

    def __init__(self, rotations: np.ndarray) -> None:
        self.rotations = np.array(rotations, dtype=float)
        self.rotations.setflags(write=False)

    def tangent(self, R: np.ndarray) -> np.ndarray:
        """No axis."""
        return np.zeros((0, 3))

    def project(self, R: np.ndarray) -> np.ndarray:
        """The member geodesically closest to each input."""
        R = np.asarray(R, dtype=float)
        d = rotation_angle(R[..., None, :, :], self.rotations)
        return self.rotations[np.argmin(d, axis=-1)]

    def rotation_at(self, phi: np.ndarray) -> np.ndarray:
        """The first member for every (empty) parameter row."""
        phi = np.asarray(phi, dtype=float)
        return np.broadcast_to(self.rotations[0], phi.shape[:-1] + (3, 3)).copy()

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Members drawn uniformly."""
        return self.rotations[rng.integers(len(self.rotations), size=n)]

    def params(self) -> dict[str, object]:
        """The candidate rotations."""
        return {"rotations": self.rotations.tolist()}


def combine_rotations(
    parts: Sequence[Tagged],
) -> tuple[RotationManifold, set[int]]:
    """Fold rotation parts ``(w, b, lo, hi)`` into one rotation manifold.

    Rules (Tables 2.5, 3.2): none -> SO3; one parallel pair -> OneParallel;
    two non-parallel parallel pairs -> TwoParallel (R_vv, eq. A.4); an angle
    part -> OneAngle; an angle part on a OneParallel -> at most two rotations
    (closed form of ``A + B cos(phi) + C sin(phi) = cos(theta)``); an angle band
    alone -> OneAngleMinMax, on a OneParallel -> an arc of it (OneParallelArc);
    any part on a fixed set is checked for consistency. Equalities are folded
    before bands.

    Args:
        parts: ``Tagged((w, b, lo, hi), constraint name)`` with unit (3,) ``w``
            (world) and ``b`` (body) directions, asking ``lo <= angle(w, R b) <= hi``.

    Returns:
        The manifold and the indices (into ``parts``) of redundant parts.
    """
    redundant: set[int] = set()
    order: Sequence[int] = range(len(parts))
    if len(parts) > 1:  # equalities first: parallel pairs (0), angles (1), then bands (2)
        ranks = [
            2
            if hi - lo > ANGLE_TOL
            else 0
            if abs(lo) <= ANGLE_TOL or abs(lo - math.pi) <= ANGLE_TOL
            else 1
            for (_, _, lo, hi), _ in parts
        ]
        order = sorted(order, key=ranks.__getitem__)
    state: _RotState | None = None
    if len(parts) > 1:  # two parallel pairs first (e.g. plane pairs): straight to TwoParallel
        state = _two_parallel(parts[order[0]], parts[order[1]])
        if state is not None:
            order = order[2:]
    for i in order:
        (w, b, lo, hi), name = parts[i]
        if type(w) is not tuple:
            w = v3.vec(w)
        if type(b) is not tuple:
            b = v3.vec(b)
        lo, hi = float(lo), float(hi)
        if hi - lo > ANGLE_TOL:
            if lo <= 0.0 and hi >= np.pi:
                redundant.add(i)  # every angle is allowed
                continue
            if state is None:
                state = _RotState(OneAngleMinMax(w, b, lo, hi), (name,), w, b, ((w, b, lo, hi),))
                continue
            state, was_redundant = _add_band(state, w, b, lo, hi, name)
        else:
            theta = lo
            parallel = abs(theta) <= ANGLE_TOL or abs(theta - math.pi) <= ANGLE_TOL
            if parallel and theta > _HALF:
                b, theta = (-b[0], -b[1], -b[2]), 0.0  # angle pi to b == angle 0 to -b
            if state is None:
                manifold = OneParallel(w, b) if parallel else OneAngle(w, b, theta)
                state = _new(_RotState, (manifold, (name,), w, b, ((w, b, theta, theta),)))
                continue
            state, was_redundant = _add_rotation(state, w, b, theta, name)
        if was_redundant:
            redundant.add(i)
    return (SO3() if state is None else state.manifold), redundant


def _two_parallel(first: Tagged, second: Tagged) -> _RotState | None:
    """The state ``combine_rotations`` reaches from two parallel pairs, if it is TwoParallel.

    The same checks and numbers as folding the first into a OneParallel and adding
    the second (:func:`_add_rotation`), without building the OneParallel; None when
    the pair is anything else (a band, an angle, parallel directions, a mismatch),
    which the general path then handles (and reports).
    """
    (w1, b1, lo1, hi1), name1 = first
    (w, b, lo, hi), name = second
    lo1, hi1, lo, hi = float(lo1), float(hi1), float(lo), float(hi)
    if hi1 - lo1 > ANGLE_TOL or hi - lo > ANGLE_TOL:
        return None
    if not (abs(lo1) <= ANGLE_TOL or abs(lo1 - math.pi) <= ANGLE_TOL):
        return None
    if not (abs(lo) <= ANGLE_TOL or abs(lo - math.pi) <= ANGLE_TOL):
        return None
    if type(w1) is not tuple:
        w1 = v3.vec(w1)
    if type(b1) is not tuple:
        b1 = v3.vec(b1)
    if type(w) is not tuple:
        w = v3.vec(w)
    if type(b) is not tuple:
        b = v3.vec(b)
    theta1 = lo1
    if theta1 > _HALF:
        b1, theta1 = (-b1[0], -b1[1], -b1[2]), 0.0  # angle pi to b == angle 0 to -b
    if lo > _HALF:
        b = (-b[0], -b[1], -b[2])
    # _parallel and v3.angle written out on shared cross products (|a x b| = |b x a|)
    (p0, p1, p2), (q0, q1, q2) = w1, w
    c0, c1, c2 = p1 * q2 - p2 * q1, p2 * q0 - p0 * q2, p0 * q1 - p1 * q0
    sin_w = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
    if sin_w <= ANGLE_TOL:
        return None
    cos_w = p0 * q0 + p1 * q1 + p2 * q2
    (p0, p1, p2), (q0, q1, q2) = b1, b
    c0, c1, c2 = p1 * q2 - p2 * q1, p2 * q0 - p0 * q2, p0 * q1 - p1 * q0
    sin_b = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
    if sin_b <= ANGLE_TOL:
        return None
    cos_b = p0 * q0 + p1 * q1 + p2 * q2
    if abs(math.atan2(sin_w, cos_w) - math.atan2(sin_b, cos_b)) > _SAME_ANGLE:
        return None
    rows = v3.two_vector_pair_rows(b1, b, w1, w)
    return _new(
        _RotState,
        (FixedRotation.of_rows(rows), (name1, name), w1, b1, ((w1, b1, theta1, theta1),)),
    )


def _add_band(
    state: _RotState, w: v3.Vec, b: v3.Vec, lo: float, hi: float, name: str
) -> tuple[_RotState, bool]:
    """Add ``lo <= angle(w, R b) <= hi`` to the rotation set folded so far."""
    m = state.manifold
    first = state.sources[0]
    grown = state.sources + (name,)

    def inside(angle: float) -> bool:
        return lo - _SAME_ANGLE <= angle <= hi + _SAME_ANGLE

    if _is(m, (FixedRotation, DiscreteRotations)):
        cands = [m.R] if type(m) is FixedRotation else list(m.rotations)
        ok = [inside(v3.angle(w, v3.matvec(R.tolist(), b))) for R in cands]
        if all(ok):
            return state, True
        if not any(ok):
            raise InconsistentConstraints(
                state.sources[-1], name, "the fixed orientation leaves the allowed angle range"
            )
        kept = [R for R, good in zip(cands, ok, strict=True) if good]
        man = FixedRotation(kept[0]) if len(kept) == 1 else DiscreteRotations(np.stack(kept))
        return _RotState(man, grown, state.w, state.b, state.parts), False
    if _is(m, (OneParallel, OneParallelArc)):
        base = m if _is(m, (OneParallel,)) else m.base
        w1, b1 = state.w, state.b
        if _parallel(w, w1) or _parallel(b, b1):
            if _parallel(w, w1):
                s = 1.0 if v3.dot(w, w1) > 0 else -1.0
                ang = v3.angle(v3.scale(s, b1), b)
            else:
                s = 1.0 if v3.dot(b, b1) > 0 else -1.0
                ang = v3.angle(w, v3.scale(s, w1))
            if inside(ang):
                return state, True
            raise InconsistentConstraints(
                first, name, "the angle they fix together lies outside the allowed range"
            )
        arcs = _band_on_circle(base, np.array(w), np.array(b), lo, hi)
        if _is(m, (OneParallelArc,)):
            arcs = _intersect_intervals(m.intervals, arcs)
        if not arcs:
            raise InconsistentConstraints(
                first, name, "no rotation about the first constraint's axis reaches the range"
            )
        if arcs == [(-np.pi, np.pi)]:
            return state, True
        return _RotState(OneParallelArc(base, arcs), grown, state.w, state.b, state.parts), False
    if _is(m, (OneAngleMinMax,)) and _parallel(w, state.w) and _parallel(b, state.b):
        if v3.dot(w, state.w) > 0 and v3.dot(b, state.b) > 0:
            lo2, hi2 = max(lo, m.theta_min), min(hi, m.theta_max)
            if lo2 > hi2 + _SAME_ANGLE:
                raise InconsistentConstraints(first, name, "their angle ranges do not overlap")
            man = OneAngleMinMax(m.w, m.b, lo2, max(lo2, hi2))
            return _RotState(man, grown, state.w, state.b, state.parts), False
    return _angle_set(state, (w, b, lo, hi), name), False


def _band_on_circle(
    m: OneParallel, w: np.ndarray, b: np.ndarray, lo: float, hi: float
) -> list[tuple[float, float]]:
    """Intervals of ``phi`` in [-pi, pi] where ``lo <= angle(w, R_AA(w1, phi) R_0 b) <= hi``."""
    k = np.asarray(m.w)
    R0 = np.asarray(m.rotation_at(np.zeros((1,)))).reshape(3, 3)
    bp = R0 @ b
    b_perp = bp - np.dot(k, bp) * k
    A = float(np.dot(w, k) * np.dot(k, bp))
    B = float(np.dot(w, b_perp))
    C = float(np.dot(w, cross(k, b_perp)))
    rho = float(np.hypot(B, C))
    base = float(np.arctan2(C, B))
    cuts = [-np.pi, np.pi]
    for c in (np.cos(lo), np.cos(hi)):
        if rho > 0 and abs((c - A) / rho) <= 1:
            d = float(np.arccos((c - A) / rho))
            cuts += [
                float(np.angle(np.exp(1j * (base + d)))),
                float(np.angle(np.exp(1j * (base - d)))),
            ]
    cuts = sorted(cuts)
    out: list[tuple[float, float]] = []
    for a, z in zip(cuts[:-1], cuts[1:], strict=True):
        if z - a <= 1e-12:
            continue
        mid = (a + z) / 2
        ang = float(np.arccos(np.clip(A + B * np.cos(mid) + C * np.sin(mid), -1, 1)))
        if lo - 1e-12 <= ang <= hi + 1e-12:
            if out and abs(out[-1][1] - a) <= 1e-12:
                out[-1] = (out[-1][0], z)
            else:
                out.append((a, z))
    return out


def _intersect_intervals(
    a: list[tuple[float, float]], b: list[tuple[float, float]]
) -> list[tuple[float, float]]:
    out = []
    for a0, a1 in a:
        for b0, b1 in b:
            lo, hi = max(a0, b0), min(a1, b1)
            if hi > lo:
                out.append((lo, hi))
    return sorted(out)


class _RotState(NamedTuple):
    manifold: RotationManifold
    sources: tuple[str, ...]
    w: v3.Vec  # the first part's directions, as float tuples
    b: v3.Vec
    parts: tuple = ()  # every (w, b, lo, hi) folded so far, for AngleSet


def _angle_set(state: _RotState, part: tuple, name: str) -> _RotState:
    """Fold a part with independent axes into an AngleSet (TwoAngle, ThreeAngle, MinMax)."""
    from cstr.solver.errors import NoSolution
    from cstr.solver.manifolds.angles import AngleSet

    parts = state.parts + (part,)
    man = AngleSet([(np.array(w), np.array(b), lo, hi) for w, b, lo, hi in parts])
    try:
        man.project(np.eye(3))
    except NoSolution:
        raise InconsistentConstraints(
            state.sources[-1], name, "no orientation satisfies their angles together"
        ) from None
    return state._replace(manifold=man, sources=state.sources + (name,), parts=parts)


_HALF = np.pi / 2
_new = tuple.__new__  # a NamedTuple from all its fields, without its Python-level __new__
_SAME_ANGLE = 1e-7  # rad: two angles this close are equal when checking consistency


def _angle_set_type() -> type:
    from cstr.solver.manifolds.angles import AngleSet

    return AngleSet


def _is(m: RotationManifold, classes: tuple[type, ...]) -> bool:
    """``isinstance(m, classes)``, by exact type for the manifolds combined here.

    A negative ``isinstance`` against these (ABC) classes costs about half a
    microsecond, paid several times per rotation part on the exact solver's cold path.
    None of the exact types below derives from another, so membership decides.
    """
    t = type(m)
    if t in _ROTATION_TYPES:
        return t in classes
    return isinstance(m, classes)


_ROTATION_TYPES = frozenset(
    (SO3, OneParallel, OneParallelArc, FixedRotation, DiscreteRotations, OneAngle, OneAngleMinMax)
)


def _is_parallel(theta: float) -> bool:
    return abs(theta) <= ANGLE_TOL or abs(theta - np.pi) <= ANGLE_TOL


def _parallel(a: v3.Vec, b: v3.Vec) -> bool:
    """``|a x b| <= ANGLE_TOL`` for unit float triples (written out: called per part pair)."""
    (a0, a1, a2), (b0, b1, b2) = a, b
    c0, c1, c2 = a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0
    return math.sqrt(c0 * c0 + c1 * c1 + c2 * c2) <= ANGLE_TOL


def _add_rotation(
    state: _RotState, w: v3.Vec, b: v3.Vec, theta: float, name: str
) -> tuple[_RotState, bool]:
    m = state.manifold
    first = state.sources[0]
    grown = state.sources + (name,)
    kind = type(m)
    if kind is FixedRotation:  # the common case first: is the fixed member consistent?
        (r0, r1, r2), (r3, r4, r5), (r6, r7, r8) = m.rows
        (w0, w1_, w2), (b0, b1_, b2) = w, b
        a0 = r0 * b0 + r1 * b1_ + r2 * b2  # a = R b; angle(w, a) as v3.angle
        a1 = r3 * b0 + r4 * b1_ + r5 * b2
        a2 = r6 * b0 + r7 * b1_ + r8 * b2
        c0, c1, c2 = w1_ * a2 - w2 * a1, w2 * a0 - w0 * a2, w0 * a1 - w1_ * a0
        ang = math.atan2(math.sqrt(c0 * c0 + c1 * c1 + c2 * c2), w0 * a0 + w1_ * a1 + w2 * a2)
        if abs(ang - theta) <= _SAME_ANGLE:
            return state, True
        raise InconsistentConstraints(
            state.sources[-1],
            name,
            "the orientation fixed by the first cannot satisfy the direction "
            "relation of the second",
        )
    if _is(m, (DiscreteRotations,)):
        cands = list(m.rotations)
        ok = [abs(v3.angle(w, v3.matvec(R.tolist(), b)) - theta) <= _SAME_ANGLE for R in cands]
        if all(ok):
            return state, True
        if not any(ok):
            raise InconsistentConstraints(
                state.sources[-1],
                name,
                "the orientation fixed by the first cannot satisfy the direction "
                "relation of the second",
            )
        kept = [R for R, good in zip(cands, ok, strict=True) if good]
        man = FixedRotation(kept[0]) if len(kept) == 1 else DiscreteRotations(np.stack(kept))
        return _RotState(man, grown, state.w, state.b, state.parts), False
    w1, b1 = state.w, state.b
    if _is(m, (OneParallel,)):
        if _parallel(w, w1):
            # angle(w, R b) = angle(s w1, R b) = angle(s b1, b): constant on the manifold
            s = 1.0 if v3.dot(w, w1) > 0 else -1.0
            if abs(v3.angle(v3.scale(s, b1), b) - theta) <= _SAME_ANGLE:
                return state, True
            raise InconsistentConstraints(
                first,
                name,
                "both relate directions about the same fixed axis but ask for different angles",
            )
        if _parallel(b, b1):
            s = 1.0 if v3.dot(b, b1) > 0 else -1.0
            if abs(v3.angle(w, v3.scale(s, w1)) - theta) <= _SAME_ANGLE:
                return state, True
            raise InconsistentConstraints(
                first,
                name,
                "both constrain the same body direction towards incompatible fixed directions",
            )
        if _is_parallel(theta):
            if abs(v3.angle(w1, w) - v3.angle(b1, b)) > _SAME_ANGLE:
                raise InconsistentConstraints(
                    first,
                    name,
                    "the angle between the fixed directions differs from the angle "
                    "between the constrained ones",
                )
            rows = v3.two_vector_pair_rows(b1, b, w1, w)
            return _new(_RotState, (FixedRotation.of_rows(rows), grown, w1, b1, state.parts)), False
        man = _parallel_and_angle(m, np.array(w), np.array(b), theta, first, name)
        return _RotState(man, grown, state.w, state.b, state.parts), False
    if _is(m, (OneAngle,)):
        if _parallel(w, w1) and _parallel(b, b1) and v3.dot(w, w1) > 0 and v3.dot(b, b1) > 0:
            if abs(theta - m.theta) <= _SAME_ANGLE:
                return state, True
            raise InconsistentConstraints(
                first, name, "the same pair of directions is asked for two different angles"
            )
        return _angle_set(state, (w, b, theta, theta), name), False
    if isinstance(m, (OneAngleMinMax, _angle_set_type())):
        return _angle_set(state, (w, b, theta, theta), name), False
    raise AssertionError(f"unexpected rotation manifold {m!r}")  # pragma: no cover


def _parallel_and_angle(
    m: OneParallel, w: np.ndarray, b: np.ndarray, theta: float, first: str, name: str
) -> RotationManifold:
    """Rotations ``R_AA(w1, phi) R_0`` of a OneParallel with ``angle(w, R b) = theta``.

    With ``b' = R_0 b`` split along the axis ``k = w1``:
    ``w . R b = (w.k)(k.b') + (w.b'_perp) cos(phi) + (w.(k x b'_perp)) sin(phi)``.
    """
    k = np.asarray(m.w)
    R0 = np.asarray(m.rotation_at(np.zeros((1,)))).reshape(3, 3)
    bp = R0 @ b
    b_perp = bp - np.dot(k, bp) * k
    A = np.dot(w, k) * np.dot(k, bp)
    B = np.dot(w, b_perp)
    C = np.dot(w, cross(k, b_perp))
    rho = float(np.hypot(B, C))
    x = (np.cos(theta) - A) / rho if rho > 0 else np.inf
    if abs(x) > 1 + 1e-9:
        raise InconsistentConstraints(
            first,
            name,
            "no rotation about the first constraint's axis reaches the angle asked by the second",
        )
    x = float(np.clip(x, -1.0, 1.0))
    base = np.arctan2(C, B)
    delta = np.arccos(x)
    phis = [base + delta] if delta <= ANGLE_TOL else [base + delta, base - delta]
    Rs = np.stack([axis_angle_matrix(k, p) @ R0 for p in phis])
    return FixedRotation(Rs[0], "Fixed") if len(Rs) == 1 else DiscreteRotations(Rs)


# --- translation -------------------------------------------------------------------------

TransRule = Callable[
    [TranslationManifold, TranslationManifold], "TranslationManifold | bool | None"
]
"""A rule returns the intersection, ``True`` if the second adds nothing (redundant),
``False`` if the two are disjoint (inconsistent), or ``None`` if it has no answer."""


_KINDS: Mapping[type, str] = MappingProxyType(
    {Point: "point", Line: "line", Plane: "plane", Polytope: "slabs"}
)


def _kind(m: TranslationManifold) -> str:
    """``point``, ``line``, ``plane`` (affine), ``slabs`` (a Polytope) or ``curved``.

    Looked up by exact type first: ``isinstance`` against these (ABC) classes is
    slow when it is false, and the combination asks it for every part.
    """
    kind = _KINDS.get(type(m))
    if kind is None:
        kind = next((k for t, k in _KINDS.items() if isinstance(m, t)), "curved")
    return kind


def _rows(m: TranslationManifold, kind: str | None = None) -> list:
    """Equations ``n . x = v`` of an affine manifold (point, line or plane)."""
    kind = kind or _kind(m)
    if kind == "point":
        return affine_rows("point", m._p, None)
    if kind == "line":
        return affine_rows("line", m._p, m._a)
    return affine_rows("plane", m._p, m._n)


def _affine_result(acc: AffineAccumulator) -> TranslationManifold:
    """The manifold of an accumulated intersection: R3, plane, line or point by its rank."""
    if acc.rank == 0:
        return R3()
    x = (acc.x[0], acc.x[1], acc.x[2])
    if acc.rank == 1:
        return Plane(x, acc.basis[0][0])
    if acc.rank == 2:
        return Line(x, v3.cross(acc.basis[0][0], acc.basis[1][0]))
    return Point(x)


def intersect_affine(
    m1: TranslationManifold, m2: TranslationManifold
) -> TranslationManifold | bool:
    """Intersection of two affine sets (point, line, plane): the manifold, True or False.

    True means ``m2`` contains ``m1`` (redundant), False that they are disjoint.
    """
    acc = AffineAccumulator()
    acc.add(_rows(m1), "1")
    status, _ = acc.add(_rows(m2), "2")
    if status == "contradicts":
        return False
    if status == "redundant":
        return True
    return _affine_result(acc)


def _point_in(m1: TranslationManifold, m2: TranslationManifold) -> bool:
    """A point (or point set) against any manifold: redundant if on it, else disjoint."""
    return bool(m2.contains(m1.p, tol=LENGTH_TOL * 10))


def _in_point(m1: TranslationManifold, m2: TranslationManifold) -> TranslationManifold | bool:
    return m2 if bool(m1.contains(m2.p, tol=LENGTH_TOL * 10)) else False


def _points_filter(m1: TranslationManifold, m2: TranslationManifold) -> TranslationManifold | bool:
    pts = m1.points
    ok = m2.contains(pts, tol=LENGTH_TOL * 10)
    if ok.all():
        return True
    if not ok.any():
        return False
    return Point(pts[ok][0]) if ok.sum() == 1 else PointSet(pts[ok])


def _plane_sphere(pl: Plane, sp: Sphere) -> TranslationManifold | bool:
    d = float(np.dot(sp.p - pl.p, pl.n))
    centre = sp.p - d * pl.n
    if abs(abs(d) - sp.r) <= LENGTH_TOL:
        return Point(centre)
    if abs(d) > sp.r:
        return False
    return Circle(centre, pl.n, float(np.sqrt(sp.r**2 - d**2)))


def _plane_cylinder(pl: Plane, cy: Cylinder) -> TranslationManifold | bool | None:
    c = abs(float(np.dot(pl.n, cy.a)))
    if abs(c - 1) <= ANGLE_TOL:
        s = float(np.dot(pl.p - cy.p, cy.a))
        if cy.h is not None and abs(s) > cy.h / 2 + LENGTH_TOL:
            return False
        return Circle(cy.p + s * cy.a, cy.a, cy.r)
    return None  # ellipse or line pair: Table 3.2 inequality rows (next issue)


def _line_quadric_points(line: Line, m: TranslationManifold) -> TranslationManifold | bool | None:
    """A line against a sphere, cylinder or circle: at most two points."""
    p, a = line.p, line.a
    if isinstance(m, Sphere):
        d = p - m.p
        bq, cq = float(np.dot(a, d)), float(np.dot(d, d) - m.r**2)
    elif isinstance(m, Cylinder):
        if abs(abs(float(np.dot(a, m.a))) - 1) <= ANGLE_TOL:
            dist = float(np.linalg.norm((p - m.p) - np.dot(p - m.p, m.a) * m.a))
            return (
                True
                if abs(dist - m.r) <= LENGTH_TOL * 10 and m.h is None
                else (False if abs(dist - m.r) > LENGTH_TOL * 10 else None)
            )
        d = p - m.p
        a_perp = a - np.dot(a, m.a) * m.a
        d_perp = d - np.dot(d, m.a) * m.a
        aa = float(np.dot(a_perp, a_perp))
        bq = float(np.dot(a_perp, d_perp)) / aa
        cq = (float(np.dot(d_perp, d_perp)) - m.r**2) / aa
    elif isinstance(m, Circle):
        pl = Plane(m.p, m.n)
        hit = intersect_affine(line, pl)
        if hit is True:  # line in the circle's plane
            sph = Sphere(m.p, m.r)
            return _line_quadric_points(line, sph)
        if hit is False:
            return False
        return hit if bool(m.contains(hit.p, tol=LENGTH_TOL * 10)) else False
    else:
        return None
    disc = bq * bq - cq
    if disc < -LENGTH_TOL:
        return False
    if disc <= LENGTH_TOL**2:
        pts = np.array([p - bq * a])
    else:
        r = np.sqrt(disc)
        pts = np.stack([p + (-bq - r) * a, p + (-bq + r) * a])
    if isinstance(m, Cylinder) and m.h is not None:
        pts = pts[m.contains(pts, tol=LENGTH_TOL * 10)]
        if len(pts) == 0:
            return False
    return Point(pts[0]) if len(pts) == 1 else PointSet(pts)


def _sphere_sphere(s1: Sphere, s2: Sphere) -> TranslationManifold | bool | None:
    d = s2.p - s1.p
    dist = float(np.linalg.norm(d))
    if dist <= LENGTH_TOL:
        return True if abs(s1.r - s2.r) <= LENGTH_TOL else False
    if dist > s1.r + s2.r + LENGTH_TOL or dist < abs(s1.r - s2.r) - LENGTH_TOL:
        return False
    n = d / dist
    x = (dist**2 + s1.r**2 - s2.r**2) / (2 * dist)
    r2 = s1.r**2 - x**2
    if r2 <= LENGTH_TOL**2:
        return Point(s1.p + x * n)
    return Circle(s1.p + x * n, n, float(np.sqrt(r2)))


def _plane_thick_cylinder(pl: Plane, cy: ThickCylinder) -> TranslationManifold | bool | None:
    """Plane normal to a thick cylinder's axis -> annulus (Table 3.2, circle row with bounds)."""
    c = abs(float(np.dot(pl.n, cy.a)))
    if abs(c - 1) > ANGLE_TOL:
        return None  # an elliptic annulus: no manifold for it yet
    s = float(np.dot(pl.p - cy.p, cy.a))
    if not cy.s_min - LENGTH_TOL <= s <= cy.s_max + LENGTH_TOL:
        return False
    return Annulus(cy.p + s * cy.a, cy.a, cy.r_min, cy.r_max)


def _plane_cylinder_any(pl: Plane, cy: Cylinder) -> TranslationManifold | bool | None:
    """Plane and cylinder surface: a circle when normal to the axis, else an ellipse."""
    c = abs(float(np.dot(pl.n, cy.a)))
    if abs(c - 1) <= ANGLE_TOL or c <= ANGLE_TOL:
        return _plane_cylinder(pl, cy)
    if cy.h is not None:
        return None
    t = float(np.dot(pl.p - cy.p, pl.n) / np.dot(cy.a, pl.n))
    centre = cy.p + t * cy.a
    minor = normalize(cross(cy.a, pl.n))
    major = cross(pl.n, minor)
    return Ellipse(centre, pl.n, major, cy.r / c, cy.r)


def _plane_shell(pl: Plane, sh: Shell) -> TranslationManifold | bool:
    """Plane through a spherical shell -> annulus (or disc)."""
    d = abs(float(np.dot(sh.p - pl.p, pl.n)))
    if d > sh.r_max + LENGTH_TOL:
        return False
    centre = sh.p - float(np.dot(sh.p - pl.p, pl.n)) * pl.n
    r_lo = float(np.sqrt(max(sh.r_min**2 - d**2, 0.0)))
    r_hi = float(np.sqrt(max(sh.r_max**2 - d**2, 0.0)))
    return Point(centre) if r_hi <= LENGTH_TOL else Annulus(centre, pl.n, r_lo, r_hi)


def _slab_along_axis(sl: Polytope, cy: TranslationManifold) -> TranslationManifold | bool | None:
    """A slab normal to a (thick) cylinder's axis bounds it axially (Table 3.2, last row)."""
    if len(sl.E) or len(sl.N) != 1:
        return None
    n = sl.N[0]
    c = float(np.dot(n, cy.a))
    if abs(abs(c) - 1) > ANGLE_TOL:
        return None
    # axial coordinate: (x - p) . a for a cylinder, a . x for a CylinderIntersection
    base = 0.0 if isinstance(cy, CylinderIntersection) else float(np.dot(n, cy.p))
    lo, hi = (sl.lo[0] - base) / c, (sl.hi[0] - base) / c
    lo, hi = min(lo, hi), max(lo, hi)
    if isinstance(cy, (ThickCylinder, CylinderIntersection)):
        if hi < cy.s_min - LENGTH_TOL or lo > cy.s_max + LENGTH_TOL:
            return False
        return cy.with_axial_bounds(lo, hi)
    half = math.inf if cy.h is None else cy.h / 2
    lo, hi = max(lo, -half), min(hi, half)
    if lo > hi + LENGTH_TOL:
        return False
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return None
    return Cylinder(cy.p + (lo + hi) / 2 * cy.a, cy.a, cy.r, hi - lo)


def _as_intersection(m: TranslationManifold) -> CylinderIntersection:
    if isinstance(m, CylinderIntersection):
        return m
    base = float(m.a @ m.p)
    return CylinderIntersection(
        m.a, m.p[None], [m.r_min], [m.r_max], base + m.s_min, base + m.s_max
    )


def _parallel_thick_cylinders(
    m1: TranslationManifold, m2: TranslationManifold
) -> TranslationManifold | bool | None:
    """Thick cylinders with parallel axes -> their intersection (annuli in the normal plane)."""
    if abs(abs(float(np.dot(m1.a, m2.a))) - 1) > ANGLE_TOL:
        return None
    a, b = _as_intersection(m1), _as_intersection(m2)
    out = CylinderIntersection(
        a.a,
        np.vstack([a.c, b.c]),
        np.concatenate([a.r_min, b.r_min]),
        np.concatenate([a.r_max, b.r_max]),
        max(a.s_min, b.s_min),
        min(a.s_max, b.s_max),
    )
    if out.s_min > out.s_max + LENGTH_TOL or out.is_empty():
        return False
    return out


def _same_shape(m1: TranslationManifold, m2: TranslationManifold) -> bool:
    """True if two curved manifolds of one type are the same set (redundant)."""
    pts = m2.sample(8, np.random.default_rng(0), extent=1.0)
    back = m1.sample(8, np.random.default_rng(1), extent=1.0)
    return bool(m1.contains(pts, 1e-8).all() and m2.contains(back, 1e-8).all())


def _swap(rule: Callable) -> Callable:
    return lambda a, b: rule(b, a)


TRANSLATION_RULES: Mapping[tuple[type, type], TransRule] = MappingProxyType(
    {
        (Plane, Sphere): _plane_sphere,
        (Sphere, Plane): _swap(_plane_sphere),
        (Plane, Cylinder): _plane_cylinder_any,
        (Cylinder, Plane): _swap(_plane_cylinder_any),
        (Plane, ThickCylinder): _plane_thick_cylinder,
        (Plane, Shell): _plane_shell,
        (Polytope, ThickCylinder): _slab_along_axis,
        (Polytope, CylinderIntersection): _slab_along_axis,
        (ThickCylinder, ThickCylinder): _parallel_thick_cylinders,
        (CylinderIntersection, ThickCylinder): _parallel_thick_cylinders,
        (Polytope, Cylinder): _slab_along_axis,
        (Line, Sphere): _line_quadric_points,
        (Line, Cylinder): _line_quadric_points,
        (Line, Circle): _line_quadric_points,
        (Sphere, Line): _swap(_line_quadric_points),
        (Cylinder, Line): _swap(_line_quadric_points),
        (Circle, Line): _swap(_line_quadric_points),
        (Sphere, Sphere): _sphere_sphere,
    }
)
"""(type of current manifold, type of curved next) -> rule. Affine parts never get
here (they are accumulated first); Point, PointSet and Union are handled generically
(membership tests, member by member), identical curved shapes are redundant."""


def _distribute(m1: TranslationManifold, m2: TranslationManifold):
    """Intersect with a Union member by member (drop disjoint members)."""
    unions_first = isinstance(m1, Union)
    members = m1.members if unions_first else m2.members
    out = []
    for m in members:
        a, b = (m, m2) if unions_first else (m1, m)
        rule = _rule_for(a, b)
        res = None if rule is None else rule(a, b)
        if res is None:
            return None
        if res is True:
            if not unions_first:
                return True  # one member contains the current set: the union adds nothing
            res = m
        if res is not False:
            out.append(res)
    if not out:
        return False
    return out[0] if len(out) == 1 else Union(out)


def _rule_for(m1: TranslationManifold, m2: TranslationManifold):
    if isinstance(m1, Union) or isinstance(m2, Union):
        return _distribute
    if isinstance(m1, Point):
        return lambda a, b: True if _point_in(a, b) else False
    if isinstance(m2, Point):
        return _in_point
    if isinstance(m1, PointSet):
        return _points_filter
    if isinstance(m2, PointSet):
        return _swap(_points_filter_keep)
    return TRANSLATION_RULES.get((type(m1), type(m2)))


def _points_filter_keep(m1: TranslationManifold, m2: TranslationManifold):
    res = _points_filter(m1, m2)
    return m1 if res is True else res


def _with_slabs(
    acc: AffineAccumulator,
    slabs: list[tuple[int, v3.Vec, float, float]],
    parts: Sequence[Tagged],
    redundant: set[int],
    sources: list[str],
) -> TranslationManifold:
    """Cut the accumulated affine set by slabs (Table 3.2 min-max rows, Fig. 3.5).

    A slab whose normal is fixed on the affine set is checked (redundant or
    contradicting); parallel slabs are merged; a slab squeezed to one value
    becomes an equality. The rest bound a :class:`Polytope`.
    """
    kept: list[tuple[int, v3.Vec, float, float]] = []
    for i, n, lo, hi in slabs:
        name = parts[i].source
        n0, n1, n2_ = n
        for j, (k, n2, lo2, hi2) in enumerate(kept):
            c = n0 * n2[0] + n1 * n2[1] + n2_ * n2[2]  # v3.dot(n, n2)
            if abs(abs(c) - 1) <= ANGLE_TOL:  # parallel: intersect the intervals along n2
                a, b = (lo, hi) if c > 0 else (-hi, -lo)
                new_lo, new_hi = max(lo2, a), min(hi2, b)
                if new_lo > new_hi + 10 * LENGTH_TOL:
                    raise InconsistentConstraints(
                        parts[k].source, name, "their bands do not overlap"
                    )
                if (new_lo, new_hi) == (lo2, hi2):
                    redundant.add(i)
                kept[j] = (k, n2, new_lo, max(new_lo, new_hi))
                break
        else:
            kept.append((i, n, lo, hi))
    open_slabs = []
    for i, n, lo, hi in kept:
        name = parts[i].source
        if hi - lo <= LENGTH_TOL:  # squeezed to a plane
            status, other = acc.add([(n, (lo + hi) / 2)], name)
            if status == "contradicts":
                raise InconsistentConstraints(other, name, "their positions do not meet")
            continue
        open_slabs.append((i, n, lo, hi))
    E = [e for e, _ in acc.basis]
    x = (acc.x[0], acc.x[1], acc.x[2])
    if not E:  # no equalities: every slab bounds the polytope
        if not open_slabs:
            return R3()
        return Polytope.of_floats(
            E,
            x,
            [n for _, n, _, _ in open_slabs],
            [lo for _, _, lo, _ in open_slabs],
            [hi for _, _, _, hi in open_slabs],
        )
    final_n, final_lo, final_hi = [], [], []
    for i, n, lo, hi in open_slabs:
        free = n
        for e in E:  # n's part along the affine set
            free = v3.sub(free, v3.scale(v3.dot(e, n), e))
        if v3.norm(free) <= ANGLE_TOL:  # constant on the affine set
            val = v3.dot(n, x)
            if not lo - 10 * LENGTH_TOL <= val <= hi + 10 * LENGTH_TOL:
                raise InconsistentConstraints(
                    acc.basis[-1][1],
                    parts[i].source,
                    "the band excludes every position the other constraint allows",
                )
            redundant.add(i)
            continue
        final_n.append(n)
        final_lo.append(lo)
        final_hi.append(hi)
    if not final_n:
        return _affine_result(acc)
    return Polytope.of_floats(E, x, final_n, final_lo, final_hi)


def combine_slabs(
    slabs: list[tuple[int, v3.Vec, float, float]], parts: Sequence[Tagged]
) -> tuple[TranslationManifold, set[int]]:
    """:func:`combine_translations` of parts that are all slabs without equalities.

    Args:
        slabs: ``(part index, unit normal, lo, hi)`` for every slab of every part
            (a Polytope with empty ``E`` gives one entry per normal), in part order.
        parts: the parts, for their constraint names (``Tagged(anything, name)``).

    Returns:
        The same intersection and redundant parts as ``combine_translations`` of
        those polytopes, without building them (the exact solver's cold path).
    """
    redundant: set[int] = set()
    return _with_slabs(AffineAccumulator(), slabs, parts, redundant, []), redundant


def combine_affine(
    rows: Sequence[list[tuple[v3.Vec, float]]],
    parts: Sequence[Tagged],
    shape_name: Callable[[object], str] = lambda item: item.name,
) -> tuple[TranslationManifold, set[int]]:
    """:func:`combine_translations` of affine parts (points, lines, planes) given as equations.

    Args:
        rows: each part's equations ``(n, v)`` (``n . x = v``, orthonormal ``n`` within a
            part, as :func:`~cstr.solver.affine.affine_rows`), in part order.
        parts: the parts (``Tagged(item, constraint name)``), for their names.
        shape_name: the manifold's name of a part's ``item``, for a message.

    Returns:
        The same intersection and redundant parts as ``combine_translations`` of the
        manifolds, without building them (the exact solver's cold path).
    """
    redundant: set[int] = set()
    acc = AffineAccumulator()
    for i, eqs in enumerate(rows):
        part = parts[i]
        status, other = acc.add(eqs, part.source)
        if status == "contradicts":
            raise InconsistentConstraints(
                other,
                part.source,
                f"their positions do not meet ({shape_name(part.item)} misses the others)",
            )
        if status == "redundant":
            redundant.add(i)
    return _affine_result(acc), redundant


def combine_translations(parts: Sequence[Tagged]) -> tuple[TranslationManifold, set[int]]:
    """Intersect translation manifolds of one anchor point (Table 3.2).

    The affine parts (points, lines, planes) are intersected together first,
    equation by equation (:class:`~cstr.solver.affine.AffineAccumulator`); the
    curved ones (circles, spheres, cylinders, point sets) are then folded in
    pairwise through ``TRANSLATION_RULES``.

    Args:
        parts: ``Tagged(TranslationManifold, constraint name)``, all in the world frame.

    Returns:
        The intersection and the indices of redundant parts.

    Raises:
        InconsistentConstraints: two parts do not intersect.
        UnsupportedCombination: no rule for a pair yet.
    """
    redundant: set[int] = set()
    acc = AffineAccumulator()
    sources: list[str] = []
    curved: list[int] = []
    slabs: list[tuple[int, v3.Vec, float, float]] = []
    for i, part in enumerate(parts):
        m = part.item
        kind = _kind(m)
        if kind == "slabs":
            eq = [(e, v3.dot(e, m._p)) for e in m._E]
            status, other = acc.add(eq, part.source) if eq else ("redundant", None)
            if status == "contradicts":
                raise InconsistentConstraints(other, part.source, "their positions do not meet")
            slabs += [(i, n, lo, hi) for n, lo, hi in zip(m._N, m._lo, m._hi, strict=True)]
            if status == "reduced":
                sources.append(part.source)
            continue
        if kind == "curved":
            curved.append(i)
            continue
        status, other = acc.add(_rows(m, kind), part.source)
        if status == "contradicts":
            raise InconsistentConstraints(
                other, part.source, f"their positions do not meet ({m.name} misses the others)"
            )
        if status == "redundant":
            redundant.add(i)
        else:
            sources.append(part.source)
    current = _with_slabs(acc, slabs, parts, redundant, sources)
    if not curved:
        return current, redundant
    curved.sort(key=lambda i: parts[i].item.dof)
    if acc.rank == 0 and not slabs:
        first = curved.pop(0)
        current = parts[first].item
        sources.append(parts[first].source)
    for i in curved:
        nxt: TranslationManifold = parts[i].item
        name = parts[i].source
        rule = _rule_for(current, nxt)
        result = None if rule is None else rule(current, nxt)
        if result is None and type(current) is type(nxt) and _same_shape(current, nxt):
            result = True
        if result is None:
            raise UnsupportedCombination(
                [sources[-1], name],
                f"no combination rule for {current.name} with {nxt.name} yet",
            )
        if result is True:
            redundant.add(i)
            continue
        if result is False:
            raise InconsistentConstraints(
                sources[-1],
                name,
                f"their positions do not meet ({current.name} and {nxt.name} are disjoint)",
            )
        current = result
        sources.append(name)
    return current, redundant
