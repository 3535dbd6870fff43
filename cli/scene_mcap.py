"""A solve result as a Foxglove scene in an MCAP file (``cstr solve task.json -o scene.mcap``).

The file holds JSON messages of two Foxglove types, each with its JSON Schema
(:mod:`cstr.cli.foxglove`), so Foxglove's 3D panel draws it as it is:

``/tf`` (``foxglove.FrameTransforms``)
    One frame per object, named after the object (its ``name``, or
    ``object<id>`` when it has none or the name is taken), child of
    ``world``, and a frame ``<name>/initial`` at its starting pose. Messages
    at ``t = 0, 0.05, ..., 1 s`` (:data:`ANIMATION_STEPS`) move each object
    from its initial pose (t = 0) to its solved pose (t = 1 s): scrubbing
    the timeline animates the solve. On the way, the object's anchor point
    moves on a straight line and its rotation turns about one fixed axis.
``/cstr/objects`` (``foxglove.SceneUpdate``, at t = 0)
    Per object, following its frame: ``<name>/mesh`` (the ``file`` mesh, as
    a triangle list, when the task gives one), ``<name>/features`` (every
    feature the constraints use, in the object's frame: planes as thin
    squares with a normal arrow, lines as arrows, circles as rings,
    cylinders, spheres, points as small spheres, frames as three arrows) and
    ``<name>/label``.
``/cstr/initial`` (``foxglove.SceneUpdate``, at t = 0)
    ``<name>/initial``: a translucent copy of each moving object at its
    starting pose.
``/cstr/nullspace`` (``foxglove.SceneUpdate``, at t = 0)
    ``<name>/nullspace``, in ``world``: the object's free motion where it
    has a shape (thesis Section 2.4.3): the translation manifold the
    object's anchor point may move on (:data:`TRANSLATION_SHAPES`: points,
    lines, segments, planes, polygons, circles, ellipses, annuli, spheres,
    shells, cylinders, thick cylinders, slabs, boxes, parallelepipeds,
    polytopes) and, at the solved anchor, the free rotation (an arc with an
    arrow head about each free axis; the cone(s) a body axis keeps to under
    an angle constraint, opening towards the object; three rings for free
    rotation). ``<name>/anchor``: a marker on the anchor point itself, the
    body point the solver moved least (``nullspace.translation.anchor``).
    A manifold without a shape (R3, a fixed rotation, an unknown name) is
    named in the metadata only.
``/cstr/status`` (``foxglove.SceneUpdate``, at t = 0)
    ``status``: the result status, total DoF and message, above the scene.

Every entity carries metadata (object, id, DoF, manifolds) and keeps its id
between runs. Colours: the fixed object grey; each moving object its own
colour from :data:`PALETTE`, used for its features, mesh, copy at the
initial pose and nullspace alike.

Sizes follow the scene (:class:`Sizes`): the *scene size* is the diagonal of
the box around every object origin, feature and nullspace point (at least
:data:`MIN_SCENE_SIZE`). Unbounded shapes (lines, planes, slabs, cylinders
without height, unbounded box edges) are drawn :data:`UNBOUNDED_FRACTION`
times the scene size across, centred on the solved anchor.

When the solve fails, the scene shows the objects at their initial poses
(both ``/tf`` ends equal) and the status text carries the message.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, NamedTuple

import numpy as np

from cstr.cli import foxglove as fg
from cstr.schemas.loader import resolve_file
from cstr.schemas.names import SOLVED
from cstr.solver.catalogue import split_geometries
from cstr.solver.geometry.rotations import (
    matrix_to_rotvec,
    minimal_rotation,
    perpendicular_basis,
    rotvec_to_matrix,
)
from cstr.solver.geometry.tolerances import DEGENERATE_NORM

if TYPE_CHECKING:
    from cstr.schemas.loader import LoadedTask
    from cstr.schemas.task import Feature

__all__ = [
    "WORLD",
    "TF_TOPIC",
    "OBJECTS_TOPIC",
    "INITIAL_TOPIC",
    "NULLSPACE_TOPIC",
    "STATUS_TOPIC",
    "SOLVE_DURATION_NS",
    "ANIMATION_STEPS",
    "MAX_MESH_TRIANGLES",
    "MIN_SCENE_SIZE",
    "UNBOUNDED_FRACTION",
    "PALETTE",
    "FIXED_COLOUR",
    "TRANSLATION_SHAPES",
    "Sizes",
    "SceneMessage",
    "Scene",
    "build_scene",
    "write_scene",
    "write_messages",
    "cluster_vertices",
]

WORLD = "world"
"""The root frame; task poses are given in it."""
TF_TOPIC = "/tf"
OBJECTS_TOPIC = "/cstr/objects"
INITIAL_TOPIC = "/cstr/initial"
NULLSPACE_TOPIC = "/cstr/nullspace"
STATUS_TOPIC = "/cstr/status"

SOLVE_DURATION_NS = 1_000_000_000
"""Time (ns) at which the objects reach their solved poses; they start at t = 0."""
ANIMATION_STEPS = 20
"""Number of ``/tf`` steps from the initial to the solved poses (21 messages)."""

MAX_MESH_TRIANGLES = 20_000
"""Meshes with more triangles are simplified (:func:`cluster_vertices`) to at most this many."""
MESH_DECIMALS = 6
"""Mesh vertex coordinates are written rounded to this many decimals (1 µm for metres)."""

MIN_SCENE_SIZE = 0.2
"""Smallest scene size (m), for scenes whose points nearly coincide."""
FEATURE_FRACTION = 0.25
"""Planes' squares, lines' arrows, cylinders without height, frames' axes: × scene size."""
POINT_FRACTION = 0.03
"""Diameter of point features and anchor markers: × scene size."""
LINE_FRACTION = 0.005
"""Thickness of drawn lines and arrow shafts: × scene size."""
UNBOUNDED_FRACTION = 1.0
"""Extent of unbounded nullspace shapes (line, plane, slab, ...): × scene size."""

FIXED_COLOUR: fg.Rgba = (0.62, 0.64, 0.68, 1.0)
"""The fixed object's colour."""
PALETTE: tuple[fg.Rgba, ...] = (
    (0.20, 0.47, 0.85, 1.0),
    (0.95, 0.55, 0.15, 1.0),
    (0.25, 0.70, 0.35, 1.0),
    (0.80, 0.30, 0.65, 1.0),
    (0.85, 0.25, 0.25, 1.0),
    (0.15, 0.70, 0.75, 1.0),
    (0.60, 0.45, 0.30, 1.0),
    (0.55, 0.55, 0.15, 1.0),
)
"""Colours of the moving objects, in task order (repeating)."""
AXIS_COLOURS: tuple[fg.Rgba, ...] = (
    (0.9, 0.2, 0.2, 1.0),
    (0.2, 0.8, 0.2, 1.0),
    (0.2, 0.4, 0.9, 1.0),
)
"""x, y, z arrows of frame features."""
FAILURE_COLOUR: fg.Rgba = (0.95, 0.3, 0.3, 1.0)
STATUS_COLOUR: fg.Rgba = (0.2, 0.7, 0.3, 1.0)

SURFACE_ALPHA = 0.45
"""Opacity of feature surfaces (planes, cylinders, spheres)."""
NULLSPACE_ALPHA = 0.3
"""Opacity of nullspace surfaces."""
INITIAL_ALPHA = 0.25
"""Opacity of the copies at the initial poses."""

_CIRCLE_SEGMENTS = 64
_EX, _EZ = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])


class Sizes(NamedTuple):
    """Drawing sizes (m), all proportional to the scene size (module docstring)."""

    scene: float
    feature: float
    point: float
    line: float
    unbounded: float

    @classmethod
    def for_scene(cls, scene: float) -> Sizes:
        """The sizes for a scene of diagonal ``scene`` (m), at least :data:`MIN_SCENE_SIZE`."""
        s = max(float(scene), MIN_SCENE_SIZE)
        return cls(
            s, FEATURE_FRACTION * s, POINT_FRACTION * s, LINE_FRACTION * s, UNBOUNDED_FRACTION * s
        )


class SceneMessage(NamedTuple):
    """One message of the file: its topic, schema name, log time (ns) and JSON content."""

    topic: str
    schema: str
    log_time_ns: int
    message: Mapping[str, Any]


class Scene(NamedTuple):
    """Everything written to the MCAP file, in log-time order, and problems met on the way.

    ``warnings`` are for the user (e.g. a mesh that could not be read and was
    replaced by the object's features); ``metadata`` (task, status, solver)
    is written as the file's ``cstr`` metadata record.
    """

    messages: tuple[SceneMessage, ...]
    warnings: tuple[str, ...]
    metadata: Mapping[str, str]


class _Body(NamedTuple):
    """One object as drawn."""

    id: int
    name: str
    frame: str
    fixed: bool
    T_initial: np.ndarray
    T_solved: np.ndarray
    nullspace: Mapping[str, Any] | None
    colour: fg.Rgba
    mesh_file: Path | None
    features: tuple[tuple[str, Feature], ...]


# --- small geometry helpers ------------------------------------------------------------------


def _unit(v: Iterable[float]) -> np.ndarray:
    """``v`` normalised; the z axis for a (near) zero vector, so drawing never yields NaN."""
    v = np.asarray(v, dtype=float)
    n = float(np.linalg.norm(v))
    return v / n if n > DEGENERATE_NORM else _EZ.copy()


def _z_to(n: Iterable[float]) -> np.ndarray:
    """A rotation (3, 3) whose z axis is ``n``."""
    return minimal_rotation(_EZ, _unit(n))


def _x_to(d: Iterable[float]) -> np.ndarray:
    """A rotation (3, 3) whose x axis is ``d``."""
    return minimal_rotation(_EX, _unit(d))


def _apply(T: np.ndarray, p: Iterable[float]) -> np.ndarray:
    """``T`` (4, 4) applied to the point ``p`` (3,)."""
    return T[:3, :3] @ np.asarray(p, dtype=float) + T[:3, 3]


def _ring(centre: np.ndarray, normal: Iterable[float], radius: float) -> np.ndarray:
    """Points (N, 3) of a circle (closed by the LINE_LOOP that draws it)."""
    u, v = perpendicular_basis(_unit(normal))
    t = np.linspace(0.0, 2.0 * np.pi, _CIRCLE_SEGMENTS, endpoint=False)
    return centre + radius * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * v)


def _with_alpha(rgba: fg.Rgba, alpha: float) -> fg.Rgba:
    return (rgba[0], rgba[1], rgba[2], alpha)


def _lighter(rgba: fg.Rgba, amount: float = 0.5) -> fg.Rgba:
    r, g, b, a = rgba
    return (r + (1 - r) * amount, g + (1 - g) * amount, b + (1 - b) * amount, a)


def _interpolate(T0: np.ndarray, T1: np.ndarray, s: float, anchor: np.ndarray) -> np.ndarray:
    """The pose a fraction ``s`` of the way from ``T0`` to ``T1`` (4, 4).

    The rotation turns about the single axis of ``R0^T R1``; the body point
    ``anchor`` moves on the straight segment between its two positions.
    """
    R0, R1 = T0[:3, :3], T1[:3, :3]
    R = R0 @ rotvec_to_matrix(s * matrix_to_rotvec(R0.T @ R1))
    a = (1.0 - s) * _apply(T0, anchor) + s * _apply(T1, anchor)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = a - R @ anchor
    return T


# --- primitives collector --------------------------------------------------------------------


class _Prims:
    """Primitives of one entity, by kind, with shorthands for the shapes we draw."""

    def __init__(self, sizes: Sizes) -> None:
        self.sizes = sizes
        self.lists: dict[str, list[dict[str, Any]]] = defaultdict(list)

    def __bool__(self) -> bool:
        return any(self.lists.values())

    def arrow(
        self, tail: np.ndarray, direction: Iterable[float], length: float, c: fg.Rgba
    ) -> None:
        self.lists["arrows"].append(
            fg.arrow(tail, _x_to(direction), length, 1.5 * self.sizes.line, c)
        )

    def polyline(self, points: np.ndarray, c: fg.Rgba, kind: int = fg.LINE_STRIP) -> None:
        self.lists["lines"].append(fg.line(points, c, self.sizes.line, kind))

    def ring(self, centre: np.ndarray, normal: Iterable[float], radius: float, c: fg.Rgba) -> None:
        self.polyline(_ring(centre, normal, radius), c, fg.LINE_LOOP)

    def ball(self, centre: np.ndarray, diameter: float, c: fg.Rgba) -> None:
        self.lists["spheres"].append(fg.sphere(centre, diameter, c))

    def square(self, centre: np.ndarray, normal: Iterable[float], side: float, c: fg.Rgba) -> None:
        """A thin translucent square and its outline."""
        R = _z_to(normal)
        thickness = 0.01 * side
        self.lists["cubes"].append(fg.cube(centre, R, (side, side, thickness), c))
        h = 0.5 * side
        corners = np.array([[-h, -h, 0], [h, -h, 0], [h, h, 0], [-h, h, 0]]) @ R.T + centre
        self.polyline(corners, _with_alpha(c, 1.0), fg.LINE_LOOP)

    def tube(
        self, centre: np.ndarray, axis: Iterable[float], radius: float, height: float, c: fg.Rgba
    ) -> None:
        self.lists["cylinders"].append(fg.cylinder(centre, _z_to(axis), radius, height, c))

    def mesh(self, vertices: np.ndarray, faces: np.ndarray | None, c: fg.Rgba) -> None:
        self.lists["triangles"].append(fg.triangles(vertices, faces, c, MESH_DECIMALS))

    def label(self, position: np.ndarray, words: str, c: fg.Rgba) -> None:
        self.lists["texts"].append(fg.text(position, words, c))

    def entity(
        self, entity_id: str, frame: str, metadata: Mapping[str, str], locked: bool = True
    ) -> dict[str, Any]:
        return fg.entity(entity_id, frame, metadata=metadata, frame_locked=locked, **self.lists)


# --- features (object frame) -----------------------------------------------------------------


def _draw_feature(p: _Prims, kind: str, f: Feature, c: fg.Rgba) -> None:
    """Draw one feature of a constraint in its object's frame (spec/task-format.md, Features)."""
    s = p.sizes
    surface = _with_alpha(c, c[3] * SURFACE_ALPHA)
    point = np.asarray(f.point if f.point is not None else (0.0, 0.0, 0.0), dtype=float)
    if kind == "point":
        p.ball(point, s.point, c)
    elif kind == "line":
        d = _unit(f.direction)
        p.arrow(point - 0.5 * s.feature * d, d, s.feature, c)
    elif kind == "plane":
        p.square(point, f.normal, s.feature, surface)
        p.arrow(point, f.normal, 0.5 * s.feature, c)
    elif kind == "circle":
        p.ring(point, f.normal, f.radius, c)
        p.arrow(point, f.normal, 0.5 * s.feature, c)
    elif kind == "cylinder":
        height = f.height if f.height is not None else s.feature
        p.tube(point, f.direction, f.radius, height, surface)
        d = _unit(f.direction)
        p.polyline(np.array([point - 0.6 * height * d, point + 0.6 * height * d]), c)
    elif kind == "sphere":
        p.ball(point, 2.0 * f.radius, surface)
    elif kind == "frame":
        T = np.asarray(f.transformation, dtype=float)
        for axis in range(3):
            p.arrow(T[:3, 3], T[:3, axis], 0.5 * s.feature, _with_alpha(AXIS_COLOURS[axis], c[3]))


def _object_features(loaded: LoadedTask) -> dict[int, list[tuple[str, Feature]]]:
    """Each object's distinct features (kind, feature), in constraint order."""
    out: dict[int, dict[tuple[str, Feature], None]] = defaultdict(dict)
    for c in loaded.task.constraints:
        kinds = split_geometries(c.geometries)
        if kinds is None:  # the loader accepts catalogue pairs only; nothing to draw otherwise
            continue
        for kind, feature in zip(kinds, (c.fixed, c.constrained), strict=True):
            out[feature.pose_index][(kind, feature)] = None
    return {k: list(v) for k, v in out.items()}


# --- nullspace (world frame) -----------------------------------------------------------------


def _vec(params: Mapping[str, Any], key: str) -> np.ndarray:
    return np.asarray(params[key], dtype=float)


def _on_line(p: np.ndarray, d: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The point of the line ``p + t d`` (unit ``d``) nearest to ``q``."""
    return p + float((q - p) @ d) * d


def _draw_point(p: _Prims, m: Mapping[str, Any], anchor: np.ndarray, c: fg.Rgba) -> None:
    p.ball(_vec(m, "point"), 2.0 * p.sizes.point, _with_alpha(c, NULLSPACE_ALPHA + 0.2))


def _draw_points(p: _Prims, m: Mapping[str, Any], anchor: np.ndarray, c: fg.Rgba) -> None:
    for q in m["points"]:
        p.ball(np.asarray(q, dtype=float), 2.0 * p.sizes.point, _with_alpha(c, NULLSPACE_ALPHA))


def _draw_line(p: _Prims, m: Mapping[str, Any], anchor: np.ndarray, c: fg.Rgba) -> None:
    d = _unit(m["direction"])
    centre = _on_line(_vec(m, "point"), d, anchor)
    half = 0.5 * p.sizes.unbounded
    p.polyline(np.array([centre - half * d, centre + half * d]), c)


def _span(
    lo: float | None, hi: float | None, middle: float, unbounded: float
) -> tuple[float, float]:
    """A finite range ``(lo, hi)`` from optional bounds, for drawing.

    A missing bound lies ``unbounded`` beyond the other one; with neither, the
    range is ``unbounded`` wide, centred on ``middle``.
    """
    if lo is None and hi is None:
        return middle - 0.5 * unbounded, middle + 0.5 * unbounded
    if lo is None:
        return float(hi) - unbounded, float(hi)
    if hi is None:
        return float(lo), float(lo) + unbounded
    return float(lo), float(hi)


def _draw_segment(p: _Prims, m: Mapping[str, Any], anchor: np.ndarray, c: fg.Rgba) -> None:
    """``{start, end}``, or a ray / bounded piece ``{point, direction, min, max}`` of a line."""
    if "start" in m:
        start, end = _vec(m, "start"), _vec(m, "end")
    else:
        d, q = _unit(m["direction"]), _vec(m, "point")
        lo, hi = _span(m.get("min"), m.get("max"), float((anchor - q) @ d), p.sizes.unbounded)
        start, end = q + lo * d, q + hi * d
    p.polyline(np.array([start, end]), c)
    for q, bound in ((start, "start"), (end, "end")):
        if bound in m or m.get("min" if bound == "start" else "max") is not None:
            p.ball(q, p.sizes.point, c)


def _draw_plane(p: _Prims, m: Mapping[str, Any], anchor: np.ndarray, c: fg.Rgba) -> None:
    n = _unit(m["normal"])
    centre = anchor - float((anchor - _vec(m, "point")) @ n) * n
    p.square(centre, n, p.sizes.unbounded, _with_alpha(c, NULLSPACE_ALPHA))


def _draw_circle(p: _Prims, m: Mapping[str, Any], anchor: np.ndarray, c: fg.Rgba) -> None:
    p.ring(_vec(m, "point"), m["normal"], float(m["radius"]), c)


def _draw_ellipse(p: _Prims, m: Mapping[str, Any], anchor: np.ndarray, c: fg.Rgba) -> None:
    n = _unit(m["normal"])
    u = _unit(_vec(m, "majorAxis") - float(_vec(m, "majorAxis") @ n) * n)
    v = np.cross(n, u)
    t = np.linspace(0.0, 2.0 * np.pi, _CIRCLE_SEGMENTS, endpoint=False)[:, None]
    a, b = float(m["a"]), float(m["b"])
    p.polyline(_vec(m, "point") + a * np.cos(t) * u + b * np.sin(t) * v, c, fg.LINE_LOOP)


def _draw_sphere(p: _Prims, m: Mapping[str, Any], anchor: np.ndarray, c: fg.Rgba) -> None:
    p.ball(_vec(m, "point"), 2.0 * float(m["radius"]), _with_alpha(c, NULLSPACE_ALPHA))


def _draw_shell(p: _Prims, m: Mapping[str, Any], anchor: np.ndarray, c: fg.Rgba) -> None:
    """The space between two concentric spheres (outer one absent when unbounded)."""
    centre = _vec(m, "point")
    if m.get("radiusMax") is not None:
        p.ball(centre, 2.0 * float(m["radiusMax"]), _with_alpha(c, 0.5 * NULLSPACE_ALPHA))
    if float(m.get("radiusMin") or 0.0) > 0.0:
        p.ball(centre, 2.0 * float(m["radiusMin"]), _with_alpha(c, NULLSPACE_ALPHA))


def _draw_annulus(p: _Prims, m: Mapping[str, Any], anchor: np.ndarray, c: fg.Rgba) -> None:
    """A flat ring between two radii in a plane (outer radius clipped when unbounded)."""
    centre, n = _vec(m, "point"), _unit(m["normal"])
    r_in = float(m.get("radiusMin") or 0.0)
    r_max = m.get("radiusMax")
    r_out = float(r_max) if r_max is not None else r_in + 0.5 * p.sizes.unbounded
    inner, outer = _ring(centre, n, r_in), _ring(centre, n, r_out)
    k = len(inner)
    i = np.arange(k)
    j = (i + 1) % k
    faces = np.concatenate([np.stack([i, j, k + i], 1), np.stack([j, k + j, k + i], 1)])
    vertices = np.vstack([inner, outer])
    p.lists["triangles"].append(fg.triangles(vertices, faces, _with_alpha(c, NULLSPACE_ALPHA)))
    if r_in > 0.0:
        p.polyline(inner, c, fg.LINE_LOOP)
    if r_max is not None:
        p.polyline(outer, c, fg.LINE_LOOP)


def _axial(
    m: Mapping[str, Any], anchor: np.ndarray, unbounded: float
) -> tuple[np.ndarray, np.ndarray, float]:
    """Axis direction, drawn centre and drawn height of a cylinder-like manifold.

    The axial extent is ``height`` centred on ``point``, or ``axialMin``..``axialMax``
    (offsets along the axis from ``point``); unbounded ends are clipped (:func:`_span`).
    """
    d = _unit(m["direction"])
    point = _vec(m, "point")
    if m.get("height") is not None:
        return d, point, float(m["height"])
    lo, hi = _span(m.get("axialMin"), m.get("axialMax"), float((anchor - point) @ d), unbounded)
    return d, point + 0.5 * (lo + hi) * d, hi - lo


def _draw_cylinder(p: _Prims, m: Mapping[str, Any], anchor: np.ndarray, c: fg.Rgba) -> None:
    d, centre, height = _axial(m, anchor, p.sizes.unbounded)
    r = float(m["radius"])
    p.tube(centre, d, r, height, _with_alpha(c, NULLSPACE_ALPHA))
    for end in (-0.5, 0.5):
        p.ring(centre + end * height * d, d, r, c)


def _draw_thick_cylinder(p: _Prims, m: Mapping[str, Any], anchor: np.ndarray, c: fg.Rgba) -> None:
    """The space between two coaxial cylinders: the outer one translucent, rings at the ends."""
    d, centre, height = _axial(m, anchor, p.sizes.unbounded)
    r_in = float(m.get("radiusMin") or 0.0)
    r_out = m.get("radiusMax")
    if r_out is not None:
        p.tube(centre, d, float(r_out), height, _with_alpha(c, 0.5 * NULLSPACE_ALPHA))
    if r_in > 0.0:
        p.tube(centre, d, r_in, height, _with_alpha(c, NULLSPACE_ALPHA))
    for end in (-0.5, 0.5):
        for r in (r_in, r_out):
            if r is not None and r > 0.0:
                p.ring(centre + end * height * d, d, float(r), c)


_BOX_CORNERS = np.array([[i, j, k] for i in (-0.5, 0.5) for j in (-0.5, 0.5) for k in (-0.5, 0.5)])
# corner index = 4 i + 2 j + k; the six faces as quads, each split in two triangles
_BOX_QUADS = ((0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5))
_BOX_FACES = np.array([t for a, b, q, d in _BOX_QUADS for t in ((a, b, q), (a, q, d))])
_BOX_EDGES = np.array([(i, i ^ bit) for i in range(8) for bit in (1, 2, 4) if i < i ^ bit])


def _draw_box(p: _Prims, m: Mapping[str, Any], anchor: np.ndarray, c: fg.Rgba) -> None:
    """A box or parallelepiped: translucent faces and its 12 edges (unbounded axes clipped)."""
    centre = _vec(m, "point")
    axes = [_unit(a) for a in m["axes"]]
    edges = []
    for a, length in zip(axes, m["lengths"], strict=True):
        if length is None:  # unbounded: a finite stretch centred on the anchor
            centre = centre + float((anchor - centre) @ a) * a
            length = p.sizes.unbounded
        edges.append(float(length) * a)
    corners = centre + _BOX_CORNERS @ np.array(edges)
    p.lists["triangles"].append(fg.triangles(corners, _BOX_FACES, _with_alpha(c, NULLSPACE_ALPHA)))
    p.polyline(corners[_BOX_EDGES.ravel()], c, fg.LINE_LIST)


def _draw_slab(p: _Prims, m: Mapping[str, Any], anchor: np.ndarray, c: fg.Rgba) -> None:
    """The space between two parallel planes, offsets ``min``/``max`` along ``normal``."""
    n = _unit(m["normal"])
    point = _vec(m, "point")
    lo, hi = _span(m.get("min"), m.get("max"), float((anchor - point) @ n), p.sizes.unbounded)
    mid = anchor - float((anchor - point) @ n) * n + 0.5 * (lo + hi) * n
    u, v = perpendicular_basis(n)
    _draw_box(p, {"point": mid, "axes": [u, v, n], "lengths": [None, None, hi - lo]}, anchor, c)


def _halfspaces(m: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """``A x <= b`` of a polytope's bounds ``min_i <= normals_i . x <= max_i``."""
    rows, rhs = [], []
    for n, lo, hi in zip(m["normals"], m["min"], m["max"], strict=True):
        n = np.asarray(n, dtype=float)
        if hi is not None:
            rows.append(n)
            rhs.append(float(hi))
        if lo is not None:
            rows.append(-n)
            rhs.append(-float(lo))
    return np.array(rows).reshape(-1, 3), np.array(rhs)


def _clip_polygon(polygon: np.ndarray, a: np.ndarray, b: float) -> np.ndarray:
    """The part of a convex polygon (N, 3) where ``a . x <= b`` (Sutherland-Hodgman)."""
    out = []
    for i in range(len(polygon)):
        x, y = polygon[i], polygon[(i + 1) % len(polygon)]
        fx, fy = float(a @ x) - b, float(a @ y) - b
        if fx <= 0.0:
            out.append(x)
        if fx * fy < 0.0:
            out.append(x + fx / (fx - fy) * (y - x))
    return np.array(out).reshape(-1, 3)


def _draw_polygon(p: _Prims, m: Mapping[str, Any], anchor: np.ndarray, c: fg.Rgba) -> None:
    """A planar polytope (strip, parallelogram, polygon): a square around the anchor, clipped."""
    n = _unit(m["equalityNormals"][0])
    centre = anchor - float((anchor - _vec(m, "point")) @ n) * n
    u, v = perpendicular_basis(n)
    h = 0.5 * p.sizes.unbounded
    polygon = centre + np.array([[-h, -h], [h, -h], [h, h], [-h, h]]) @ np.array([u, v])
    A, b = _halfspaces(m)
    for a_i, b_i in zip(A, b, strict=True):
        polygon = _clip_polygon(polygon, a_i, float(b_i))
    if len(polygon) < 3:
        return
    faces = np.array([(0, i, i + 1) for i in range(1, len(polygon) - 1)])
    p.lists["triangles"].append(fg.triangles(polygon, faces, _with_alpha(c, NULLSPACE_ALPHA)))
    p.polyline(polygon, c, fg.LINE_LOOP)


def _draw_polyhedron(p: _Prims, m: Mapping[str, Any], anchor: np.ndarray, c: fg.Rgba) -> None:
    """A solid polytope, clipped to a cube around the anchor: hull faces and edges (scipy)."""
    from scipy.optimize import linprog
    from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError

    A, b = _halfspaces(m)
    h = 0.5 * p.sizes.unbounded
    A = np.vstack([A, np.eye(3), -np.eye(3)])
    b = np.concatenate([b, anchor + h, h - anchor])
    # the centre of the largest ball inside: a strictly interior point for qhull
    norms = np.linalg.norm(A, axis=1)
    lp = linprog(
        np.r_[0.0, 0.0, 0.0, -1.0],
        A_ub=np.hstack([A, norms[:, None]]),
        b_ub=b,
        bounds=[(None, None)] * 3 + [(0.0, None)],
    )
    if not lp.success or lp.x[3] <= DEGENERATE_NORM:
        return
    try:
        corners = HalfspaceIntersection(np.hstack([A, -b[:, None]]), lp.x[:3]).intersections
        hull = ConvexHull(corners)
    except QhullError:
        return
    p.lists["triangles"].append(
        fg.triangles(corners, hull.simplices, _with_alpha(c, NULLSPACE_ALPHA))
    )
    # an edge is drawn where its two triangles lie in different planes (not a face diagonal)
    edges = []
    for i, neighbours in enumerate(hull.neighbors):
        for k, j in enumerate(neighbours):
            same = np.allclose(hull.equations[i], hull.equations[j], atol=1e-9)
            if i < j and not same:
                edges.append(np.delete(hull.simplices[i], k))
    if edges:
        p.polyline(corners[np.array(edges).ravel()], c, fg.LINE_LIST)


def _draw_polytope(p: _Prims, m: Mapping[str, Any], anchor: np.ndarray, c: fg.Rgba) -> None:
    """A general polytope ``{point, equalityNormals, normals, min, max}`` by its dimension."""
    k = len(m.get("equalityNormals", ()))
    if k == 0:
        _draw_polyhedron(p, m, anchor, c)
    elif k == 1:
        _draw_polygon(p, m, anchor, c)


_Draw = Callable[[_Prims, Mapping[str, Any], np.ndarray, fg.Rgba], None]

TRANSLATION_SHAPES: Mapping[str, _Draw] = {
    "Point": _draw_point,
    "Points": _draw_points,
    "Line": _draw_line,
    "LineSegment": _draw_segment,
    "Plane": _draw_plane,
    "Circle": _draw_circle,
    "Ellipse": _draw_ellipse,
    "Sphere": _draw_sphere,
    "Shell": _draw_shell,
    "Annulus": _draw_annulus,
    "Cylinder": _draw_cylinder,
    "ThickCylinder": _draw_thick_cylinder,
    "Slab": _draw_slab,
    "Box": _draw_box,
    "Parallelepiped": _draw_box,
    "InfiniteParallelepiped": _draw_box,
    "Strip": _draw_polytope,
    "Parallelogram": _draw_polytope,
    "Polygon": _draw_polytope,
    "Polytope": _draw_polytope,
}
"""Translation manifold name (result file) -> how its shape is drawn; R3 has none."""


def _draw_arc(p: _Prims, centre: np.ndarray, axis: np.ndarray, radius: float, c: fg.Rgba) -> None:
    """A 300° arc about ``axis`` with an arrow head (right-hand sense), and the axis itself."""
    u, v = perpendicular_basis(axis)
    t = np.linspace(0.0, np.radians(300.0), 50)[:, None]
    arc = centre + radius * (np.cos(t) * u + np.sin(t) * v)
    p.polyline(arc, c)
    tangent = -np.sin(t[-1]) * u + np.cos(t[-1]) * v
    p.arrow(arc[-1], tangent, 0.3 * radius, c)
    p.polyline(np.array([centre - 1.5 * radius * axis, centre + 1.5 * radius * axis]), c)


def _draw_cone(
    p: _Prims, apex: np.ndarray, axis: np.ndarray, half_angle: float, length: float, c: fg.Rgba
) -> None:
    """The cone of directions at ``half_angle`` from ``axis``: its rim and eight generators."""
    rim_centre = apex + length * math.cos(half_angle) * axis
    rim = _ring(rim_centre, axis, length * math.sin(half_angle))
    p.polyline(rim, c, fg.LINE_LOOP)
    step = len(rim) // 8
    p.polyline(np.array([q for r in rim[::step] for q in (apex, r)]), c, fg.LINE_LIST)


_CONE_KEYS = ("angle", "angleMin", "angleMax")
"""Rotation manifold parameters holding an angle between ``axis`` and the body axis."""


def _draw_rotation(
    p: _Prims, m: Mapping[str, Any], anchor: np.ndarray, c: fg.Rgba, body: np.ndarray
) -> None:
    """The free rotation at the solved anchor (module docstring).

    An arc about every free axis (``axes``, ``axis``); for an angle between
    ``axis`` and a body axis (OneAngle, OneAngleMinMax) the cone(s) the body
    axis stays on; for SO3 three rings. A cone opens towards ``body`` (the
    object's solved origin): the cone of the body axis about ``axis`` and
    that of its opposite about ``-axis`` are the same condition.
    """
    if int(m.get("dof", 0)) == 0:
        return
    radius = 0.4 * p.sizes.feature
    if m.get("manifold") == "SO3":
        for axis in np.eye(3):
            p.ring(anchor, axis, radius, c)
        return
    axes = [_unit(a) for a in m.get("axes", [])]
    if m.get("axis") is not None:
        axes.append(_unit(m["axis"]))
    for axis in axes:
        _draw_arc(p, anchor, axis, radius, c)
    if m.get("axis") is not None:
        w = _unit(m["axis"])
        w = -w if float((body - anchor) @ w) < 0.0 else w
        for key in _CONE_KEYS:
            if m.get(key) is not None and 0.0 < float(m[key]) < math.pi:
                _draw_cone(p, anchor, w, float(m[key]), 2.0 * radius, c)


# --- the scene -------------------------------------------------------------------------------


def _frame_names(objects: Sequence[Any]) -> dict[int, str]:
    """A unique frame name per object id: its name, else ``object<id>``."""
    out: dict[int, str] = {}
    taken = {WORLD}
    for obj in objects:
        name = obj.name if obj.name else f"object{obj.id}"
        if name in taken or name.endswith("/initial"):
            name = f"{name}#{obj.id}"
        taken.add(name)
        out[obj.id] = name
    return out


def _bodies(result: Mapping[str, Any], loaded: LoadedTask) -> list[_Body]:
    task = loaded.task
    objects = task.objects
    fixed_id = task.fixed_pose_id if task.fixed_pose_id is not None else objects[0].id
    solved = {o["id"]: o for o in result.get("objects", [])}
    frames = _frame_names(objects)
    features = _object_features(loaded)
    bodies = []
    moving = 0
    for obj in objects:
        T0 = np.asarray(obj.transformation, dtype=float)
        entry = solved.get(obj.id)
        T1 = np.asarray(entry["transformation"], dtype=float) if entry else T0
        fixed = obj.id == fixed_id
        colour = FIXED_COLOUR if fixed else PALETTE[moving % len(PALETTE)]
        moving += 0 if fixed else 1
        mesh = resolve_file(loaded.path, obj.file) if obj.file else None
        bodies.append(
            _Body(
                obj.id,
                obj.name or f"object {obj.id}",
                frames[obj.id],
                fixed,
                T0,
                T1,
                entry.get("nullspace") if entry else None,
                colour,
                mesh,
                tuple(features.get(obj.id, ())),
            )
        )
    return bodies


def _anchor(body: _Body) -> np.ndarray:
    """The body point the solver moved by the least (``nullspace...anchor``), else the origin."""
    ns = body.nullspace or {}
    entry = ns.get("translation") or ns.get("manifold") or {}
    return np.asarray(entry.get("anchor", (0.0, 0.0, 0.0)), dtype=float)


def _scene_points(bodies: Sequence[_Body]) -> tuple[np.ndarray, float]:
    """World points that the view must hold (N, 3), and the largest radius drawn."""
    points = []
    radius = 0.0
    for b in bodies:
        for T in (b.T_initial, b.T_solved):
            points.append(T[:3, 3])
            for _, f in b.features:
                if f.point is not None:
                    points.append(_apply(T, f.point))
                radius = max(radius, f.radius or 0.0, 0.5 * (f.height or 0.0))
        ns = b.nullspace or {}
        for entry in (ns.get("translation"), ns.get("manifold")):
            if entry and entry.get("point") is not None:
                points.append(np.asarray(entry["point"], dtype=float))
    return np.array(points), radius


def _metadata(body: _Body) -> dict[str, str]:
    out = {"object": body.name, "id": str(body.id), "frame": body.frame}
    if body.fixed:
        out["fixed"] = "true"
        return out
    ns = body.nullspace
    if ns is None:
        out["dof"] = "unknown (no solution)"
        return out
    out["dof"] = str(ns["dof"])
    for key in ("rotation", "translation", "manifold"):
        if ns.get(key):
            out[key] = f"{ns[key]['manifold']} ({ns[key]['dof']} DoF)"
    return out


def _label(body: _Body) -> str:
    if body.fixed:
        return f"{body.name} (fixed)"
    if body.nullspace is None:
        return body.name
    return f"{body.name} ({body.nullspace['dof']} DoF)"


class _Meshes:
    """Mesh files read once each, simplified to :data:`MAX_MESH_TRIANGLES`; failures noted."""

    def __init__(self) -> None:
        self.cache: dict[Path, tuple[np.ndarray, np.ndarray] | None] = {}
        self.warnings: list[str] = []

    def get(self, path: Path | None) -> tuple[np.ndarray, np.ndarray] | None:
        if path is None or not path.is_file():  # a missing mesh was reported by the loader
            return None
        if path not in self.cache:
            self.cache[path] = self._read(path)
        return self.cache[path]

    def _read(self, path: Path) -> tuple[np.ndarray, np.ndarray] | None:
        import trimesh

        try:
            mesh = trimesh.load(path, force="mesh")
            vertices = np.asarray(mesh.vertices, dtype=float)
            faces = np.asarray(mesh.faces, dtype=np.int64)
        except Exception as err:  # trimesh raises many kinds for unreadable files
            self.warnings.append(
                f"cannot read mesh '{path}': {err or type(err).__name__}; drawing the object's "
                "features instead"
            )
            return None
        if len(faces) == 0:
            self.warnings.append(f"mesh '{path}' has no triangles; drawing its features instead")
            return None
        if len(faces) > MAX_MESH_TRIANGLES:
            vertices, faces = cluster_vertices(vertices, faces, MAX_MESH_TRIANGLES)
        return vertices, faces


def nullspace_entities(
    nullspace: Mapping[str, Any],
    T_solved: np.ndarray,
    frame: str,
    colour: fg.Rgba,
    sizes: Sizes,
    meta: Mapping[str, str] | None = None,
) -> list[dict[str, Any]]:
    """Entities drawing one object's nullspace (result-file form) at its solved pose.

    Args:
        nullspace: the object's ``nullspace`` entry of the result file.
        T_solved: (4, 4) the object's solved pose.
        frame: the object's frame name; the anchor marker is drawn in it.
        colour: the object's colour.
        sizes: drawing sizes of the scene.
        meta: entity metadata.

    Returns:
        The free-motion shape (in ``world``) and the anchor marker.
    """
    meta = dict(meta or {})
    translation = nullspace.get("translation") or nullspace.get("manifold") or {}
    anchor = np.asarray(translation.get("anchor", (0.0, 0.0, 0.0)), dtype=float)
    anchor_world = _apply(T_solved, anchor)
    p = _Prims(sizes)
    draw = TRANSLATION_SHAPES.get(translation.get("manifold", ""))
    if draw is not None:
        draw(p, translation, anchor_world, colour)
    rotation = nullspace.get("rotation") or nullspace.get("manifold") or {}
    _draw_rotation(p, rotation, anchor_world, colour, T_solved[:3, 3])
    marker = _Prims(sizes)
    marker.ball(anchor, 1.3 * sizes.point, _lighter(colour))
    return [
        p.entity(f"{frame}/nullspace", WORLD, meta, locked=False),
        marker.entity(f"{frame}/anchor", frame, meta),
    ]


def build_scene(result: Mapping[str, Any], loaded: LoadedTask) -> Scene:
    """The messages of the MCAP scene of a result (module docstring).

    Args:
        result: The result dict (spec/task-format.md, "Result file"), solved or not.
        loaded: The task it came from (objects, initial poses, features, mesh files).

    Returns:
        The messages in log-time order, warnings and file metadata.
    """
    bodies = _bodies(result, loaded)
    points, radius = _scene_points(bodies)
    lo, hi = points.min(axis=0), points.max(axis=0)
    sizes = Sizes.for_scene(max(float(np.linalg.norm(hi - lo)), 2.0 * radius))
    meshes = _Meshes()

    objects, initial, nullspace = [], [], []
    for b in bodies:
        meta = _metadata(b)
        mesh = meshes.get(b.mesh_file)
        for topic_list, frame, suffix, alpha in (
            (objects, b.frame, "", 1.0),
            (initial, f"{b.frame}/initial", "/initial", INITIAL_ALPHA),
        ):
            if suffix and b.fixed:
                continue  # the fixed object does not move: no copy at its (same) initial pose
            colour = _with_alpha(b.colour, alpha)
            if mesh is not None:
                p = _Prims(sizes)
                p.mesh(mesh[0], mesh[1], colour)
                topic_list.append(p.entity(f"{b.frame}/mesh{suffix}", frame, meta))
            p = _Prims(sizes)
            for kind, feature in b.features:
                _draw_feature(p, kind, feature, colour)
            if suffix:
                p.label(np.zeros(3), f"{b.name} (initial)", colour)
                topic_list.append(p.entity(f"{b.frame}/initial", frame, meta))
            else:
                topic_list.append(p.entity(f"{b.frame}/features", frame, meta))
                labels = _Prims(sizes)
                labels.label(np.zeros(3), _label(b), colour)
                topic_list.append(labels.entity(f"{b.frame}/label", frame, meta))
        if b.nullspace is not None:
            nullspace += nullspace_entities(b.nullspace, b.T_solved, b.frame, b.colour, sizes, meta)

    status = _Prims(sizes)
    solved = result.get("status") == SOLVED
    words = f"{result.get('status')}"
    if result.get("nullspace") is not None:
        words += f": nullspace {result['nullspace']['dof']} DoF"
    if result.get("message"):
        words += f" - {result['message']}"
    top = 0.5 * (lo + hi) + np.array([0.0, 0.0, 0.5 * (hi - lo)[2] + 0.15 * sizes.scene])
    status.label(top, words, STATUS_COLOUR if solved else FAILURE_COLOUR)
    status_meta = {"status": str(result.get("status")), "task": str(result.get("task", ""))}
    if result.get("message"):
        status_meta["message"] = str(result["message"])

    messages = [
        SceneMessage(OBJECTS_TOPIC, fg.SCENE_UPDATE, 0, fg.scene_update(objects)),
        SceneMessage(INITIAL_TOPIC, fg.SCENE_UPDATE, 0, fg.scene_update(initial)),
        SceneMessage(NULLSPACE_TOPIC, fg.SCENE_UPDATE, 0, fg.scene_update(nullspace)),
        SceneMessage(
            STATUS_TOPIC,
            fg.SCENE_UPDATE,
            0,
            fg.scene_update([status.entity("status", WORLD, status_meta, locked=False)]),
        ),
    ]
    messages[:0] = _transforms(bodies)
    messages.sort(key=lambda m: m.log_time_ns)  # stable: /tf first at t = 0
    metadata = {
        "task": str(result.get("task", "")),
        "status": str(result.get("status")),
        "solver": str(result.get("solver", "")),
    }
    return Scene(tuple(messages), tuple(meshes.warnings), metadata)


def _transforms(bodies: Sequence[_Body]) -> list[SceneMessage]:
    """``/tf`` messages from the initial (t = 0) to the solved poses (t = 1 s)."""
    out = []
    for k in range(ANIMATION_STEPS + 1):
        s = k / ANIMATION_STEPS
        t_ns = round(s * SOLVE_DURATION_NS)
        transforms = []
        for b in bodies:
            T = b.T_solved if k == ANIMATION_STEPS else b.T_initial
            if 0 < k < ANIMATION_STEPS:
                T = _interpolate(b.T_initial, b.T_solved, s, _anchor(b))
            transforms.append(fg.frame_transform(WORLD, b.frame, T, t_ns))
            transforms.append(fg.frame_transform(WORLD, f"{b.frame}/initial", b.T_initial, t_ns))
        out.append(
            SceneMessage(TF_TOPIC, fg.FRAME_TRANSFORMS, t_ns, fg.frame_transforms(transforms))
        )
    return out


# --- mesh simplification ---------------------------------------------------------------------


def cluster_vertices(
    vertices: np.ndarray, faces: np.ndarray, max_faces: int
) -> tuple[np.ndarray, np.ndarray]:
    """Simplify a triangle mesh by vertex clustering until it has at most ``max_faces`` faces.

    The mesh's bounding box is cut into cubic cells; the vertices in one cell
    merge into their mean, and triangles that collapse are dropped, as are
    duplicates. The cells grow until the face count fits. Good enough for
    display; not a topology-preserving decimation.

    Args:
        vertices: (V, 3) positions.
        faces: (F, 3) vertex indices.
        max_faces: The largest face count accepted (>= 1).

    Returns:
        ``(vertices, faces)``: (V', 3) and (F', 3) with F' <= ``max_faces``.
    """
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces, dtype=np.int64)
    lo = v.min(axis=0)
    extent = float(np.ptp(v, axis=0).max()) or 1.0
    cells = max(1, int(math.sqrt(max_faces / 2.0)))
    while True:
        size = extent / cells
        keys = np.minimum(np.floor((v - lo) / size).astype(np.int64), cells)
        flat = (keys[:, 0] * (cells + 1) + keys[:, 1]) * (cells + 1) + keys[:, 2]
        _, cluster = np.unique(flat, return_inverse=True)
        g = cluster[f]
        g = g[(g[:, 0] != g[:, 1]) & (g[:, 1] != g[:, 2]) & (g[:, 0] != g[:, 2])]
        _, first = np.unique(np.sort(g, axis=1), axis=0, return_index=True)
        g = g[np.sort(first)]
        if len(g) <= max_faces or cells == 1:
            break
        cells = max(1, int(cells * 0.8))
    count = np.bincount(cluster).astype(float)
    centres = np.zeros((len(count), 3))
    np.add.at(centres, cluster, v)
    centres /= count[:, None]
    used, g = np.unique(g, return_inverse=True)
    return centres[used], g.reshape(-1, 3)


# --- writing ---------------------------------------------------------------------------------


def _dump(message: Mapping[str, Any]) -> bytes:
    return json.dumps(message, separators=(",", ":"), allow_nan=False).encode("utf-8")


def write_messages(
    messages: Iterable[SceneMessage],
    schemas: Mapping[str, Mapping[str, Any]],
    metadata: Mapping[str, str],
    stream: IO[bytes],
) -> None:
    """Write messages to ``stream`` as MCAP (zstd-compressed chunks, with a summary).

    Args:
        messages: In log-time order; each one's ``schema`` is a key of ``schemas``.
        schemas: Schema name -> JSON schema, all registered first, in this order.
        metadata: Written as the MCAP metadata record ``cstr``.
        stream: The binary stream to write.
    """
    from mcap.writer import Writer

    writer = Writer(stream)
    writer.start(profile="", library="cstr")
    schema_ids = {
        name: writer.register_schema(
            name=name, encoding="jsonschema", data=json.dumps(schema).encode("utf-8")
        )
        for name, schema in schemas.items()
    }
    channels: dict[str, int] = {}
    for m in messages:
        if m.topic not in channels:
            channels[m.topic] = writer.register_channel(
                topic=m.topic, message_encoding="json", schema_id=schema_ids[m.schema]
            )
        writer.add_message(
            channel_id=channels[m.topic],
            log_time=m.log_time_ns,
            data=_dump(m.message),
            publish_time=m.log_time_ns,
        )
    writer.add_metadata("cstr", dict(metadata))
    writer.finish()


_SCENE_SCHEMAS = {
    fg.SCENE_UPDATE: fg.SCENE_UPDATE_SCHEMA,
    fg.FRAME_TRANSFORMS: fg.FRAME_TRANSFORMS_SCHEMA,
}


def write_scene(path: Path, result: Mapping[str, Any], loaded: LoadedTask) -> tuple[str, ...]:
    """Write the Foxglove scene of ``result`` to ``path`` (MCAP), atomically.

    Args:
        path: The ``.mcap`` file to create or replace.
        result: The result dict, solved or not.
        loaded: The task the result came from.

    Returns:
        Warnings for the user (e.g. unreadable meshes).

    Raises:
        OSError: The file could not be written; ``path`` is left as it was.
    """
    from cstr.cli.writers import write_atomic

    scene = build_scene(result, loaded)
    if getattr(loaded, "scene", None) is not None and loaded.scene.robots:
        from cstr.cli.robot_mcap import solve_messages  # the robots at start and solution

        scene = scene._replace(messages=tuple(solve_messages(result, loaded)) + scene.messages)
    write_atomic(
        path, lambda stream: write_messages(scene.messages, _SCENE_SCHEMAS, scene.metadata, stream)
    )
    return scene.warnings
