"""The catalogue of features and constraint types: pure data, no heavy imports.

This is the single place that says which feature keys exist, which
``"<fixed>_<constrained>"`` geometry pairs exist, and which constraint types
each pair accepts (thesis Tables 2.2, 3.1 and 3.3; spec/task-format.md).
The schemas validate task files against it and the solvers dispatch on it.
"""

from __future__ import annotations

from collections.abc import Mapping
from enum import StrEnum
from types import MappingProxyType
from typing import NamedTuple

__all__ = [
    "Bounds",
    "FEATURE_KEYS",
    "FeatureKeys",
    "CONSTRAINT_TYPES",
    "DIRECTED_KEY",
    "SIGNED_DISTANCE",
    "constraint_types_for",
    "split_geometries",
]


class Bounds(StrEnum):
    """What numeric bounds a constraint type takes."""

    NONE = "none"  # no value/min/max allowed
    VALUE_OR_RANGE = "value-or-range"  # `value`, or `min` and/or `max`
    TRANSFORM = "transform"  # a `transformation` (4x4) on the constraint


class FeatureKeys(NamedTuple):
    """Keys a feature of one kind must and may carry (besides ``poseIndex``)."""

    required: frozenset[str]
    optional: frozenset[str]


def _keys(required: set[str], optional: set[str] = frozenset()) -> FeatureKeys:
    return FeatureKeys(frozenset(required), frozenset(optional))


FEATURE_KEYS: Mapping[str, FeatureKeys] = MappingProxyType(
    {
        "point": _keys({"point"}),
        "line": _keys({"point", "direction"}),
        "plane": _keys({"point", "normal"}),
        "circle": _keys({"point", "normal", "radius"}),
        "cylinder": _keys({"point", "direction", "radius"}, {"height"}),
        "sphere": _keys({"point", "radius"}),
        "frame": _keys({"transformation"}),
    }
)
"""Feature kind -> its keys (spec/task-format.md, "Features")."""

DIRECTED_KEY: Mapping[str, str | None] = MappingProxyType(
    {
        "point": None,
        "line": "direction",
        "plane": "normal",
        "circle": "normal",
        "cylinder": "direction",
        "sphere": None,
        "frame": None,
    }
)
"""Feature kind -> the key holding its direction vector, if it has one."""

_V = Bounds.VALUE_OR_RANGE
_N = Bounds.NONE

CONSTRAINT_TYPES: Mapping[str, Mapping[str, Bounds]] = MappingProxyType(
    {
        pair: MappingProxyType(types)
        for pair, types in {
            "point_point": {"coincident": _N, "distance": _V},
            "line_point": {"coincident": _N, "distance": _V},
            "plane_point": {"coincident": _N, "distance": _V},
            "sphere_point": {"coincident": _N},
            "cylinder_point": {"coincident": _N},
            "circle_point": {"coincident": _N},
            "line_line": {
                "coincident": _N,
                "parallel": _N,
                "perpendicular": _N,
                "distance": _V,
                "angle": _V,
            },
            "plane_plane": {
                "coincident": _N,
                "parallel": _N,
                "perpendicular": _N,
                "distance": _V,
                "angle": _V,
            },
            "plane_line": {
                "coincident": _N,
                "parallel": _N,
                "perpendicular": _N,
                "distance": _V,
                "angle": _V,
            },
            "cylinder_cylinder": {
                "concentric": _N,
                "parallel": _N,
                "perpendicular": _N,
                "distance": _V,
                "angle": _V,
            },
            "circle_circle": {"concentric": _N, "coincident": _N},
            "cylinder_line": {"concentric": _N, "tangent": _N},
            "line_cylinder": {"concentric": _N},
            "circle_line": {"concentric": _N, "tangent": _N},
            "frame_frame": {"transform": Bounds.TRANSFORM},
        }.items()
    }
)
"""Geometry pair -> {constraint type -> bounds it takes} (thesis Tables 2.2, 3.3)."""


SIGNED_DISTANCE: frozenset[str] = frozenset({"plane_point", "plane_plane", "plane_line"})
"""Pairs whose ``distance`` is signed along the fixed plane's normal (thesis Table 3.3);
every other distance is Euclidean and must not be negative."""


def split_geometries(geometries: str) -> tuple[str, str] | None:
    """Split ``"plane_line"`` into ``("plane", "line")``; None if malformed."""
    parts = geometries.split("_")
    if len(parts) != 2 or any(p not in FEATURE_KEYS for p in parts):
        return None
    return parts[0], parts[1]


def constraint_types_for(geometries: str) -> Mapping[str, Bounds]:
    """Constraint types a geometry pair accepts (empty if the pair is unknown)."""
    return CONSTRAINT_TYPES.get(geometries, MappingProxyType({}))
