"""Tools: named features in a tool frame, mounted on a robot flange (thesis Chapter 4).

A tool file ``robots/tools/<name>.json`` holds::

    {"name": "...", "description": "...",
     "T_flange_tool": 4x4,                       # the tool frame in the flange frame
     "parameters": {"<p>": {"default": x, "min": a, "max": b, "unit": "m", "description": ""}},
     "features": {"<f>": {"kind": "plane", "point": [...], "normal": [...], "description": ""}},
     "collision": [{"kind": "box", "size": [x, y, z], "position": [...]}, ...]}

Features use the task-file feature keys (spec/task-format.md, "Features"):
``point``, ``direction``, ``normal``, ``radius``, ``height``, ``transformation``.
Any number in ``features`` and ``collision`` may instead be a string, an
arithmetic expression (``+ - * /``, parentheses, numbers) of the tool's
parameters, e.g. ``"opening_width / 2"``: the file itself says how a parameter
moves a feature. Collision shapes are ``box`` (``size``: full edge lengths),
``cylinder`` (``radius``, ``length``, along its z axis) and ``sphere``
(``radius``), centred at ``position`` or placed by ``transformation``.
"""

from __future__ import annotations

import ast
import functools
import json
import math
import operator
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, NamedTuple

import numpy as np

from cstr.robots import TOOLS_DIR
from cstr.solver.catalogue import DIRECTED_KEY, FEATURE_KEYS
from cstr.solver.errors import InputError, UnknownFeature, UnknownTool
from cstr.solver.geometry.features import Feature, feature

__all__ = [
    "SHAPE_DIMS",
    "Tool",
    "ToolParameter",
    "ToolShape",
    "load_tool",
    "tool_names",
    "tool_parameters",
]

SHAPE_DIMS: Mapping[str, tuple[str, ...]] = MappingProxyType(
    {"box": ("size",), "cylinder": ("radius", "length"), "sphere": ("radius",)}
)
"""Collision shape kind -> the keys of its dimensions, in the order of ``ToolShape.dims``."""


class ToolParameter(NamedTuple):
    """A tool parameter: its default, allowed range, unit and meaning."""

    name: str
    default: float
    min: float
    max: float
    unit: str
    description: str


class ToolShape(NamedTuple):
    """One collision primitive of a tool.

    Attributes:
        kind: ``box``, ``cylinder`` or ``sphere``.
        dims: ``(x, y, z)`` full edge lengths of a box, ``(radius, length)`` of
            a cylinder along its z axis, ``(radius,)`` of a sphere (m).
        T_tool_shape: (4, 4) pose of the shape's centre in the tool frame.
    """

    kind: str
    dims: tuple[float, ...]
    T_tool_shape: np.ndarray


@dataclass(frozen=True, eq=False)
class Tool:
    """A tool with its parameters applied.

    Attributes:
        name: Tool name (the file's stem).
        T_flange_tool: (4, 4) pose of the tool frame in the flange frame.
        features: Feature name -> :class:`Feature` in the tool frame.
        parameters: Parameter name -> value used (defaults filled in).
        collision_shapes: Primitives in the tool frame, for collision checks.
        description: One line for listings.
        feature_descriptions: Feature name -> what it is.
    """

    name: str
    T_flange_tool: np.ndarray
    features: Mapping[str, Feature]
    parameters: Mapping[str, float]
    collision_shapes: tuple[ToolShape, ...] = ()
    description: str = ""
    feature_descriptions: Mapping[str, str] = field(default_factory=dict)

    def feature(self, name: str) -> Feature:
        """The feature called ``name``, in the tool frame.

        Raises:
            UnknownFeature: the tool has no such feature (the message lists them).
        """
        if name not in self.features:
            raise UnknownFeature(name, tuple(self.features), where=f"tool {self.name}")
        return self.features[name]

    def flange_feature(self, name: str) -> Feature:
        """The feature called ``name``, in the flange frame (``T_flange_tool`` applied)."""
        return self.feature(name).transformed(self.T_flange_tool)


def tool_names() -> tuple[str, ...]:
    """Names of the tools in ``robots/tools/``, sorted."""
    return tuple(sorted(p.stem for p in TOOLS_DIR.glob("*.json")))


@functools.cache
def _tool_file(name: str) -> Mapping[str, Any]:
    names = tool_names()
    if name not in names:
        raise UnknownTool(name, names)
    path = TOOLS_DIR / f"{name}.json"
    return json.loads(path.read_text())


def tool_parameters(name: str) -> dict[str, ToolParameter]:
    """The parameters tool ``name`` takes, with defaults and ranges.

    Raises:
        UnknownTool: no tool file of that name.
    """
    raw = _tool_file(name).get("parameters", {})
    return {
        key: ToolParameter(
            key,
            float(p["default"]),
            float(p.get("min", -math.inf)),
            float(p.get("max", math.inf)),
            p.get("unit", ""),
            p.get("description", ""),
        )
        for key, p in raw.items()
    }


_BINARY: Mapping[type, Callable[[float, float], float]] = MappingProxyType(
    {
        ast.Add: operator.add,
        ast.Sub: operator.sub,
        ast.Mult: operator.mul,
        ast.Div: operator.truediv,
    }
)


class _Evaluator:
    """Evaluates the numbers of a tool file: plain numbers or parameter expressions."""

    def __init__(self, tool: str, values: Mapping[str, float]) -> None:
        self.tool = tool
        self.values = values

    def _fail(self, where: str, message: str) -> InputError:
        return InputError(f"tool {self.tool}: {where}: {message}")

    def _node(self, node: ast.AST, where: str) -> float:
        if isinstance(node, ast.Constant) and isinstance(node.value, int | float):
            return float(node.value)
        if isinstance(node, ast.Name):
            if node.id not in self.values:
                raise self._fail(
                    where,
                    f"unknown parameter '{node.id}' (parameters: {', '.join(self.values)})",
                )
            return self.values[node.id]
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub | ast.UAdd):
            x = self._node(node.operand, where)
            return -x if isinstance(node.op, ast.USub) else x
        if isinstance(node, ast.BinOp) and type(node.op) in _BINARY:
            return _BINARY[type(node.op)](
                self._node(node.left, where), self._node(node.right, where)
            )
        raise self._fail(where, "only numbers, parameters, + - * / and parentheses are allowed")

    def number(self, value: Any, where: str) -> float:
        if isinstance(value, bool):
            raise self._fail(where, "expected a number or an expression")
        if isinstance(value, int | float):
            return float(value)
        if isinstance(value, str):
            try:
                tree = ast.parse(value, mode="eval")
            except SyntaxError as err:
                raise self._fail(where, f"cannot read expression {value!r}") from err
            return self._node(tree.body, where)
        raise self._fail(where, f"expected a number or an expression, got {value!r}")

    def vector(self, value: Any, n: int, where: str) -> np.ndarray:
        if not isinstance(value, list) or len(value) != n:
            raise self._fail(where, f"expected {n} numbers")
        return np.array([self.number(v, f"{where}[{i}]") for i, v in enumerate(value)])

    def pose(self, value: Any, where: str) -> np.ndarray:
        if not isinstance(value, list) or len(value) != 4:
            raise self._fail(where, "expected a 4x4 matrix")
        T = np.array([self.vector(row, 4, f"{where}[{i}]") for i, row in enumerate(value)])
        R = T[:3, :3]
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or not np.allclose(T[3], [0, 0, 0, 1]):
            raise self._fail(where, "not a rigid transformation")
        return T


def _parameter_values(name: str, given: Mapping[str, float] | None) -> dict[str, float]:
    specs = tool_parameters(name)
    values = {key: p.default for key, p in specs.items()}
    for key, value in (given or {}).items():
        if key not in specs:
            valid = ", ".join(specs) if specs else "none"
            raise InputError(f"tool {name}: unknown parameter '{key}' (parameters: {valid})")
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
        ):
            raise InputError(f"tool {name}: parameter '{key}' must be a finite number")
        p = specs[key]
        if not p.min <= value <= p.max:
            raise InputError(
                f"tool {name}: parameter '{key}' = {value:g} is outside [{p.min:g}, {p.max:g}] "
                f"{p.unit}".rstrip()
            )
        values[key] = float(value)
    return values


def _feature(ev: _Evaluator, fname: str, raw: Mapping[str, Any]) -> Feature:
    where = f"features.{fname}"
    kind = raw.get("kind")
    if kind not in FEATURE_KEYS:
        raise ev._fail(where, f"kind must be one of {', '.join(FEATURE_KEYS)}")
    keys = FEATURE_KEYS[kind]
    given = set(raw) - {"kind", "description"}
    missing = keys.required - given
    extra = given - keys.required - keys.optional
    if missing or extra:
        raise ev._fail(where, f"a {kind} takes {', '.join(sorted(keys.required | keys.optional))}")
    if kind == "frame":
        return feature("frame", transformation=ev.pose(raw["transformation"], where))
    directed = DIRECTED_KEY[kind]
    axis = None if directed is None else ev.vector(raw[directed], 3, f"{where}.{directed}")
    if axis is not None and not np.linalg.norm(axis) > 0:
        raise ev._fail(f"{where}.{directed}", "a zero vector is not a direction")
    return feature(
        kind,
        point=ev.vector(raw["point"], 3, f"{where}.point"),
        axis=axis,
        radius=None if "radius" not in raw else ev.number(raw["radius"], f"{where}.radius"),
        height=None if "height" not in raw else ev.number(raw["height"], f"{where}.height"),
    )


def _shape(ev: _Evaluator, index: int, raw: Mapping[str, Any]) -> ToolShape:
    where = f"collision[{index}]"
    kind = raw.get("kind")
    if kind not in SHAPE_DIMS:
        raise ev._fail(where, f"kind must be one of {', '.join(SHAPE_DIMS)}")
    if kind == "box":
        dims = tuple(float(x) for x in ev.vector(raw.get("size"), 3, f"{where}.size"))
    else:
        dims = tuple(ev.number(raw.get(key), f"{where}.{key}") for key in SHAPE_DIMS[kind])
    if not all(d > 0 for d in dims):
        raise ev._fail(where, "dimensions must be positive")
    if "transformation" in raw:
        T = ev.pose(raw["transformation"], f"{where}.transformation")
    else:
        T = np.eye(4)
        T[:3, 3] = ev.vector(raw.get("position", [0, 0, 0]), 3, f"{where}.position")
    T.flags.writeable = False
    return ToolShape(kind, dims, T)


def load_tool(name: str, parameters: Mapping[str, float] | None = None) -> Tool:
    """Load tool ``name`` with ``parameters`` (defaults for the ones not given).

    Args:
        name: A name of :func:`tool_names`.
        parameters: Parameter name -> value (units as :func:`tool_parameters` gives).

    Returns:
        The tool, its features and collision shapes evaluated for these parameters.

    Raises:
        UnknownTool: no tool file of that name (the message lists them).
        InputError: an unknown parameter name, or a value that is not a number
            or is outside the parameter's range.
    """
    raw = _tool_file(name)
    values = _parameter_values(name, parameters)
    ev = _Evaluator(name, values)
    T_flange_tool = ev.pose(raw.get("T_flange_tool", np.eye(4).tolist()), "T_flange_tool")
    T_flange_tool.flags.writeable = False
    features = {key: _feature(ev, key, f) for key, f in raw["features"].items()}
    return Tool(
        name=name,
        T_flange_tool=T_flange_tool,
        features=MappingProxyType(features),
        parameters=MappingProxyType(values),
        collision_shapes=tuple(_shape(ev, i, s) for i, s in enumerate(raw.get("collision", []))),
        description=raw.get("description", ""),
        feature_descriptions=MappingProxyType(
            {key: f.get("description", "") for key, f in raw["features"].items()}
        ),
    )
