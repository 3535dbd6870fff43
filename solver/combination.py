"""Combination rules (thesis Table 3.2): reduce constraint parts to one manifold.

Rotation parts ``angle(w, R b) = theta`` (``w`` world, ``b`` body) are folded
into a rotation manifold; translation parts, once the rotation is known, are
translation manifolds of the anchor point that are intersected pairwise.
Every rule also checks consistency: a contradicting pair raises
:class:`InconsistentConstraints` naming both constraints; a part implied by
the others is recorded as redundant.

The translation rules are a table keyed by the two manifold types
(``TRANSLATION_RULES``); the affine ones (point, line, plane) share one
linear-algebra rule, which covers Table 3.2's plane-plane -> line and
plane-line -> point rows and their degenerate cases.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from types import MappingProxyType
from typing import NamedTuple

import numpy as np

from cstr.solver.errors import InconsistentConstraints, UnsupportedCombination
from cstr.solver.geometry.rotations import (
    angle_between,
    axis_angle_matrix,
    cross,
    normalize,
    rotation_angle,
    two_vector_pair_rotation,
)
from cstr.solver.geometry.tolerances import ANGLE_TOL, LENGTH_TOL
from cstr.solver.manifolds.rotation import (
    SO3,
    FixedRotation,
    OneAngle,
    OneParallel,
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
)

__all__ = [
    "Tagged",
    "DiscreteRotations",
    "combine_rotations",
    "combine_translations",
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


class _RotState(NamedTuple):
    manifold: RotationManifold
    sources: tuple[str, ...]


def combine_rotations(
    parts: Sequence[Tagged],
) -> tuple[RotationManifold, set[int]]:
    """Fold rotation parts ``(w, b, theta)`` into one rotation manifold.

    Rules (Tables 2.5, 3.2): none -> SO3; one parallel pair -> OneParallel;
    two non-parallel parallel pairs -> TwoParallel (R_vv, eq. A.4); an angle
    part -> OneAngle; an angle part on a OneParallel -> at most two rotations
    (closed form of ``A + B cos(phi) + C sin(phi) = cos(theta)``); any part on a
    fixed set is checked for consistency.

    Args:
        parts: ``Tagged(RotationPart-like (w, b, theta), constraint name)``.

    Returns:
        The manifold and the indices (into ``parts``) of redundant parts.
    """
    redundant: set[int] = set()
    order = sorted(range(len(parts)), key=lambda i: 0 if _is_parallel(parts[i].item[2]) else 1)
    state: _RotState | None = None
    for i in order:
        w, b, theta = parts[i].item
        w, b = normalize(np.asarray(w, float)), normalize(np.asarray(b, float))
        name = parts[i].source
        if _is_parallel(theta) and theta > _HALF:
            b, theta = -b, 0.0  # angle pi to b == angle 0 to -b
        if state is None:
            if _is_parallel(theta):
                state = _RotState(OneParallel(w, b), (name,))
            else:
                state = _RotState(OneAngle(w, b, theta), (name,))
            continue
        state, was_redundant = _add_rotation(state, w, b, float(theta), name)
        if was_redundant:
            redundant.add(i)
    return (SO3() if state is None else state.manifold), redundant


_HALF = np.pi / 2


def _is_parallel(theta: float) -> bool:
    return abs(theta) <= ANGLE_TOL or abs(theta - np.pi) <= ANGLE_TOL


def _check_fixed(rotations: np.ndarray, w: np.ndarray, b: np.ndarray, theta: float) -> np.ndarray:
    """Mask of candidate rotations (K, 3, 3) with ``angle(w, R b) == theta``."""
    rb = rotations @ b
    ang = np.arctan2(np.linalg.norm(cross(w, rb), axis=-1), rb @ w)
    return np.abs(ang - theta) <= 1e-7


def _add_rotation(
    state: _RotState, w: np.ndarray, b: np.ndarray, theta: float, name: str
) -> tuple[_RotState, bool]:
    m = state.manifold
    first = state.sources[0]
    if isinstance(m, (FixedRotation, DiscreteRotations)):
        cands = m.R[None] if isinstance(m, FixedRotation) else m.rotations
        ok = _check_fixed(cands, w, b, theta)
        if ok.all():
            return state, True
        if not ok.any():
            raise InconsistentConstraints(
                state.sources[-1],
                name,
                "the orientation fixed by the first cannot satisfy the direction "
                "relation of the second",
            )
        kept = cands[ok]
        man = FixedRotation(kept[0]) if len(kept) == 1 else DiscreteRotations(kept)
        return _RotState(man, state.sources + (name,)), False
    if isinstance(m, OneParallel):
        w1, b1 = np.asarray(m.w), np.asarray(m.b)
        cw, cb = float(np.dot(w, w1)), float(np.dot(b, b1))
        if abs(abs(cw) - 1) <= ANGLE_TOL**2 * 10 or _angle_par(w, w1):
            # angle(w, R b) = angle(s w1, R b) = angle(s b1, b): constant on the manifold
            s = np.sign(cw)
            if abs(angle_between(s * b1, b) - theta) <= 1e-7:
                return state, True
            raise InconsistentConstraints(
                first,
                name,
                "both relate directions about the same fixed axis but ask for different angles",
            )
        if _angle_par(b, b1):
            s = np.sign(cb)
            if abs(angle_between(w, s * w1) - theta) <= 1e-7:
                return state, True
            raise InconsistentConstraints(
                first,
                name,
                "both constrain the same body direction towards incompatible fixed directions",
            )
        if _is_parallel(theta):
            if abs(angle_between(w1, w) - angle_between(b1, b)) > 1e-7:
                raise InconsistentConstraints(
                    first,
                    name,
                    "the angle between the fixed directions differs from the angle "
                    "between the constrained ones",
                )
            R = two_vector_pair_rotation(b1, b, w1, w)
            return _RotState(FixedRotation(R), state.sources + (name,)), False
        return _RotState(
            _parallel_andangle_between(m, w, b, theta, first, name), state.sources + (name,)
        ), False
    if isinstance(m, OneAngle):
        same = (
            _angle_par(w, np.asarray(m.w))
            and _angle_par(b, np.asarray(m.b))
            and abs(angle_between(w, m.w) - 0) <= 1e-7
            and abs(angle_between(b, m.b)) <= 1e-7
        )
        if same:
            if abs(theta - m.theta) <= 1e-7:
                return state, True
            raise InconsistentConstraints(
                first, name, "the same pair of directions is asked for two different angles"
            )
        raise UnsupportedCombination(
            [first, name],
            "two angle constraints need the TwoAngle rotation manifold (Table 2.5), "
            "not available in the exact solver yet",
        )
    raise AssertionError(f"unexpected rotation manifold {m!r}")  # pragma: no cover


def _angle_par(a: np.ndarray, b: np.ndarray) -> bool:
    return float(np.linalg.norm(cross(a, b))) <= ANGLE_TOL


def _parallel_andangle_between(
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


def _affine_normals(m: TranslationManifold) -> tuple[np.ndarray, np.ndarray]:
    """(k, 3) unit normals N and values N p so that the set is ``{x : N x = N p}``."""
    if isinstance(m, Point):
        N = np.eye(3)
        return N, N @ m.p
    if isinstance(m, Line):
        from cstr.solver.geometry.rotations import perpendicular_basis

        b1, b2 = perpendicular_basis(m.a)
        N = np.stack([b1, b2])
        return N, N @ m.p
    if isinstance(m, Plane):
        N = m.n[None, :]
        return N, N @ m.p
    raise TypeError(m)


def intersect_affine(
    m1: TranslationManifold, m2: TranslationManifold
) -> TranslationManifold | bool:
    """Intersection of two affine sets (point, line, plane) by least squares.

    Rows of both normal systems are stacked; the rank of the stack gives the
    kind of the intersection, the residual whether it is empty.
    """
    N1, v1 = _affine_normals(m1)
    N2, v2 = _affine_normals(m2)
    A = np.vstack([N1, N2])
    b = np.concatenate([v1, v2])
    U, S, Vt = np.linalg.svd(A, full_matrices=False)
    rank = int(np.sum(S > 1e-9))
    x = Vt[:rank].T @ ((U[:, :rank].T @ b) / S[:rank])
    if np.max(np.abs(A @ x - b)) > LENGTH_TOL * 10:
        return False
    if rank == len(N1):  # the rows of N1 are orthonormal: its rank is its length
        return True
    if rank == 3:
        return Point(x)
    if rank == 2:
        return Line(x, cross(Vt[0], Vt[1]))
    return Plane(x, Vt[0])  # pragma: no cover - rank 1 means both are the same plane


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


def _same_shape(m1: TranslationManifold, m2: TranslationManifold) -> bool:
    """True if two curved manifolds of one type are the same set (redundant)."""
    pts = m2.sample(8, np.random.default_rng(0), extent=1.0)
    back = m1.sample(8, np.random.default_rng(1), extent=1.0)
    return bool(m1.contains(pts, 1e-8).all() and m2.contains(back, 1e-8).all())


def _swap(rule: Callable) -> Callable:
    return lambda a, b: rule(b, a)


_AFFINE = (Point, Line, Plane)

TRANSLATION_RULES: Mapping[tuple[type, type], Callable] = MappingProxyType(
    {
        **{(a, b): intersect_affine for a in _AFFINE for b in _AFFINE if Point not in (a, b)},
        (Plane, Sphere): _plane_sphere,
        (Sphere, Plane): _swap(_plane_sphere),
        (Plane, Cylinder): _plane_cylinder,
        (Cylinder, Plane): _swap(_plane_cylinder),
        (Line, Sphere): _line_quadric_points,
        (Line, Cylinder): _line_quadric_points,
        (Line, Circle): _line_quadric_points,
        (Sphere, Line): _swap(_line_quadric_points),
        (Cylinder, Line): _swap(_line_quadric_points),
        (Circle, Line): _swap(_line_quadric_points),
        (Sphere, Sphere): _sphere_sphere,
    }
)
"""(type of current manifold, type of next) -> rule; Point and PointSet are handled
generically (membership tests), identical curved shapes are redundant."""


def _rule_for(m1: TranslationManifold, m2: TranslationManifold):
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


def combine_translations(parts: Sequence[Tagged]) -> tuple[TranslationManifold, set[int]]:
    """Intersect translation manifolds of one anchor point (Table 3.2), lowest DoF first.

    Args:
        parts: ``Tagged(TranslationManifold, constraint name)``, all in the world frame.

    Returns:
        The intersection and the indices of redundant parts.

    Raises:
        InconsistentConstraints: two parts do not intersect.
        UnsupportedCombination: no rule for a pair yet.
    """
    redundant: set[int] = set()
    if not parts:
        return R3(), redundant
    order = sorted(range(len(parts)), key=lambda i: (parts[i].item.dof, _curved(parts[i].item)))
    current: TranslationManifold = parts[order[0]].item
    sources = [parts[order[0]].source]
    for i in order[1:]:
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


def _curved(m: TranslationManifold) -> int:
    return 0 if isinstance(m, _AFFINE) else 1
