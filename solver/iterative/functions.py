"""The iterative solver's side of the constraint catalogue: g, lb, ub for every type.

``FORMULATIONS`` maps each ``(geometries, type)`` of
:data:`cstr.solver.catalogue.CONSTRAINT_TYPES` to a rule that writes the
constraint as a few blocks of rows ``lb <= g <= ub``
(:mod:`cstr.solver.iterative.blocks`; thesis Table 3.3, extended to every
type of the catalogue). This table is the one place where the iterative
formulation of a constraint type is defined; tests check that it covers the
catalogue.

Semantics follow spec/task-format.md: bounds from ``value`` or
``min``/``max``; plane-point, plane-plane and plane-line distances are signed
along the fixed plane's normal, every other distance is Euclidean; ``flip``
picks the relative direction of directed features exactly as the exact
solver's decomposition (:mod:`cstr.solver.constraints`) does.

Types beyond Table 3.3, in our own formulation:

- distances as lengths, where Table 3.3 squares them (fewer SLSQP iterations from
  far away, :class:`~cstr.solver.iterative.blocks.Distance`);
- ``tangent`` (cylinder_line): the common perpendicular of the cylinder axis
  and the line has the cylinder's radius; (circle_line): the line lies in
  the circle's plane at the radius from its centre;
- ``cylinder_point``: the point at the radius from the axis (and, with a
  ``height``, within half of it along the axis from the centre);
- ``circle_point``: in the circle's plane at the radius from the centre;
- ``angle`` types: ``cos`` bounds on the dot product of the directions
  (Table 3.3's Pl-Pl angle row), with the line-plane angle measured from
  the plane (``pi/2`` minus the angle to the normal, Table 2.2);
- ``circle_circle`` ``coincident``: the same centre and axis as
  ``concentric`` (the radii are constants no pose can change).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from types import MappingProxyType
from typing import NamedTuple

import numpy as np

from cstr.solver.geometry.features import Feature
from cstr.solver.geometry.rotations import perpendicular_basis
from cstr.solver.geometry.tolerances import ANGLE_TOL
from cstr.solver.problem import ConstraintSpec

__all__ = [
    "OWN_MEASURE",
    "SideData",
    "Part",
    "Formulation",
    "FORMULATIONS",
    "formulate",
    "side_data",
]

_INF = math.inf
_HALF_PI = math.pi / 2


class SideData(NamedTuple):
    """One side of a constraint in its object's frame: a point (3,) and direction rows (3, 3)."""

    point: np.ndarray
    D: np.ndarray


class Part(NamedTuple):
    """One block of a constraint: block name, row bounds, and whether ``n_c`` is negated."""

    block: str
    lb: tuple[float, ...]
    ub: tuple[float, ...]
    negate_c: bool = False


class Formulation(NamedTuple):
    """A constraint written for the iterative solver: its blocks and the data of its sides."""

    parts: tuple[Part, ...]
    fixed: SideData
    constrained: SideData


Rule = Callable[[ConstraintSpec], tuple[Part, ...]]

OWN_MEASURE: frozenset[tuple[str, str]] = frozenset(
    {("circle_point", "coincident"), ("circle_line", "tangent"), ("frame_frame", "transform")}
)
"""Types whose violation the blocks measure differently from the exact decomposition's
residual (:func:`cstr.solver.constraints.residual`); both are 0 exactly when the constraint
holds. Ours: the larger of the plane offset and the radial error (not the distance to the
circle); the tangent's three conditions (not the mixed manifold's distance); the geodesic
angle between the frames (not the larger angle between two of their axes). For every other
type the two are the same number (tests/test_iterative.py)."""


def side_data(f: Feature) -> SideData:
    """The point and direction rows of a feature (its own frame -> the object's frame).

    Directed features give ``(axis, perp1, perp2)`` (right-handed, Table 2.3's
    ``n_perp`` directions); a frame its x, y, z axes; points and spheres the
    object's own axes (so that point coincidence is three regular rows).
    """
    if f.kind == "frame":
        D = np.array(f.rotation, dtype=float).T
    elif f.axis is not None:
        p1, p2 = perpendicular_basis(f.axis)
        D = np.stack([f.axis, p1, p2])
    else:
        D = np.eye(3)
    return SideData(np.array(f.point, dtype=float), D)


# --- bounds ---------------------------------------------------------------------------------


def _range(spec: ConstraintSpec, lower_default: float) -> tuple[float, float]:
    """``(lo, hi)`` from ``value`` or ``min``/``max``."""
    if spec.value is not None:
        return float(spec.value), float(spec.value)
    lo = lower_default if spec.lower is None else float(spec.lower)
    hi = _INF if spec.upper is None else float(spec.upper)
    return lo, hi


def _lengths(lo: float, hi: float) -> tuple[tuple[float], tuple[float]]:
    """Bounds on a length in ``[lo, hi]`` (lo >= 0; a zero lower bound always holds)."""
    return ((lo if lo > 0 else -_INF),), (hi,)


def _same(spec: ConstraintSpec) -> bool:
    """``negate_c`` for "directions the same" (negated with ``flip``)."""
    return spec.flip


def _opposite(spec: ConstraintSpec) -> bool:
    """``negate_c`` for "directions opposite" (the plane mate; the same with ``flip``)."""
    return not spec.flip


def _parallel(negate: bool) -> Part:
    return Part("parallel", (0.0, 0.0), (0.0, 0.0), negate)


def _angle_parts(lo: float, hi: float, negate: bool) -> tuple[Part, ...]:
    """``angle(n_f, +-n_c)`` in ``[lo, hi]``: parallel forms at 0 and pi, cos bounds otherwise."""
    lo, hi = max(lo, 0.0), min(hi, math.pi)
    if hi - lo <= ANGLE_TOL and hi <= ANGLE_TOL:
        return (_parallel(negate),)
    if hi - lo <= ANGLE_TOL and lo >= math.pi - ANGLE_TOL:
        return (_parallel(not negate),)
    ub = math.cos(lo) if lo > ANGLE_TOL else _INF
    lb = math.cos(hi) if hi < math.pi - ANGLE_TOL else -_INF
    return (Part("angle", (lb,), (ub,), negate),)


def _perpendicular(spec: ConstraintSpec) -> tuple[Part, ...]:
    return (Part("angle", (0.0,), (0.0,)),)


def _offset(spec: ConstraintSpec) -> Part:
    lo, hi = (0.0, 0.0) if spec.type != "distance" else _range(spec, -_INF)
    return Part("offset", (lo,), (hi,))


# --- rules ----------------------------------------------------------------------------------


def _point_point(spec: ConstraintSpec) -> tuple[Part, ...]:
    lo, hi = (0.0, 0.0) if spec.type == "coincident" else _range(spec, 0.0)
    if hi <= 0.0:
        return (Part("coincide", (0.0,) * 3, (0.0,) * 3),)
    return (Part("distance", *_lengths(lo, hi)),)


def _line_point(spec: ConstraintSpec) -> tuple[Part, ...]:
    lo, hi = (0.0, 0.0) if spec.type == "coincident" else _range(spec, 0.0)
    if hi <= 0.0:
        return (Part("on_axis", (0.0, 0.0), (0.0, 0.0)),)
    return (Part("axis_distance", *_lengths(lo, hi)),)


def _plane_point(spec: ConstraintSpec) -> tuple[Part, ...]:
    return (_offset(spec),)


def _sphere_point(spec: ConstraintSpec) -> tuple[Part, ...]:
    r = spec.fixed.radius
    return (Part("distance", (r,), (r,)),)


def _cylinder_point(spec: ConstraintSpec) -> tuple[Part, ...]:
    r = spec.fixed.radius
    parts = (Part("axis_distance", (r,), (r,)),)
    if spec.fixed.height is not None:
        h = 0.5 * spec.fixed.height
        parts += (Part("offset", (-h,), (h,)),)
    return parts


def _circle_point(spec: ConstraintSpec) -> tuple[Part, ...]:
    r = spec.fixed.radius
    return (Part("offset", (0.0,), (0.0,)), Part("distance", (r,), (r,)))


def _axes_coincide(spec: ConstraintSpec) -> tuple[Part, ...]:
    """Lines coincide / cylinders, circles and lines concentric about their axes."""
    return (_parallel(_same(spec)), Part("on_axis", (0.0, 0.0), (0.0, 0.0)))


def _centres_coincide(spec: ConstraintSpec) -> tuple[Part, ...]:
    """Circles concentric: axes along each other and the centres on each other."""
    return (_parallel(_same(spec)), Part("coincide", (0.0,) * 3, (0.0,) * 3))


def _axis_distance(spec: ConstraintSpec) -> tuple[Part, ...]:
    """Parallel axes at a distance (Table 3.3 L-L Dist)."""
    lo, hi = _range(spec, 0.0)
    if hi <= 0.0:
        return _axes_coincide(spec)
    return (_parallel(_same(spec)), Part("axis_distance", *_lengths(lo, hi)))


def _directions_parallel(spec: ConstraintSpec) -> tuple[Part, ...]:
    return (_parallel(_same(spec)),)


def _angle(spec: ConstraintSpec) -> tuple[Part, ...]:
    lo, hi = _range(spec, 0.0)
    return _angle_parts(lo, hi, spec.flip)


def _plane_plane_touch(spec: ConstraintSpec) -> tuple[Part, ...]:
    """Planes coincide or at a signed distance: normals opposite (Table 3.3 Pl-Pl)."""
    return (_parallel(_opposite(spec)), _offset(spec))


def _plane_line_in(spec: ConstraintSpec) -> tuple[Part, ...]:
    """Line in the plane, or parallel to it at a signed distance."""
    return (Part("angle", (0.0,), (0.0,)), _offset(spec))


def _plane_line_angle(spec: ConstraintSpec) -> tuple[Part, ...]:
    """Angle ``a`` of a line with a plane: ``angle(n, a_c) = pi/2 - a`` (Table 2.2)."""
    lo, hi = _range(spec, 0.0)
    return _angle_parts(_HALF_PI - hi, _HALF_PI - lo, spec.flip)


def _cylinder_line_tangent(spec: ConstraintSpec) -> tuple[Part, ...]:
    r = spec.fixed.radius
    return (Part("tangent", (r,), (r,)),)


def _circle_line_tangent(spec: ConstraintSpec) -> tuple[Part, ...]:
    """The line in the circle's plane, at the radius from the centre (Fig. 2.2i)."""
    r = spec.fixed.radius
    return (
        Part("angle", (0.0,), (0.0,)),
        Part("offset", (0.0,), (0.0,)),
        Part("line_distance", (r,), (r,)),
    )


def _frame_transform(spec: ConstraintSpec) -> tuple[Part, ...]:
    return (
        Part("same_frame", (0.0,) * 3, (0.0,) * 3),
        Part("coincide", (0.0,) * 3, (0.0,) * 3),
    )


FORMULATIONS: Mapping[tuple[str, str], Rule] = MappingProxyType(
    {
        ("point_point", "coincident"): _point_point,
        ("point_point", "distance"): _point_point,
        ("line_point", "coincident"): _line_point,
        ("line_point", "distance"): _line_point,
        ("plane_point", "coincident"): _plane_point,
        ("plane_point", "distance"): _plane_point,
        ("sphere_point", "coincident"): _sphere_point,
        ("cylinder_point", "coincident"): _cylinder_point,
        ("circle_point", "coincident"): _circle_point,
        ("line_line", "coincident"): _axes_coincide,
        ("line_line", "parallel"): _directions_parallel,
        ("line_line", "perpendicular"): _perpendicular,
        ("line_line", "distance"): _axis_distance,
        ("line_line", "angle"): _angle,
        ("plane_plane", "coincident"): _plane_plane_touch,
        ("plane_plane", "distance"): _plane_plane_touch,
        ("plane_plane", "parallel"): _directions_parallel,
        ("plane_plane", "perpendicular"): _perpendicular,
        ("plane_plane", "angle"): _angle,
        ("plane_line", "coincident"): _plane_line_in,
        ("plane_line", "distance"): _plane_line_in,
        ("plane_line", "parallel"): _perpendicular,
        ("plane_line", "perpendicular"): _directions_parallel,
        ("plane_line", "angle"): _plane_line_angle,
        ("cylinder_cylinder", "concentric"): _axes_coincide,
        ("cylinder_cylinder", "parallel"): _directions_parallel,
        ("cylinder_cylinder", "perpendicular"): _perpendicular,
        ("cylinder_cylinder", "distance"): _axis_distance,
        ("cylinder_cylinder", "angle"): _angle,
        ("circle_circle", "concentric"): _centres_coincide,
        ("circle_circle", "coincident"): _centres_coincide,
        ("cylinder_line", "concentric"): _axes_coincide,
        ("cylinder_line", "tangent"): _cylinder_line_tangent,
        ("line_cylinder", "concentric"): _axes_coincide,
        ("circle_line", "concentric"): _axes_coincide,
        ("circle_line", "tangent"): _circle_line_tangent,
        ("frame_frame", "transform"): _frame_transform,
    }
)
"""``(geometries, type)`` -> rule writing the constraint as blocks of rows (Table 3.3)."""


def formulate(spec: ConstraintSpec) -> Formulation:
    """The iterative formulation of one constraint, with its sides in their objects' frames.

    Raises:
        KeyError: the pair/type is not in the catalogue (the schema rejects such tasks).
    """
    parts = FORMULATIONS[(spec.geometries, spec.type)](spec)
    fixed = side_data(spec.fixed)
    if spec.type == "transform":  # the goal frame: the fixed frame times the target
        T = spec.fixed.pose @ spec.target
        fixed = SideData(T[:3, 3].copy(), T[:3, :3].T.copy())
    return Formulation(parts, fixed, side_data(spec.constrained))
