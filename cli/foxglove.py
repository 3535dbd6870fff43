"""Foxglove message schemas (JSON Schema) and builders of JSON-encoded Foxglove messages.

Foxglove publishes its message types as JSON Schemas (the ``foxglove/schemas``
repository, ``schemas/jsonschema``); an MCAP file that registers a schema
named ``foxglove.SceneUpdate`` or ``foxglove.FrameTransforms`` with encoding
``jsonschema`` and carries JSON messages on those channels is drawn by
Foxglove's 3D panel. The two schemas below are written out by us with the
published field names, types, titles and enumerations (no ``required`` lists
and no ``additionalProperties``, as published).

The builders return plain dicts with *every* field of the message filled in
(empty lists included), so a reader never has to supply defaults.
Conventions: positions in metres, colours ``(r, g, b, a)`` in [0, 1],
quaternions ``(x, y, z, w)``, times as ``{"sec", "nsec"}``.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from cstr.solver.geometry.rotations import matrix_to_quaternion

__all__ = [
    "SCENE_UPDATE",
    "FRAME_TRANSFORMS",
    "SCENE_UPDATE_SCHEMA",
    "FRAME_TRANSFORMS_SCHEMA",
    "LINE_STRIP",
    "LINE_LOOP",
    "LINE_LIST",
    "Rgba",
    "time",
    "vector3",
    "quaternion",
    "pose",
    "color",
    "arrow",
    "cube",
    "sphere",
    "cylinder",
    "line",
    "triangles",
    "text",
    "entity",
    "scene_update",
    "frame_transform",
    "frame_transforms",
]

SCENE_UPDATE = "foxglove.SceneUpdate"
"""Schema name of a batch of scene entities to add or replace."""
FRAME_TRANSFORMS = "foxglove.FrameTransforms"
"""Schema name of a batch of transforms between named frames."""

LINE_STRIP, LINE_LOOP, LINE_LIST = 0, 1, 2
"""``foxglove.LineType``: connected points, a closed polygon, separate segments (0-1, 2-3...)."""

Rgba = tuple[float, float, float, float]
"""A colour: red, green, blue and opacity, each in [0, 1]."""


# --- JSON Schemas ---------------------------------------------------------------------------


def _obj(title: str, properties: Mapping[str, Any], description: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {"title": title}
    if description:
        out["description"] = description
    out["type"] = "object"
    out["properties"] = dict(properties)
    return out


def _array(items: Mapping[str, Any]) -> dict[str, Any]:
    return {"type": "array", "items": dict(items)}


def _enum(title: str, names: Sequence[str]) -> dict[str, Any]:
    return {"title": title, "oneOf": [{"title": n, "const": i} for i, n in enumerate(names)]}


_NUMBER = {"type": "number"}
_STRING = {"type": "string"}
_BOOL = {"type": "boolean"}
_TIME = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
    },
}
_DURATION = {
    "type": "object",
    "title": "duration",
    "properties": {
        "sec": {"type": "integer"},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
    },
}
_VECTOR3 = _obj("foxglove.Vector3", {"x": _NUMBER, "y": _NUMBER, "z": _NUMBER})
_POINT3 = _obj("foxglove.Point3", {"x": _NUMBER, "y": _NUMBER, "z": _NUMBER})
_QUATERNION = _obj("foxglove.Quaternion", {"x": _NUMBER, "y": _NUMBER, "z": _NUMBER, "w": _NUMBER})
_POSE = _obj("foxglove.Pose", {"position": _VECTOR3, "orientation": _QUATERNION})
_COLOR = _obj("foxglove.Color", {"r": _NUMBER, "g": _NUMBER, "b": _NUMBER, "a": _NUMBER})
_KEY_VALUE = _obj("foxglove.KeyValuePair", {"key": _STRING, "value": _STRING})
_INDICES = _array({"type": "integer", "minimum": 0})

_ARROW = _obj(
    "foxglove.ArrowPrimitive",
    {
        "pose": _POSE,
        "shaft_length": _NUMBER,
        "shaft_diameter": _NUMBER,
        "head_length": _NUMBER,
        "head_diameter": _NUMBER,
        "color": _COLOR,
    },
)
_CUBE = _obj("foxglove.CubePrimitive", {"pose": _POSE, "size": _VECTOR3, "color": _COLOR})
_SPHERE = _obj("foxglove.SpherePrimitive", {"pose": _POSE, "size": _VECTOR3, "color": _COLOR})
_CYLINDER = _obj(
    "foxglove.CylinderPrimitive",
    {
        "pose": _POSE,
        "size": _VECTOR3,
        "bottom_scale": _NUMBER,
        "top_scale": _NUMBER,
        "color": _COLOR,
    },
)
_LINE = _obj(
    "foxglove.LinePrimitive",
    {
        "type": _enum("foxglove.LineType", ["LINE_STRIP", "LINE_LOOP", "LINE_LIST"]),
        "pose": _POSE,
        "thickness": _NUMBER,
        "scale_invariant": _BOOL,
        "points": _array(_POINT3),
        "color": _COLOR,
        "colors": _array(_COLOR),
        "indices": _INDICES,
    },
)
_TRIANGLES = _obj(
    "foxglove.TriangleListPrimitive",
    {
        "pose": _POSE,
        "points": _array(_POINT3),
        "color": _COLOR,
        "colors": _array(_COLOR),
        "indices": _INDICES,
    },
)
_TEXT = _obj(
    "foxglove.TextPrimitive",
    {
        "pose": _POSE,
        "billboard": _BOOL,
        "font_size": _NUMBER,
        "scale_invariant": _BOOL,
        "color": _COLOR,
        "text": _STRING,
    },
)
_MODEL = _obj(
    "foxglove.ModelPrimitive",
    {
        "pose": _POSE,
        "scale": _VECTOR3,
        "color": _COLOR,
        "override_color": _BOOL,
        "url": _STRING,
        "media_type": _STRING,
        "data": {"type": "string", "contentEncoding": "base64"},
    },
)
_ENTITY = _obj(
    "foxglove.SceneEntity",
    {
        "timestamp": _TIME,
        "frame_id": _STRING,
        "id": _STRING,
        "lifetime": _DURATION,
        "frame_locked": _BOOL,
        "metadata": _array(_KEY_VALUE),
        "arrows": _array(_ARROW),
        "cubes": _array(_CUBE),
        "spheres": _array(_SPHERE),
        "cylinders": _array(_CYLINDER),
        "lines": _array(_LINE),
        "triangles": _array(_TRIANGLES),
        "texts": _array(_TEXT),
        "models": _array(_MODEL),
    },
)
_DELETION = _obj(
    "foxglove.SceneEntityDeletion",
    {
        "timestamp": _TIME,
        "type": _enum("foxglove.SceneEntityDeletionType", ["MATCHING_ID", "ALL"]),
        "id": _STRING,
    },
)

SCENE_UPDATE_SCHEMA: dict[str, Any] = _obj(
    SCENE_UPDATE,
    {"deletions": _array(_DELETION), "entities": _array(_ENTITY)},
    "Scene entities to delete, and scene entities to add or replace (matched by id).",
)
"""JSON Schema of ``foxglove.SceneUpdate``."""

FRAME_TRANSFORMS_SCHEMA: dict[str, Any] = _obj(
    FRAME_TRANSFORMS,
    {
        "transforms": _array(
            _obj(
                "foxglove.FrameTransform",
                {
                    "timestamp": _TIME,
                    "parent_frame_id": _STRING,
                    "child_frame_id": _STRING,
                    "translation": _VECTOR3,
                    "rotation": _QUATERNION,
                },
            )
        )
    },
    "Poses of child frames in their parent frames.",
)
"""JSON Schema of ``foxglove.FrameTransforms``."""


# --- message builders -----------------------------------------------------------------------


def time(ns: int) -> dict[str, int]:
    """A Foxglove time (or duration) from integer nanoseconds (>= 0)."""
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def vector3(v: Iterable[float]) -> dict[str, float]:
    """``{"x", "y", "z"}`` of a 3-vector (also a ``foxglove.Point3``)."""
    x, y, z = (float(c) for c in v)
    return {"x": x, "y": y, "z": z}


def quaternion(R: np.ndarray) -> dict[str, float]:
    """``{"x", "y", "z", "w"}`` of a (3, 3) rotation matrix (w >= 0)."""
    x, y, z, w = matrix_to_quaternion(np.asarray(R, dtype=float)).tolist()
    return {"x": x, "y": y, "z": z, "w": w}


def pose(position: Iterable[float] = (0.0, 0.0, 0.0), R: np.ndarray | None = None) -> dict:
    """A ``foxglove.Pose``: position (3,) in metres and orientation from a (3, 3) rotation."""
    orientation = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0} if R is None else quaternion(R)
    return {"position": vector3(position), "orientation": orientation}


def color(rgba: Rgba) -> dict[str, float]:
    """A ``foxglove.Color`` from ``(r, g, b, a)``."""
    r, g, b, a = (float(c) for c in rgba)
    return {"r": r, "g": g, "b": b, "a": a}


def arrow(
    tail: Iterable[float],
    R: np.ndarray,
    length: float,
    diameter: float,
    rgba: Rgba,
) -> dict[str, Any]:
    """An arrow from ``tail`` along the x axis of ``R`` (3, 3); the head is 1/4 of ``length``."""
    head = 0.25 * length
    return {
        "pose": pose(tail, R),
        "shaft_length": float(length - head),
        "shaft_diameter": float(diameter),
        "head_length": float(head),
        "head_diameter": float(2.5 * diameter),
        "color": color(rgba),
    }


def cube(centre: Iterable[float], R: np.ndarray, size: Iterable[float], rgba: Rgba) -> dict:
    """A box centred on ``centre`` with edge lengths ``size`` (3,) along the axes of ``R``."""
    return {"pose": pose(centre, R), "size": vector3(size), "color": color(rgba)}


def sphere(centre: Iterable[float], diameter: float, rgba: Rgba) -> dict[str, Any]:
    """A sphere of ``diameter`` centred on ``centre``."""
    d = float(diameter)
    return {"pose": pose(centre), "size": vector3((d, d, d)), "color": color(rgba)}


def cylinder(
    centre: Iterable[float], R: np.ndarray, radius: float, height: float, rgba: Rgba
) -> dict[str, Any]:
    """A cylinder centred on ``centre`` whose axis is the z axis of ``R`` (3, 3)."""
    d = 2.0 * float(radius)
    return {
        "pose": pose(centre, R),
        "size": vector3((d, d, height)),
        "bottom_scale": 1.0,
        "top_scale": 1.0,
        "color": color(rgba),
    }


def line(points: np.ndarray, rgba: Rgba, thickness: float, kind: int = LINE_STRIP) -> dict:
    """Lines through ``points`` (N, 3) in the entity's frame; ``kind`` is a LineType."""
    return {
        "type": int(kind),
        "pose": pose(),
        "thickness": float(thickness),
        "scale_invariant": False,
        "points": [vector3(p) for p in np.asarray(points, dtype=float)],
        "color": color(rgba),
        "colors": [],
        "indices": [],
    }


def triangles(
    vertices: np.ndarray, faces: np.ndarray | None, rgba: Rgba, decimals: int | None = None
) -> dict[str, Any]:
    """A triangle list: ``vertices`` (V, 3) and ``faces`` (F, 3) indices, or None for triples.

    ``decimals`` rounds the coordinates (shorter JSON for meshes).
    """
    v = np.asarray(vertices, dtype=float)
    if decimals is not None:
        v = np.round(v, decimals) + 0.0  # + 0.0 turns -0.0 into 0.0
    points = [{"x": x, "y": y, "z": z} for x, y, z in v.tolist()]
    indices = [] if faces is None else np.asarray(faces, dtype=np.int64).ravel().tolist()
    return {
        "pose": pose(),
        "points": points,
        "color": color(rgba),
        "colors": [],
        "indices": indices,
    }


def text(position: Iterable[float], label: str, rgba: Rgba, font_px: float = 14.0) -> dict:
    """A label that always faces the camera, ``font_px`` screen pixels high."""
    return {
        "pose": pose(position),
        "billboard": True,
        "font_size": float(font_px),
        "scale_invariant": True,
        "color": color(rgba),
        "text": label,
    }


_PRIMITIVE_KINDS = ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts")


def entity(
    entity_id: str,
    frame_id: str,
    *,
    timestamp_ns: int = 0,
    metadata: Mapping[str, str] | None = None,
    frame_locked: bool = True,
    **primitives: Sequence[Mapping[str, Any]],
) -> dict[str, Any]:
    """A ``foxglove.SceneEntity`` that stays until replaced (zero lifetime).

    Args:
        entity_id: Identifier; a later entity with the same id on the topic replaces it.
        frame_id: The frame its primitives are given in.
        timestamp_ns: Its time.
        metadata: Key-value pairs shown by Foxglove when the entity is selected.
        frame_locked: Follow ``frame_id`` when that frame moves.
        **primitives: Lists of primitives by kind (``arrows=[...]``, ``lines=[...]``...).
    """
    unknown = set(primitives) - set(_PRIMITIVE_KINDS)
    if unknown:
        raise TypeError(f"unknown primitive kinds {sorted(unknown)}")
    out: dict[str, Any] = {
        "timestamp": time(timestamp_ns),
        "frame_id": frame_id,
        "id": entity_id,
        "lifetime": time(0),
        "frame_locked": frame_locked,
        "metadata": [{"key": k, "value": str(v)} for k, v in (metadata or {}).items()],
    }
    for kind in _PRIMITIVE_KINDS:
        out[kind] = [dict(p) for p in primitives.get(kind, ())]
    out["models"] = []
    return out


def scene_update(entities: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """A ``foxglove.SceneUpdate`` adding (or replacing) ``entities``."""
    return {"deletions": [], "entities": [dict(e) for e in entities]}


def frame_transform(parent: str, child: str, T_parent_child: np.ndarray, timestamp_ns: int) -> dict:
    """A ``foxglove.FrameTransform``: the pose (4, 4) of frame ``child`` in frame ``parent``."""
    T = np.asarray(T_parent_child, dtype=float)
    return {
        "timestamp": time(timestamp_ns),
        "parent_frame_id": parent,
        "child_frame_id": child,
        "translation": vector3(T[:3, 3]),
        "rotation": quaternion(T[:3, :3]),
    }


def frame_transforms(transforms: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """A ``foxglove.FrameTransforms`` message."""
    return {"transforms": [dict(t) for t in transforms]}
