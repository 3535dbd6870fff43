"""The constraint catalogue: each constraint type decomposed once, for every solver.

A geometric constraint between a feature ``f`` of the fixed side and ``c`` of
the constrained side is separated (thesis Tables 2.2 and 3.1) into

- rotation parts ``angle(v_f, v_c) = theta`` between a direction of ``f`` and
  one of ``c`` (:class:`RotationPart`), and
- translation parts "point ``q`` of ``c`` lies on shape ``S`` of ``f``"
  (:class:`TranslationPart`), ``S`` being a translation submanifold of
  Table 2.4 expressed in ``f``'s frame.

Both are stated in the features' own frames; the exact solver maps them to
the moving object (:mod:`cstr.solver.exact`). The same decomposition, with
both features in the world frame, gives each constraint's residual
(:func:`residual`): the largest rotation error (rad) or point-to-shape
distance (m) over its parts.

``DECOMPOSITIONS`` maps ``(geometries, type)`` to its rule: this table is the
one place a constraint type is defined. Table 2.3's nullspace directions follow
from the parts (a rotation part about ``v_f`` leaves rotation about ``v_f``
free; a translation part leaves the shape's tangent directions free).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from types import MappingProxyType
from typing import NamedTuple

import numpy as np

from cstr.solver.affine import affine_rows
from cstr.solver.errors import UnsupportedCombination
from cstr.solver.geometry.features import Feature
from cstr.solver.geometry.rotations import angle_between
from cstr.solver.manifolds.bounded import Polytope, Shell, ThickCylinder
from cstr.solver.manifolds.translation import (
    Circle,
    Cylinder,
    Line,
    Plane,
    Point,
    Sphere,
    TranslationManifold,
    Union,
)
from cstr.solver.problem import ConstraintSpec

__all__ = [
    "AffineSet",
    "RotationPart",
    "TranslationPart",
    "Decomposition",
    "DECOMPOSITIONS",
    "bounds",
    "decompose",
    "offset_plane",
    "residual",
]

_HALF_PI = np.pi / 2


class AffineSet(NamedTuple):
    """A ``point``, ``line`` (``axis``: direction) or ``plane`` (``axis``: normal) in one frame.

    As equations ``n . x = v`` (:meth:`rows`): a point has 3, a line 2, a plane 1;
    they are built only when asked for (the exact solver needs one set of each pair).
    """

    kind: str
    point: np.ndarray
    axis: np.ndarray | None = None

    def rows(self) -> list[tuple[tuple[float, float, float], float]]:
        """The set's equations ``(n, v)`` with orthonormal ``n`` (float triples)."""
        return affine_rows(self.kind, self.point, self.axis)


class RotationPart(NamedTuple):
    """``lo <= angle(v_f, v_c) <= hi``: ``v_f`` of the fixed, ``v_c`` of the constrained feature.

    ``lo == hi`` for an equality (parallel: 0, opposite: pi, perpendicular: pi/2).
    """

    v_fixed: np.ndarray
    v_constrained: np.ndarray
    lo: float
    hi: float

    def violation(self, angle: float) -> float:
        """How far ``angle`` (rad) lies outside ``[lo, hi]``."""
        return max(self.lo - angle, angle - self.hi, 0.0)


class TranslationPart(NamedTuple):
    """Point ``q`` (constrained feature's frame) lies on ``shape`` (fixed feature's frame).

    ``slide`` is the set of points of the constrained feature that could stand
    for ``q`` once the rotation parts hold (the feature itself: a plane, a line
    or the point); ``core`` is the set of points of the fixed feature about
    which ``shape`` is symmetric (a plane, an axis or a centre). The exact
    solver picks its anchor point in these sets.

    The constraint's own rotation parts always carry ``slide`` into the
    shape's symmetry directions. ``pinned_reversed`` says whether they also fix
    the shape's orientation, which matters when the fixed feature is on the
    moving object (then the shape turns with it).

    A tangent (thesis Fig. 2.2i, 2.2l) has no fixed shape: the positions left to
    the line depend on its direction. Such a part gives ``shape_of(d)``, the
    shape for the constrained ``direction`` expressed in f's frame, and is
    never rotation-invariant (a mixed manifold).
    """

    shape: TranslationManifold | None
    q: np.ndarray
    slide: AffineSet
    core: AffineSet
    pinned_reversed: bool = True
    direction: np.ndarray | None = None
    shape_of: Callable[[np.ndarray], TranslationManifold] | None = None

    def shape_for(self, direction: np.ndarray | None) -> TranslationManifold:
        """The shape; for a tangent, built for the constrained direction given in f's frame."""
        return self.shape if self.shape_of is None else self.shape_of(direction)


class Decomposition(NamedTuple):
    """The separated parts of one constraint (thesis Table 3.1)."""

    rotation: tuple[RotationPart, ...]
    translation: tuple[TranslationPart, ...]
    mismatch: float = (
        0.0  # a violation no pose can change (e.g. unequal radii of coincident circles)
    )


Rule = Callable[[Feature, Feature, ConstraintSpec], Decomposition]


def _point_set(p: np.ndarray) -> AffineSet:
    return AffineSet("point", p)


def _line_set(p: np.ndarray, a: np.ndarray) -> AffineSet:
    return AffineSet("line", p, a)


def _plane_set(p: np.ndarray, n: np.ndarray) -> AffineSet:
    return AffineSet("plane", p, n)


def bounds(spec: ConstraintSpec, signed: bool = False) -> tuple[float, float]:
    """``(lo, hi)`` of a distance/angle constraint: ``value`` twice, or ``min``/``max``.

    A missing ``min`` is ``-inf`` for a signed distance and 0 otherwise; a
    missing ``max`` is ``+inf``. Types without bounds give ``(0, 0)``.
    """
    if spec.value is not None:
        return float(spec.value), float(spec.value)
    if spec.lower is None and spec.upper is None:
        return 0.0, 0.0
    lo = spec.lower if spec.lower is not None else (-math.inf if signed else 0.0)
    hi = spec.upper if spec.upper is not None else math.inf
    return float(lo), float(hi)


def _same(spec: ConstraintSpec) -> tuple[float, float]:
    """Angle for 'directions the same' (0), or opposite with ``flip`` (pi)."""
    return (np.pi, np.pi) if spec.flip else (0.0, 0.0)


def _opposite(spec: ConstraintSpec) -> tuple[float, float]:
    """Angle for 'directions opposite' (pi, the CAD mate), or the same with ``flip`` (0)."""
    return (0.0, 0.0) if spec.flip else (np.pi, np.pi)


def _perpendicular(spec: ConstraintSpec) -> tuple[float, float]:
    return _HALF_PI, _HALF_PI


def _angle_range(spec: ConstraintSpec) -> tuple[float, float]:
    """``angle`` type: to the constrained direction, or to its negation with ``flip``."""
    lo, hi = bounds(spec)
    return (np.pi - hi, np.pi - lo) if spec.flip else (lo, hi)


def _plane_line_angle(spec: ConstraintSpec) -> tuple[float, float]:
    """Line-plane angle ``a`` <=> ``angle(normal, direction) = pi/2 - a`` (Table 2.2).

    With ``flip`` the angle is taken to the negated direction, so
    ``angle(normal, direction) = pi/2 + a``.
    """
    lo, hi = bounds(spec)
    return (_HALF_PI + lo, _HALF_PI + hi) if spec.flip else (_HALF_PI - hi, _HALF_PI - lo)


# --- rules: (f, c, spec) -> Decomposition ---------------------------------------------------


def _rot(f_dir: np.ndarray, c_dir: np.ndarray, rng: tuple[float, float]) -> tuple[RotationPart]:
    return (RotationPart(f_dir, c_dir, float(rng[0]), float(rng[1])),)


def _offset_plane(f: Feature, spec: ConstraintSpec) -> TranslationManifold:
    """The fixed plane moved by the signed distance, or the slab between the bounds (Fig. 3.5a)."""
    return offset_plane(f.point.tolist(), f.axis.tolist(), spec)


def offset_plane(
    point: Sequence[float], normal: Sequence[float], spec: ConstraintSpec
) -> TranslationManifold:
    """:func:`_offset_plane` of the plane through ``point`` (3 floats) with unit ``normal``.

    The exact solver's cold path calls it with the fixed plane already moved to
    the world frame in floats (:mod:`cstr.solver.exact`).
    """
    lo, hi = bounds(spec, signed=True) if spec.type == "distance" else (0.0, 0.0)
    (nx, ny, nz), (px, py, pz) = normal, point
    if lo == hi:
        return Plane((px + lo * nx, py + lo * ny, pz + lo * nz), (nx, ny, nz))
    off = nx * px + ny * py + nz * pz
    return Polytope.of_floats([], (0.0, 0.0, 0.0), [(nx, ny, nz)], [lo + off], [hi + off])


def _around_point(f: Feature, spec: ConstraintSpec) -> TranslationManifold:
    """Point, sphere, or shell between the bounds around the fixed point."""
    lo, hi = bounds(spec) if spec.type == "distance" else (0.0, 0.0)
    if lo == hi:
        return Point(f.point) if lo == 0 else Sphere(f.point, lo)
    return Shell(f.point, lo, hi)


def _around_axis(f: Feature, spec: ConstraintSpec) -> TranslationManifold:
    """Axis, cylinder, or thick cylinder between the bounds around the fixed axis (Fig. 2.2j)."""
    lo, hi = bounds(spec) if spec.type == "distance" else (0.0, 0.0)
    if lo == hi:
        return Line(f.point, f.axis) if lo == 0 else Cylinder(f.point, f.axis, lo)
    return ThickCylinder(f.point, f.axis, lo, hi)


def plane_plane_coincident(f: Feature, c: Feature, spec: ConstraintSpec) -> Decomposition:
    """Planes touch: normals opposite (or equal with flip), c's point on f's plane."""
    shape = _offset_plane(f, spec)
    return Decomposition(
        _rot(f.axis, c.axis, _opposite(spec)),
        (
            TranslationPart(
                shape, c.point, _plane_set(c.point, c.axis), _plane_set(f.point, f.axis)
            ),
        ),
    )


def directions(theta_of: Callable[[ConstraintSpec], tuple[float, float]]) -> Rule:
    """A rule with only a rotation part between the two features' axes.

    The rule keeps ``theta_of`` as its attribute, so the exact solver can build
    the same part from floats (:mod:`cstr.solver.exact`).
    """

    def rule(f: Feature, c: Feature, spec: ConstraintSpec) -> Decomposition:
        return Decomposition(_rot(f.axis, c.axis, theta_of(spec)), ())

    rule.theta_of = theta_of  # type: ignore[attr-defined]  (the exact solver's float path)
    rule.__doc__ = "Rotation-only constraint between the features' directions."
    return rule


def axis_coincident(f: Feature, c: Feature, spec: ConstraintSpec) -> Decomposition:
    """Axes coincide (line coincident, cylinder/circle concentric about lines)."""
    return Decomposition(
        _rot(f.axis, c.axis, _same(spec)),
        (
            TranslationPart(
                Line(f.point, f.axis),
                c.point,
                _line_set(c.point, c.axis),
                _line_set(f.point, f.axis),
            ),
        ),
    )


def axis_distance(f: Feature, c: Feature, spec: ConstraintSpec) -> Decomposition:
    """Parallel axes at a distance: c's axis on a cylinder around f's axis (Table 3.1)."""
    shape = _around_axis(f, spec)
    return Decomposition(
        _rot(f.axis, c.axis, _same(spec)),
        (TranslationPart(shape, c.point, _line_set(c.point, c.axis), _line_set(f.point, f.axis)),),
    )


def centres_coincident(f: Feature, c: Feature, spec: ConstraintSpec) -> Decomposition:
    """Circles concentric: normals aligned and centres coincide."""
    return Decomposition(
        _rot(f.axis, c.axis, _same(spec)),
        (TranslationPart(Point(f.point), c.point, _point_set(c.point), _point_set(f.point)),),
    )


def circles_coincident(f: Feature, c: Feature, spec: ConstraintSpec) -> Decomposition:
    """Circles coincide: concentric, and their radii must be equal (``mismatch`` otherwise)."""
    return centres_coincident(f, c, spec)._replace(mismatch=abs(f.radius - c.radius))


def point_on(
    shape_of: Callable[[Feature, ConstraintSpec], TranslationManifold],
    core_of: Callable[[Feature], AffineSet],
) -> Rule:
    """A rule with only a translation part: c's point on a shape built from f."""

    def rule(f: Feature, c: Feature, spec: ConstraintSpec) -> Decomposition:
        shape = shape_of(f, spec)
        return Decomposition(
            (),
            (
                TranslationPart(
                    shape,
                    c.point,
                    _point_set(c.point),
                    core_of(f),
                    type(shape) in (Point, Sphere, Shell),  # built just above by shape_of
                ),
            ),
        )

    rule.__doc__ = (
        "Translation-only constraint: the constrained point on a shape of the fixed feature."
    )
    return rule


def _centre(f: Feature) -> AffineSet:
    return _point_set(f.point)


def _axis(f: Feature) -> AffineSet:
    return _line_set(f.point, f.axis)


def _plane(f: Feature) -> AffineSet:
    return _plane_set(f.point, f.axis)


def plane_line_in(f: Feature, c: Feature, spec: ConstraintSpec) -> Decomposition:
    """Line in (or parallel at a distance to) the plane: direction normal to n, a point on it."""
    return Decomposition(
        _rot(f.axis, c.axis, (_HALF_PI, _HALF_PI)),
        (
            TranslationPart(
                _offset_plane(f, spec), c.point, _line_set(c.point, c.axis), _plane(f), False
            ),
        ),
    )


def frame_transform(f: Feature, c: Feature, spec: ConstraintSpec) -> Decomposition:
    """The constrained frame equals the fixed frame times ``target``: a fixed pose (Table 3.3)."""
    T = f.pose @ spec.target
    R_goal, R_c = T[:3, :3], c.rotation
    rot = tuple(RotationPart(R_goal[:, i], R_c[:, i], 0.0, 0.0) for i in (0, 2))
    return Decomposition(
        rot, (TranslationPart(Point(T[:3, 3]), c.point, _point_set(c.point), _point_set(T[:3, 3])),)
    )


def cylinder_line_tangent(f: Feature, c: Feature, spec: ConstraintSpec) -> Decomposition:
    """Line tangent to a cylinder: its distance from the axis is the radius (Fig. 2.2l).

    For a line direction ``d`` not along the axis ``a`` the line's point lies on one
    of two planes ``(q - p) . n = +-r``, ``n = a x d / |a x d|``; along the axis it
    lies on the cylinder surface.
    """
    p, a, r = f.point, f.axis, f.radius

    def shape_of(d: np.ndarray) -> TranslationManifold:
        n = np.cross(a, d)
        if np.linalg.norm(n) <= 1e-9:
            return Cylinder(p, a, r)
        n = n / np.linalg.norm(n)
        return Union([Plane(p + r * n, n), Plane(p - r * n, n)])

    return Decomposition(
        (),
        (
            TranslationPart(
                None, c.point, _line_set(c.point, c.axis), _axis(f), False, c.axis, shape_of
            ),
        ),
    )


def circle_line_tangent(f: Feature, c: Feature, spec: ConstraintSpec) -> Decomposition:
    """Line tangent to a circle: in its plane, at the radius from the centre (Fig. 2.2i)."""
    p, n, r = f.point, f.axis, f.radius

    def shape_of(d: np.ndarray) -> TranslationManifold:
        d = d - (d @ n) * n  # the rotation part keeps d in the plane
        m = np.cross(n, d)
        m = m / np.linalg.norm(m)
        return Union([Line(p + r * m, d), Line(p - r * m, d)])

    return Decomposition(
        _rot(f.axis, c.axis, (_HALF_PI, _HALF_PI)),
        (
            TranslationPart(
                None, c.point, _line_set(c.point, c.axis), _plane(f), False, c.axis, shape_of
            ),
        ),
    )


DECOMPOSITIONS: Mapping[tuple[str, str], Rule] = MappingProxyType(
    {
        ("point_point", "coincident"): point_on(_around_point, _centre),
        ("point_point", "distance"): point_on(_around_point, _centre),
        ("line_point", "coincident"): point_on(_around_axis, _axis),
        ("line_point", "distance"): point_on(_around_axis, _axis),
        ("plane_point", "coincident"): point_on(_offset_plane, _plane),
        ("plane_point", "distance"): point_on(_offset_plane, _plane),
        ("sphere_point", "coincident"): point_on(lambda f, s: Sphere(f.point, f.radius), _centre),
        ("cylinder_point", "coincident"): point_on(
            lambda f, s: Cylinder(f.point, f.axis, f.radius, f.height), _axis
        ),
        ("circle_point", "coincident"): point_on(
            lambda f, s: Circle(f.point, f.axis, f.radius), _centre
        ),
        ("plane_plane", "coincident"): plane_plane_coincident,
        ("plane_plane", "distance"): plane_plane_coincident,
        ("plane_plane", "parallel"): directions(_same),
        ("plane_plane", "perpendicular"): directions(_perpendicular),
        ("plane_plane", "angle"): directions(_angle_range),
        ("line_line", "coincident"): axis_coincident,
        ("line_line", "parallel"): directions(_same),
        ("line_line", "perpendicular"): directions(_perpendicular),
        ("line_line", "angle"): directions(_angle_range),
        ("line_line", "distance"): axis_distance,
        ("cylinder_cylinder", "concentric"): axis_coincident,
        ("cylinder_cylinder", "parallel"): directions(_same),
        ("cylinder_cylinder", "perpendicular"): directions(_perpendicular),
        ("cylinder_cylinder", "angle"): directions(_angle_range),
        ("cylinder_cylinder", "distance"): axis_distance,
        ("circle_circle", "concentric"): centres_coincident,
        ("circle_circle", "coincident"): circles_coincident,
        ("cylinder_line", "concentric"): axis_coincident,
        ("line_cylinder", "concentric"): axis_coincident,
        ("circle_line", "concentric"): axis_coincident,
        ("cylinder_line", "tangent"): cylinder_line_tangent,
        ("circle_line", "tangent"): circle_line_tangent,
        ("plane_line", "coincident"): plane_line_in,
        ("plane_line", "distance"): plane_line_in,
        ("plane_line", "parallel"): directions(_perpendicular),
        ("plane_line", "perpendicular"): directions(_same),
        ("plane_line", "angle"): directions(_plane_line_angle),
        ("frame_frame", "transform"): frame_transform,
    }
)


def decompose(
    spec: ConstraintSpec, f: Feature | None = None, c: Feature | None = None
) -> Decomposition:
    """Separate ``spec`` into rotation and translation parts (Table 3.1).

    ``f`` and ``c`` default to the constraint's features in their objects' frames.
    """
    rule = DECOMPOSITIONS.get((spec.geometries, spec.type))
    if rule is None:
        raise UnsupportedCombination(
            [spec.name], f"no exact rule for {spec.geometries} {spec.type}"
        )
    return rule(spec.fixed if f is None else f, spec.constrained if c is None else c, spec)


def residual(spec: ConstraintSpec, f_world: Feature, c_world: Feature) -> float:
    """Violation of ``spec`` with both features in the world frame: max over its parts.

    Rotation parts contribute how far the angle lies outside its bounds (rad),
    translation parts the distance (m) from the point to the shape (0 inside a
    bounded one).
    """
    parts = decompose(spec, f_world, c_world)
    errs = [p.violation(float(angle_between(p.v_fixed, p.v_constrained))) for p in parts.rotation]
    errs += [float(p.shape_for(p.direction).distance(p.q)) for p in parts.translation]
    return max(errs + [parts.mismatch], default=0.0)
