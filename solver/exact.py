"""The exact solver (thesis Algorithm 1): separate, combine, map to a manifold, project.

For each moving object, in dependency order:

1. every constraint that places it is separated into rotation and
   translation parts (Table 3.1, :mod:`cstr.solver.constraints`), with the
   other object's feature taken in the world frame at its (solved) pose;
2. the rotation parts are combined into one rotation manifold and the
   translation parts, for a given rotation, into one translation manifold of
   an *anchor* point (Table 3.2, :mod:`cstr.solver.combination`);
3. the initial pose is projected onto the resulting
   :class:`~cstr.solver.manifolds.pose.PoseManifold` (Tables 2.4, 2.5).

The anchor ``r`` is the point, in the body frame, closest to the body origin
among the points shared by all the constrained features (the intersection
of the constrained planes, lines and points; a least-squares compromise if
they share none). The projection is the nearest pose in the metric
``w * angle(R, R0) + |T r - T0 r|`` (any ``w``) when the anchor's
translation manifold does not depend on the rotation; this holds for every
constraint set whose features meet in a common point, line or plane (e.g.
the assembly of thesis Fig. 3.7: plane and axis meet in one point).

A constraint whose *fixed* feature belongs to the moving object (e.g. the
merged Listings 3.1 and 3.2, where object 1 is fixed) is solved the same way,
with its roles exchanged: the known object's point must lie on the moving
object's shape.
"""

from __future__ import annotations

import math
import time
from collections import OrderedDict
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np

from cstr.solver.affine import AffineAccumulator, affine_rows
from cstr.solver.combination import (
    Tagged,
    combine_affine,
    combine_rotations,
    combine_slabs,
    combine_translations,
)
from cstr.solver.constraints import (
    DECOMPOSITIONS,
    AffineSet,
    TranslationPart,
    axis_coincident,
    decompose,
    offset_plane,
    plane_plane_coincident,
)
from cstr.solver.errors import InconsistentConstraints, UnorderableObjects
from cstr.solver.geometry import vec3 as v3
from cstr.solver.geometry.features import Feature
from cstr.solver.geometry.tolerances import ANGLE_TOL, LENGTH_TOL
from cstr.solver.manifolds.bounded import Polytope, ThickCylinder
from cstr.solver.manifolds.mixed import CylinderBandFamily
from cstr.solver.manifolds.pose import PoseManifold
from cstr.solver.manifolds.rotation import SO3, FixedRotation, OneParallel, RotationManifold
from cstr.solver.manifolds.translation import R3, Line, Plane, Point, TranslationManifold
from cstr.solver.problem import ConstraintSpec, Problem
from cstr.solver.solution import (
    ConstraintReport,
    ManifoldInfo,
    Nullspace,
    ObjectSolution,
    Solution,
)

__all__ = ["ObjectManifold", "solve_order", "object_manifold", "solve"]


class ObjectManifold(NamedTuple):
    """The nullspace of one moving object and what went into it."""

    object_id: int
    manifold: PoseManifold
    redundant: frozenset[int]  # indices of constraints implied by the others
    T_solved: np.ndarray  # (4, 4) the initial pose projected onto the manifold
    residuals: dict[int, float]  # constraint index -> violation at T_solved (m or rad)


class _TransTerm(NamedTuple):
    part: TranslationPart
    reversed: bool
    pinned: bool

    def shape_at(self, R: np.ndarray) -> TranslationManifold:
        """The part's shape (its own frame) for the moving object's rotation ``R``."""
        p = self.part
        if p.shape_of is None:
            return p.shape
        d = p.direction if self.reversed else R @ p.direction  # in the fixed feature's frame
        return p.shape_of(R.T @ d if self.reversed else d)


def solve_order(problem: Problem) -> list[tuple[int, list[ConstraintSpec]]]:
    """Moving objects in the order they are placed, each with the constraints that place it.

    Objects are visited breadth-first from the fixed object over the
    constraint graph (objects are nodes, a constraint joins its two objects);
    a constraint places the later of its two objects, whichever side of the
    constraint it is on. A group of objects not connected to the fixed one
    starts from its lowest id, which keeps its pose (6 DoF). This orders every
    chain and tree of constraints, e.g. the gearbox of thesis Fig. 4.15 and the
    tray carrying an assembly of Fig. 4.12.

    Returns:
        ``[(object id, its constraints), ...]`` for every object but the fixed one.

    Raises:
        UnorderableObjects: the constraints close a loop between objects; placing
            them one after the other could miss solutions, so the exact solver
            refuses (the objects of the loop are named).
    """
    fixed = problem.fixed_id
    if len(problem.objects) == 2:  # one moving object: every constraint places it
        (moving,) = (i for i in problem.objects if i != fixed)
        return [(moving, list(problem.constraints))]
    neighbours: dict[int, set[int]] = {i: set() for i in problem.objects}
    for spec in problem.constraints:
        neighbours[spec.fixed_object].add(spec.constrained_object)
        neighbours[spec.constrained_object].add(spec.fixed_object)
    rank: dict[int, int] = {}
    parent: dict[int, int | None] = {}
    roots = [fixed] + sorted(i for i in problem.objects if i != fixed)
    for root in roots:
        if root in rank:
            continue
        rank[root], parent[root] = len(rank), None
        queue = [root]
        while queue:
            node = queue.pop(0)
            nbs = neighbours[node]
            for nb in sorted(nbs) if len(nbs) > 1 else nbs:
                if nb not in rank:
                    rank[nb], parent[nb] = len(rank), node
                    queue.append(nb)
                elif nb != parent[node] and parent.get(nb) != node:
                    raise UnorderableObjects(
                        [problem.objects[k].label for k in _loop(parent, node, nb)]
                    )
    by_owner: dict[int, list[ConstraintSpec]] = {i: [] for i in problem.objects if i != fixed}
    for spec in problem.constraints:
        a, b = spec.fixed_object, spec.constrained_object
        by_owner[a if rank[a] > rank[b] else b].append(spec)
    return [(i, by_owner[i]) for i in sorted(by_owner, key=rank.__getitem__)]


def _loop(parent: dict[int, int | None], a: int, b: int) -> list[int]:
    """Objects on the loop closed by an edge a-b of the breadth-first tree."""

    def chain(x: int) -> list[int]:
        out = [x]
        while parent[out[-1]] is not None:
            out.append(parent[out[-1]])
        return out

    ca, cb = chain(a), chain(b)
    common = next(x for x in ca if x in cb)
    return ca[: ca.index(common) + 1] + cb[: cb.index(common)][::-1]


def _anchor(sets: Sequence[list[tuple[v3.Vec, float]]]) -> tuple[v3.Vec, bool]:
    """Point closest to the origin in the intersection of affine sets.

    Args:
        sets: each set's equations ``(n, v)`` (:meth:`AffineSet.rows`).

    Returns the point and whether every set contains it (False when the sets
    share no point: then the point satisfies the first consistent equations).
    """
    acc = AffineAccumulator()
    shared = True
    for rows in sets:
        shared &= acc.add(rows, "")[0] != "contradicts"
    x, y, z = acc.x
    return (x, y, z), shared


class _Compiled(NamedTuple):
    """One object's constraint set processed up to the manifold (pose-independent)."""

    rotation: RotationManifold
    rot_redundant: set[int]
    anchor: np.ndarray
    invariant: bool
    rot_parts: list[Tagged]
    rot_owner: list[int]
    terms: list[Tagged]
    term_owner: list[int]
    translation_at: Callable[[np.ndarray], TranslationManifold]
    translation_parts: Callable[[np.ndarray], list[Tagged]]
    translation: TranslationManifold | None  # built once when rotation-invariant
    trans_redundant: set[int]
    indices: list[int]
    family: CylinderBandFamily | None = None  # mixed sets of axis bands: vectorised M_u(R)
    anchor_floats: tuple[float, float, float] = (0.0, 0.0, 0.0)  # the anchor as floats
    term_points: list[v3.Vec] | None = None  # each term's point q as floats


def _compile(
    object_id: int, specs: Sequence[ConstraintSpec], poses: dict[int, np.ndarray]
) -> _Compiled:
    """Separate and combine one object's constraints (Algorithm 1 before the projection)."""
    rot_parts: list[Tagged] = []
    rot_owner: list[int] = []
    terms: list[Tagged] = []
    term_owner: list[int] = []
    anchor_rows: list[list[tuple[v3.Vec, float]]] = []
    q_floats: list[v3.Vec] = []
    pose_rows: dict[int, list[list[float]]] = {}
    for spec in specs:
        is_reversed = spec.constrained_object != object_id
        other = spec.constrained_object if is_reversed else spec.fixed_object
        rows = pose_rows.get(other)
        if rows is None:
            rows = pose_rows[other] = poses[other].tolist()
        rule = DECOMPOSITIONS.get((spec.geometries, spec.type))
        if not is_reversed:
            if rule is plane_plane_coincident:
                _plane_pair(
                    spec, rows, rot_parts, rot_owner, terms, term_owner, anchor_rows, q_floats
                )
                continue
            if rule is axis_coincident or rule in _POINT_ON_FLAT:
                _float_part(
                    spec, rule, rows, rot_parts, rot_owner, terms, term_owner, anchor_rows, q_floats
                )
                continue
        theta_of = getattr(rule, "theta_of", None)
        if theta_of is not None:  # directions only: one rotation part, moved in floats
            lo, hi = theta_of(spec)
            if is_reversed:
                w, b = _turned(spec.constrained.axis, rows), spec.fixed.axis.tolist()
            else:
                w, b = _turned(spec.fixed.axis, rows), spec.constrained.axis.tolist()
            rot_parts.append(
                _new(Tagged, ((w, (b[0], b[1], b[2]), float(lo), float(hi)), spec.name))
            )
            rot_owner.append(spec.index)
            continue
        if is_reversed:
            f, c = spec.fixed, _moved(spec.constrained, rows)
        else:
            f, c = _moved(spec.fixed, rows), spec.constrained
        parts = decompose(spec, f, c)
        if parts.mismatch > LENGTH_TOL:
            raise InconsistentConstraints(
                spec.name, spec.name, f"it cannot hold for any pose (off by {parts.mismatch:g})"
            )
        for p in parts.rotation:
            w, b = (p.v_constrained, p.v_fixed) if is_reversed else (p.v_fixed, p.v_constrained)
            rot_parts.append(Tagged((v3.vec(w), v3.vec(b), p.lo, p.hi), spec.name))
            rot_owner.append(spec.index)
        for p in parts.translation:
            # a tangent's shape turns with the line: never rotation-invariant
            pinned = (p.pinned_reversed if is_reversed else True) and p.shape_of is None
            terms.append(Tagged(_TransTerm(p, is_reversed, pinned), spec.name))
            term_owner.append(spec.index)
            anchor_rows.append((p.core if is_reversed else p.slide).rows())
            q_floats.append(v3.vec(p.q))
    rotation, rot_redundant = combine_rotations(rot_parts)
    anchor_floats, shared = _anchor(anchor_rows)
    anchor = np.array(anchor_floats)
    anchor.setflags(write=False)  # shared by every PoseManifold built from this set

    ax, ay, az = anchor_floats
    r_minus_q = [(ax - x, ay - y, az - z) for x, y, z in q_floats]

    def translation_parts(R: np.ndarray) -> list[Tagged]:
        (r0, r1, r2), (r3, r4, r5), (r6, r7, r8) = R.tolist()
        out = []
        for tagged, (dx, dy, dz) in zip(terms, r_minus_q, strict=True):
            term: _TransTerm = tagged.item
            part = term.part
            shape = part.shape if part.shape_of is None else term.shape_at(R)
            if term.reversed:  # u = q - R (x - r), x on the body shape
                m = shape.mapped(-R, part.q + R @ anchor)
            else:  # u = x + R (r - q), x on the world shape
                m = shape.shifted(
                    (
                        r0 * dx + r1 * dy + r2 * dz,
                        r3 * dx + r4 * dy + r5 * dz,
                        r6 * dx + r7 * dy + r8 * dz,
                    )
                )
            out.append(Tagged(m, tagged.source))
        return out

    def translation_at(R: np.ndarray) -> TranslationManifold:
        return combine_translations(translation_parts(R))[0]

    # the anchor's manifold ignores the rotation when the anchor is shared by all
    # features and every shape's orientation is fixed by its own rotation parts;
    # otherwise the manifold is mixed (thesis Table 2.1, non-separable)
    invariant = shared
    if shared:
        for t in terms:
            if not t.item.pinned:
                invariant = False
                break
    translation, trans_redundant = None, set()
    if invariant or type(rotation) is FixedRotation:
        invariant = True
        R_rows = _project_rows(rotation, _EYE4, _EYE4_ROWS)  # any member: rows
        affine = _affine_rows(terms)
        if affine is not None:
            rows = _shifted_rows(R_rows, affine, r_minus_q)
            translation, trans_redundant = combine_affine(rows, terms, _shape_name)
        elif _all_slabs(terms):
            slabs = _shifted_slabs(R_rows, terms, r_minus_q)
            translation, trans_redundant = combine_slabs(slabs, terms)
        else:
            parts = translation_parts(np.array(R_rows))
            translation, trans_redundant = combine_translations(parts)
    family = None if invariant else _band_family(terms, anchor)
    return _new(
        _Compiled,
        (
            rotation,
            rot_redundant,
            anchor,
            invariant,
            rot_parts,
            rot_owner,
            terms,
            term_owner,
            translation_at,
            translation_parts,
            translation,
            trans_redundant,
            [s.index for s in specs],
            family,
            anchor_floats,
            q_floats,
        ),
    )


_IDENTITY_ROWS = np.eye(4).tolist()
_EYE4 = np.eye(4)
_EYE4.setflags(write=False)
_EYE4_ROWS = np.eye(4).tolist()
_new = tuple.__new__
"""``_new(NT, (fields...))`` builds the NamedTuple ``NT`` from all its fields without the
Python-level ``NT.__new__`` (a frame per part on the cold path)."""


_ORIGIN = (0.0, 0.0, 0.0)
_UNIT_ROWS = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


def _affine_rows(terms: Sequence[Tagged]) -> list[list[tuple[v3.Vec, float]]] | None:
    """Each term's equations ``(n, v)`` if every term is a fixed-side point, line or plane.

    The rows of :func:`~cstr.solver.affine.affine_rows` for the term's shape (world
    frame, before the shift by ``R (r - q)``); None if any term is something else.
    """
    out = []
    for tagged in terms:
        term: _TransTerm = tagged.item
        part = term.part
        if term.reversed or part.shape_of is not None:
            return None
        shape = part.shape
        kind = type(shape)
        if kind is Plane:
            out.append([(shape._n, shape._d)])
        elif kind is Line:
            p0, p1, p2 = shape._p
            out.append(
                [(m, m[0] * p0 + m[1] * p1 + m[2] * p2) for m in v3.perpendicular_basis(shape._a)]
            )
        elif kind is Point:
            out.append(list(zip(_UNIT_ROWS, shape._p, strict=True)))
        else:
            return None
    return out or None


def _shifted_rows(
    R: np.ndarray | list[list[float]],
    rows: Sequence[list[tuple[v3.Vec, float]]],
    r_minus_q: Sequence[v3.Vec],
) -> list[list[tuple[v3.Vec, float]]]:
    """The rows of :func:`_affine_rows` for the shapes shifted by ``R (r - q)`` (floats).

    ``R`` is (3, 3) or nested lists (3 x 3).
    """
    (r0, r1, r2), (r3, r4, r5), (r6, r7, r8) = R.tolist() if isinstance(R, np.ndarray) else R
    out = []
    for eqs, (dx, dy, dz) in zip(rows, r_minus_q, strict=True):
        w0 = r0 * dx + r1 * dy + r2 * dz
        w1 = r3 * dx + r4 * dy + r5 * dz
        w2 = r6 * dx + r7 * dy + r8 * dz
        shifted = []
        for n, v in eqs:  # a loop, not a comprehension: no frame per term
            shifted.append((n, v + n[0] * w0 + n[1] * w1 + n[2] * w2))
        out.append(shifted)
    return out


def _shape_name(term: _TransTerm) -> str:
    return term.part.shape.name


def _all_slabs(terms: Sequence[Tagged]) -> bool:
    """Every term a fixed-side Polytope of slabs only (no equalities), e.g. distance bands."""
    for tagged in terms:
        term: _TransTerm = tagged.item
        shape = term.part.shape
        if term.reversed or term.part.shape_of is not None or type(shape) is not Polytope:
            return False
        if shape._E:
            return False
    return bool(terms)


def _shifted_slabs(
    R: np.ndarray | list[list[float]], terms: Sequence[Tagged], r_minus_q: Sequence[v3.Vec]
) -> list[tuple[int, v3.Vec, float, float]]:
    """The slabs of ``translation_parts(R)`` as ``(term, n, lo, hi)``, without the polytopes.

    Each term's shape shifted by ``R (r - q)`` (as :meth:`Polytope.shifted`), for
    :func:`~cstr.solver.combination.combine_slabs`; only when :func:`_all_slabs`.
    ``R`` is (3, 3) or nested lists (3 x 3).
    """
    (r0, r1, r2), (r3, r4, r5), (r6, r7, r8) = R.tolist() if isinstance(R, np.ndarray) else R
    out = []
    for i, (tagged, (dx, dy, dz)) in enumerate(zip(terms, r_minus_q, strict=True)):
        shape: Polytope = tagged.item.part.shape
        w0 = r0 * dx + r1 * dy + r2 * dz
        w1 = r3 * dx + r4 * dy + r5 * dz
        w2 = r6 * dx + r7 * dy + r8 * dz
        for n, lo, hi in zip(shape._N, shape._lo, shape._hi, strict=True):
            s = n[0] * w0 + n[1] * w1 + n[2] * w2
            out.append((i, n, lo + s, hi + s))
    return out


def _turned(axis: np.ndarray, T_rows: list[list[float]]) -> v3.Vec:
    """``R axis`` as floats, ``R`` the rotation of ``T`` (4 x 4 nested lists), as :func:`_moved`."""
    x, y, z = axis.tolist()
    if T_rows == _IDENTITY_ROWS:
        return (x, y, z)
    (r0, r1, r2, _), (r3, r4, r5, _), (r6, r7, r8, _), _ = T_rows
    return (r0 * x + r1 * y + r2 * z, r3 * x + r4 * y + r5 * z, r6 * x + r7 * y + r8 * z)


def _plane_pair(
    spec: ConstraintSpec,
    T_rows: list[list[float]],
    rot_parts: list[Tagged],
    rot_owner: list[int],
    terms: list[Tagged],
    term_owner: list[int],
    anchor_rows: list[list[tuple[v3.Vec, float]]],
    q_floats: list[v3.Vec],
) -> None:
    """A plane-plane coincident/distance constraint separated in one pass, in floats.

    The same parts as ``decompose`` (:func:`cstr.solver.constraints.plane_plane_coincident`)
    with the fixed plane moved by ``T_rows`` (4 x 4 nested lists, as :func:`_moved`):
    normals opposite (or equal with ``flip``), the constrained point on the offset
    plane or slab. Appends them to ``_compile``'s lists without building the
    world-frame features, the decomposition or the anchor's affine set.
    """
    f, c = spec.fixed, spec.constrained
    x, y, z = f.point.tolist()
    a0, a1, a2 = f.axis.tolist()
    if T_rows == _IDENTITY_ROWS:
        point, normal = (x, y, z), (a0, a1, a2)
    else:
        (r0, r1, r2, t0), (r3, r4, r5, t1), (r6, r7, r8, t2), _ = T_rows
        point = (
            r0 * x + r1 * y + r2 * z + t0,
            r3 * x + r4 * y + r5 * z + t1,
            r6 * x + r7 * y + r8 * z + t2,
        )
        normal = (
            r0 * a0 + r1 * a1 + r2 * a2,
            r3 * a0 + r4 * a1 + r5 * a2,
            r6 * a0 + r7 * a1 + r8 * a2,
        )
    theta = 0.0 if spec.flip else math.pi  # opposite normals, the same with flip
    q = c.point.tolist()
    b = c.axis.tolist()
    q0, q1, q2 = q
    n0, n1, n2 = b
    rot_parts.append(_new(Tagged, ((normal, (n0, n1, n2), theta, theta), spec.name)))
    rot_owner.append(spec.index)
    if spec.type == "distance" and spec.value is None and spec.lower is not None:
        # a band (offset_plane's slab, written out): lo <= n . x - n . p <= hi
        hi = spec.upper
        lo, hi = float(spec.lower), (math.inf if hi is None else float(hi))
        if lo == hi:
            shape: TranslationManifold = offset_plane(point, normal, spec)
        else:
            p0, p1, p2 = point
            off = normal[0] * p0 + normal[1] * p1 + normal[2] * p2
            shape = Polytope.of_floats([], _ORIGIN, [normal], [lo + off], [hi + off])
    else:
        shape = offset_plane(point, normal, spec)
    part = _new(
        TranslationPart,
        (
            shape,
            c.point,
            _new(AffineSet, ("plane", c.point, c.axis)),
            _new(AffineSet, ("plane", point, normal)),  # floats: rows() takes them
            True,
            None,
            None,
        ),
    )
    terms.append(_new(Tagged, (_new(_TransTerm, (part, False, True)), spec.name)))
    term_owner.append(spec.index)
    anchor_rows.append([((n0, n1, n2), n0 * q0 + n1 * q1 + n2 * q2)])
    q_floats.append((q0, q1, q2))


_POINT_ON_FLAT = frozenset(
    DECOMPOSITIONS[key]
    for key in (
        ("line_point", "coincident"),
        ("plane_point", "coincident"),
        ("plane_point", "distance"),
    )
)
"""Point-on rules whose shape (a line, or an offset plane or slab) :func:`_float_part` builds."""


def _point_axis(f: Feature, T_rows: list[list[float]]) -> tuple[v3.Vec, v3.Vec]:
    """``f``'s point and axis moved by ``T`` (4 x 4 nested lists) as floats, as :func:`_moved`."""
    x, y, z = f.point.tolist()
    a0, a1, a2 = f.axis.tolist()
    if T_rows == _IDENTITY_ROWS:
        return (x, y, z), (a0, a1, a2)
    (r0, r1, r2, t0), (r3, r4, r5, t1), (r6, r7, r8, t2), _ = T_rows
    return (
        r0 * x + r1 * y + r2 * z + t0,
        r3 * x + r4 * y + r5 * z + t1,
        r6 * x + r7 * y + r8 * z + t2,
    ), (
        r0 * a0 + r1 * a1 + r2 * a2,
        r3 * a0 + r4 * a1 + r5 * a2,
        r6 * a0 + r7 * a1 + r8 * a2,
    )


def _float_part(
    spec: ConstraintSpec,
    rule: object,
    T_rows: list[list[float]],
    rot_parts: list[Tagged],
    rot_owner: list[int],
    terms: list[Tagged],
    term_owner: list[int],
    anchor_rows: list[list[tuple[v3.Vec, float]]],
    q_floats: list[v3.Vec],
) -> None:
    """An axis-coincident or point-on-line/plane constraint separated in floats.

    The parts of ``decompose`` (:func:`cstr.solver.constraints.axis_coincident`, the
    ``point_on`` rules of ``line_point coincident`` and ``plane_point
    coincident/distance``) with the fixed feature moved by ``T_rows`` (as
    :func:`_moved`), appended to ``_compile``'s lists as :func:`_plane_pair` does.
    """
    f, c = spec.fixed, spec.constrained
    point, axis = _point_axis(f, T_rows)
    q = c.point.tolist()
    q0, q1, q2 = q
    if rule is axis_coincident:  # axes the same (or opposite with flip), c's point on f's axis
        b = c.axis.tolist()
        theta = math.pi if spec.flip else 0.0
        rot_parts.append(_new(Tagged, ((axis, (b[0], b[1], b[2]), theta, theta), spec.name)))
        rot_owner.append(spec.index)
        shape: TranslationManifold = Line(point, axis)
        slide = _new(AffineSet, ("line", c.point, c.axis))
        core = _new(AffineSet, ("line", point, axis))  # floats: rows() takes them
        anchor_rows.append(affine_rows("line", (q0, q1, q2), (b[0], b[1], b[2])))
    else:  # c's point on f's line, or on f's plane moved by the distance (or between bounds)
        if spec.geometries == "line_point":
            shape = Line(point, axis)
            core = _new(AffineSet, ("line", point, axis))
        else:
            shape = offset_plane(point, axis, spec)
            core = _new(AffineSet, ("plane", point, axis))
        slide = _new(AffineSet, ("point", c.point, None))
        anchor_rows.append([((1.0, 0.0, 0.0), q0), ((0.0, 1.0, 0.0), q1), ((0.0, 0.0, 1.0), q2)])
    terms.append(
        _new(
            Tagged,
            (
                _new(
                    _TransTerm,
                    (
                        _new(TranslationPart, (shape, c.point, slide, core, True, None, None)),
                        False,
                        True,
                    ),
                ),
                spec.name,
            ),
        )
    )
    term_owner.append(spec.index)
    q_floats.append((q0, q1, q2))


_EYE3 = np.eye(3)
_EYE3.setflags(write=False)


def _moved(f: Feature, T_rows: list[list[float]]) -> Feature:
    """``f.transformed(T)`` with ``T`` given as nested lists (4 x 4): floats, one array per vector.

    A feature of an object at the identity pose is returned as it is.
    """
    if T_rows == _IDENTITY_ROWS:
        return f
    (r0, r1, r2, t0), (r3, r4, r5, t1), (r6, r7, r8, t2), _ = T_rows
    x, y, z = f.point.tolist()
    point = np.array(
        (
            r0 * x + r1 * y + r2 * z + t0,
            r3 * x + r4 * y + r5 * z + t1,
            r6 * x + r7 * y + r8 * z + t2,
        )
    )
    axis = None
    if f.axis is not None:
        x, y, z = f.axis.tolist()
        axis = np.array(
            (r0 * x + r1 * y + r2 * z, r3 * x + r4 * y + r5 * z, r6 * x + r7 * y + r8 * z)
        )
    rotation = None
    if f.rotation is not None:
        rotation = np.array(T_rows)[:3, :3] @ f.rotation
    return Feature(f.kind, point, axis, f.radius, f.height, rotation)


def _band_family(terms: Sequence[Tagged], anchor: np.ndarray) -> CylinderBandFamily | None:
    """The anchor's sets as a :class:`CylinderBandFamily`, if every part is an axis band.

    Applies when every translation part is a thick cylinder (a distance band
    from an axis) or a slab, all along one axis, on the fixed side: for rotation
    ``R`` each is shifted by ``R (r - q)`` (``r`` the anchor, ``q`` the part's
    point), which is what ``translation_parts`` builds one rotation at a time.
    """
    bands: list[tuple[ThickCylinder, np.ndarray]] = []
    slabs: list[tuple[Polytope, np.ndarray]] = []
    for tagged in terms:
        term: _TransTerm = tagged.item
        shape = term.part.shape
        if term.reversed or term.part.shape_of is not None:
            return None
        v = anchor - term.part.q
        if isinstance(shape, ThickCylinder):
            bands.append((shape, v))
        elif isinstance(shape, Polytope) and len(shape.E) == 0 and len(shape.N) == 1:
            slabs.append((shape, v))
        else:
            return None
    if not bands:
        return None
    axis = bands[0][0].a
    axial: list[tuple[float, float, np.ndarray]] = []
    for cyl, v in bands:
        c = float(cyl.a @ axis)
        if abs(abs(c) - 1) > ANGLE_TOL:
            return None
        base = float(axis @ cyl.p)
        lo, hi = (cyl.s_min, cyl.s_max) if c > 0 else (-cyl.s_max, -cyl.s_min)
        if math.isfinite(lo) or math.isfinite(hi):
            axial.append((base + lo, base + hi, v))
    for slab, v in slabs:
        c = float(slab.N[0] @ axis)
        if abs(abs(c) - 1) > ANGLE_TOL:
            return None
        lo, hi = sorted((float(slab.lo[0]) / c, float(slab.hi[0]) / c))
        axial.append((lo, hi, v))
    return CylinderBandFamily(
        axis,
        np.array([cyl.p for cyl, _ in bands]),
        np.array([v for _, v in bands]),
        np.array([cyl.r_min for cyl, _ in bands]),
        np.array([cyl.r_max for cyl, _ in bands]),
        axial,
    )


def object_manifold(
    object_id: int,
    specs: Sequence[ConstraintSpec],
    poses: dict[int, np.ndarray],
    T_init: np.ndarray,
    compiled: _Compiled | None = None,
    report: bool = True,
) -> ObjectManifold:
    """Build the pose manifold of one moving object and project its initial pose (Algorithm 1).

    Args:
        object_id: the moving object.
        specs: the constraints that place it.
        poses: (4, 4) world poses of the objects already placed (and the fixed one).
        T_init: (4, 4) the object's initial pose, projected onto the manifold; its
            rotation picks the branch at which the translation manifold is reported.
        compiled: the constraint set already separated and combined for these poses.
        report: also find the redundant constraints and the residuals at the projection
            (False: both left empty, for callers that read only the manifold and pose).

    Raises:
        InconsistentConstraints, UnsupportedCombination.
    """
    k = compiled if compiled is not None else _compile(object_id, specs, poses)
    T_rows = None
    if k.invariant:
        translation, trans_redundant = k.translation, k.trans_redundant
        # one pose: rotation and anchor in floats (project_point), T_solved built once
        init = T_init.tolist()
        (r0, r1, r2, t0), (r3, r4, r5, t1), (r6, r7, r8, t2), _ = init
        row0, row1, row2 = _project_rows(k.rotation, T_init, init)
        ax, ay, az = k.anchor_floats
        u = translation.project_point(
            (
                r0 * ax + r1 * ay + r2 * az + t0,
                r3 * ax + r4 * ay + r5 * az + t1,
                r6 * ax + r7 * ay + r8 * az + t2,
            )
        )
        T_rows = [
            row0 + [u[0] - (row0[0] * ax + row0[1] * ay + row0[2] * az)],
            row1 + [u[1] - (row1[0] * ax + row1[1] * ay + row1[2] * az)],
            row2 + [u[2] - (row2[0] * ax + row2[1] * ay + row2[2] * az)],
            [0.0, 0.0, 0.0, 1.0],
        ]
        T_solved = np.array(T_rows)
        manifold = PoseManifold(
            k.rotation, k.translation_at, k.anchor, T_solved[:3, :3], True, translation
        )
    else:
        R_ref = k.rotation.project(T_init[:3, :3])
        batch = None if k.family is None else k.family.project
        probe = PoseManifold(
            k.rotation, k.translation_at, k.anchor, R_ref, False, R3(), anchors_at=batch
        )
        T_solved = probe.project(T_init)
        coaxial = None if k.family is None else k.family.coaxial(k.rotation, probe.weight)
        if coaxial is None:
            translation, trans_redundant = combine_translations(
                k.translation_parts(T_solved[:3, :3])
            )
        else:  # combined once at R_0, then turned (CoaxialBands.combined_at)
            translation, trans_redundant = coaxial.combined_at(
                T_solved[:3, :3], lambda R: combine_translations(k.translation_parts(R))
            )
        manifold = PoseManifold(
            k.rotation,
            k.translation_at,
            k.anchor,
            T_solved[:3, :3],
            False,
            translation,
            anchors_at=batch,
        )
    if not report:
        return ObjectManifold(object_id, manifold, frozenset(), T_solved, {})
    redundant = _fully_redundant(
        k.indices, k.rot_owner, k.rot_redundant, k.term_owner, trans_redundant
    )
    residuals = _residuals(
        T_solved, k.rot_parts, k.rot_owner, k.terms, k.term_owner, k.term_points, T_rows
    )
    return ObjectManifold(object_id, manifold, redundant, T_solved, residuals)


def _project_rows(
    rotation: RotationManifold, T: np.ndarray, T_rows: list[list[float]]
) -> list[list[float]]:
    """``rotation.project(T[:3, :3])`` as nested lists (3 x 3); ``T_rows`` is ``T.tolist()``.

    The common manifolds project one rotation in floats already; their result is
    taken before it becomes an array (the same numbers).
    """
    kind = type(rotation)
    if kind is FixedRotation:
        return rotation.rows  # read only: the caller builds new rows from it
    if kind is SO3:
        return [row[:3] for row in T_rows[:3]]
    if kind is OneParallel:
        R_list = [row[:3] for row in T_rows[:3]]
        a = v3.matvec(R_list, rotation._b)
        return v3.matmul(v3.minimal_rotation(a, rotation._w), R_list)
    return rotation.project(T[:3, :3]).tolist()


_CACHE: OrderedDict[tuple, tuple[_Compiled, tuple]] = OrderedDict()
_CACHE_SIZE = 64


def _compiled_for(
    object_id: int, specs: Sequence[ConstraintSpec], poses: dict[int, np.ndarray]
) -> _Compiled:
    """``_compile`` memoised on the constraints and the poses of the objects they refer to.

    The key holds the identities of the (immutable) constraint specs, kept
    alive by the cache entry, and the bytes of the other objects' poses, so a
    task re-solved from new initial poses (controller ticks, benchmarks with
    random starts) skips separation and combination.
    """
    others = sorted({s.fixed_object for s in specs} | {s.constrained_object for s in specs})
    key = (
        object_id,
        tuple(id(s) for s in specs),
        tuple(poses[o].tobytes() for o in others if o != object_id),
    )
    hit = _CACHE.get(key)
    if hit is not None:
        _CACHE.move_to_end(key)
        return hit[0]
    compiled = _compile(object_id, specs, poses)
    _CACHE[key] = (compiled, tuple(specs))
    if len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return compiled


def _residuals(
    T: np.ndarray,
    rot_parts: Sequence[Tagged],
    rot_owner: Sequence[int],
    terms: Sequence[Tagged],
    term_owner: Sequence[int],
    term_points: Sequence[v3.Vec] | None = None,
    T_rows: list[list[float]] | None = None,
) -> dict[int, float]:
    """Each constraint's violation at pose ``T``: the largest over its parts.

    The same quantities as :func:`cstr.solver.constraints.residual`, evaluated on
    the parts already separated for this object instead of separating again.
    ``term_points`` are the terms' points ``q`` as floats, if already converted, and
    ``T_rows`` is ``T.tolist()`` if already at hand.
    """
    (r0, r1, r2, t0), (r3, r4, r5, t1), (r6, r7, r8, t2), _ = (
        T.tolist() if T_rows is None else T_rows
    )
    if term_points is None:
        term_points = [v3.vec(tagged.item.part.q) for tagged in terms]
    out: dict[int, float] = {}
    for part, idx in zip(rot_parts, rot_owner, strict=True):
        (w0, w1, w2), (b0, b1, b2), lo, hi = part.item  # float triples (see _compile)
        a0 = r0 * b0 + r1 * b1 + r2 * b2  # a = R b, the angle is atan2(|w x a|, w . a)
        a1 = r3 * b0 + r4 * b1 + r5 * b2
        a2 = r6 * b0 + r7 * b1 + r8 * b2
        c0, c1, c2 = w1 * a2 - w2 * a1, w2 * a0 - w0 * a2, w0 * a1 - w1 * a0
        ang = math.atan2(math.sqrt(c0 * c0 + c1 * c1 + c2 * c2), w0 * a0 + w1 * a1 + w2 * a2)
        err = lo - ang if ang < lo else ang - hi if ang > hi else 0.0
        prev = out.get(idx)
        out[idx] = err if prev is None or err > prev else prev
    for tagged, idx, q in zip(terms, term_owner, term_points, strict=True):
        term: _TransTerm = tagged.item
        part = term.part
        shape = part.shape if part.shape_of is None else term.shape_at(T[:3, :3])
        if term.reversed:
            err = float(shape.mapped(T[:3, :3], T[:3, 3]).distance(part.q))
        else:
            x, y, z = q
            u = (
                r0 * x + r1 * y + r2 * z + t0,
                r3 * x + r4 * y + r5 * z + t1,
                r6 * x + r7 * y + r8 * z + t2,
            )
            if type(shape) is Polytope and not shape._E and len(shape._N) == 1:
                # one slab (a distance band): how far n . u lies outside [lo, hi]
                (n0, n1, n2), lo, hi = shape._N[0], shape._lo[0], shape._hi[0]
                v = n0 * u[0] + n1 * u[1] + n2 * u[2]
                err = lo - v if v < lo else v - hi if v > hi else 0.0
            else:
                err = shape.distance_point(u)
        prev = out.get(idx)
        out[idx] = err if prev is None or err > prev else prev
    return out


def _fully_redundant(
    indices: Sequence[int],
    rot_owner: Sequence[int],
    rot_redundant: set[int],
    term_owner: Sequence[int],
    term_redundant: set[int],
) -> frozenset[int]:
    """Constraints all of whose parts were found redundant."""
    if not rot_redundant and not term_redundant:
        return frozenset()
    # owners of a redundant part, less those that also own a part that is not
    owners = {rot_owner[k] for k in rot_redundant}
    owners.update(term_owner[k] for k in term_redundant)
    for k, o in enumerate(rot_owner):
        if o in owners and k not in rot_redundant:
            owners.discard(o)
    for k, o in enumerate(term_owner):
        if o in owners and k not in term_redundant:
            owners.discard(o)
    return frozenset(owners.intersection(indices))


def _nullspace(m: PoseManifold) -> Nullspace:
    t = m.translation  # its info() with the anchor added
    t_info = _new(ManifoldInfo, (t.name, t.dof, {**t.params(), "anchor": m.anchor.tolist()}))
    if m.rotation_invariant:
        r = m.rotation
        r_info = _new(ManifoldInfo, (r.name, r.dof, r.params()))
        return _new(Nullspace, (r.dof + t.dof, r_info, t_info, None))
    r_info = m.rotation.info()
    mixed = ManifoldInfo(
        "Mixed",
        m.dof,
        {
            "rotation": {"manifold": r_info.name, "dof": r_info.dof, **r_info.params},
            "translation": {"manifold": t_info.name, "dof": t_info.dof, **t_info.params},
            "rotationWeight": m.weight,
        },
    )
    return Nullspace(m.dof, None, None, mixed)


def solve(problem: Problem, *, reuse: bool = True) -> Solution:
    """Solve every moving object of ``problem`` exactly (thesis Algorithm 1).

    With ``reuse`` (default) an object's separated and combined constraints
    are kept and reused while its constraints and the poses they refer to are
    unchanged, so re-solving from other initial poses only projects. An object
    placed on another that keeps free DoF (whose solved pose follows its
    initial pose) is combined afresh without being kept.

    Returns a solved :class:`Solution`; contradictions and unsupported sets
    raise :class:`~cstr.solver.errors.NoSolution` subclasses naming the
    constraints or objects involved.
    """
    start = time.perf_counter()
    poses = {problem.fixed_id: problem.objects[problem.fixed_id].T_world_object}
    manifolds: dict[int, ObjectManifold] = {}
    moving: set[int] = set()  # objects whose solved pose follows their initial pose
    for obj_id, specs in solve_order(problem):
        T0 = problem.objects[obj_id].T_world_object
        compiled = None
        if reuse:
            others = {s.fixed_object for s in specs} | {s.constrained_object for s in specs}
            # an object placed on one that keeps free DoF sees it elsewhere on the next
            # solve: its combined constraints would never be reused, so none are kept
            if moving.isdisjoint(others):
                compiled = _compiled_for(obj_id, specs, poses)
            else:
                moving.add(obj_id)
        om = object_manifold(obj_id, specs, poses, T0, compiled)
        manifolds[obj_id] = om
        poses[obj_id] = om.T_solved
        if reuse and om.manifold.dof > 0:
            moving.add(obj_id)
    solve_ms = (time.perf_counter() - start) * 1e3
    return _solution(problem, poses, manifolds, solve_ms)


def _solution(
    problem: Problem,
    poses: dict[int, np.ndarray],
    manifolds: dict[int, ObjectManifold],
    solve_ms: float,
) -> Solution:
    objects = tuple(
        [
            _new(
                ObjectSolution,
                (
                    o.id,
                    o.name,
                    o.fixed,
                    poses[o.id],
                    None if o.fixed else _nullspace(manifolds[o.id].manifold),
                ),
            )
            for o in problem.objects.values()
        ]
    )
    redundant: set[int] = set()
    residuals: dict[int, float] = {}
    dof = 0
    for m in manifolds.values():
        if m.redundant:
            redundant.update(m.redundant)
        residuals.update(m.residuals)
        dof += m.manifold.dof
    tol = problem.constraint_tol
    reports = []
    for spec in problem.constraints:
        index = spec.index
        res = residuals[index]
        if index in redundant:
            note = True, "redundant: implied by the other constraints"
        else:
            note = False, None
        reports.append(_new(ConstraintReport, (index, spec.name, res, res <= tol, *note)))
    return _new(
        Solution,
        ("solved", "exact", objects, tuple(reports), dof, None, {"solve_ms": solve_ms}, (), ()),
    )
