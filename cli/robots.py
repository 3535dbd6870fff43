"""``cstr robots``: list the shipped robots and tools, or show one in detail."""

from __future__ import annotations

import json
import math
from typing import Any

import click

__all__ = ["robot_dict", "robots", "tool_dict"]


def _num(x: float, digits: int = 4) -> str:
    return "0" if abs(x) < 1e-9 else f"{x:.{digits}g}"


def _unit(kind: str) -> tuple[str, float]:
    """Display unit of a joint kind and the factor from SI (rad or m)."""
    return ("deg", 180 / math.pi) if kind == "revolute" else ("m", 1.0)


def _range(lower: float, upper: float, kind: str, digits: int = 4) -> str:
    unit, k = _unit(kind)
    sign = "°" if unit == "deg" else " m"
    if abs(lower + upper) < 1e-9:
        return f"±{_num(upper * k, digits)}{sign}"
    return f"[{_num(lower * k, digits)}, {_num(upper * k, digits)}]{sign}"


def _speed(velocity: float, kind: str, digits: int = 4) -> str:
    unit, k = _unit(kind)
    return f"{_num(velocity * k, digits)}{'°/s' if unit == 'deg' else ' m/s'}"


def robot_dict(name: str, frames: bool = False) -> dict[str, Any]:
    """A robot's listing as JSON-ready data (SI units: rad, m, rad/s, m/s).

    Args:
        name: A shipped robot's name.
        frames: Include the names of every frame of the model.
    """
    from cstr.solver.robot.model import describe_robot

    info = describe_robot(name)
    out: dict[str, Any] = {
        "name": name,
        "description": info.spec.description,
        "dof": info.dof,
        "flanges": list(info.spec.flanges),
        "joints": [
            {
                "name": joint,
                "type": kind,
                "lower": float(info.lower[i]),
                "upper": float(info.upper[i]),
                "velocity": float(info.velocity[i]),
            }
            for i, (joint, kind) in enumerate(zip(info.joint_names, info.joint_kinds, strict=True))
        ],
        "home": list(info.spec.home),
        "urdf": str(info.spec.urdf),
        "srdf": None if info.spec.srdf is None else str(info.spec.srdf),
    }
    if frames:
        out["frames"] = list(info.frames)
    return out


def _feature_dict(f: Any) -> dict[str, Any]:
    """A tool feature in the task-file feature syntax (spec/task-format.md, "Features")."""
    from cstr.solver.catalogue import DIRECTED_KEY

    if f.kind == "frame":
        return {"kind": "frame", "transformation": f.pose.tolist()}
    out: dict[str, Any] = {"kind": f.kind, "point": f.point.tolist()}
    key = DIRECTED_KEY[f.kind]
    if key is not None:
        out[key] = f.axis.tolist()
    if f.radius is not None:
        out["radius"] = f.radius
    if f.height is not None:
        out["height"] = f.height
    return out


def tool_dict(name: str) -> dict[str, Any]:
    """A tool's listing (its default parameters applied) as JSON-ready data."""
    from cstr.solver.robot.tool import load_tool, tool_parameters

    tool = load_tool(name)
    return {
        "name": name,
        "description": tool.description,
        "T_flange_tool": tool.T_flange_tool.tolist(),
        "parameters": {
            p.name: {
                "default": p.default,
                "min": p.min,
                "max": p.max,
                "unit": p.unit,
                "description": p.description,
            }
            for p in tool_parameters(name).values()
        },
        "features": {
            key: {**_feature_dict(f), "description": tool.feature_descriptions.get(key, "")}
            for key, f in tool.features.items()
        },
        "collision": [
            {"kind": s.kind, "dims": list(s.dims), "transformation": s.T_tool_shape.tolist()}
            for s in tool.collision_shapes
        ],
    }


def _console() -> Any:
    from rich.console import Console

    return Console(highlight=False, markup=False)


def _table(title: str | None = None) -> Any:
    from rich import box
    from rich.table import Table

    return Table(title=title, box=box.SIMPLE_HEAD, pad_edge=False, title_justify="left")


def _print_robots(data: list[dict[str, Any]]) -> None:
    table = _table()
    for column in ("robot", "DoF", "flanges", "joint limits", "velocity limits"):
        table.add_column(column)
    for robot in data:
        joints = robot["joints"]
        table.add_row(
            robot["name"],
            str(robot["dof"]),
            ", ".join(robot["flanges"]),
            ", ".join(_range(j["lower"], j["upper"], j["type"], 3) for j in joints),
            ", ".join(_speed(j["velocity"], j["type"], 3) for j in joints),
        )
    console = _console()
    console.print(table)
    for robot in data:
        console.print(f"{robot['name']}: {robot['description']}")


def _print_robot(robot: dict[str, Any]) -> None:
    console = _console()
    console.print(f"{robot['name']}: {robot['description']}")
    console.print(f"DoF: {robot['dof']}  flanges: {', '.join(robot['flanges'])}")
    table = _table("joints")
    for column in ("#", "joint", "type", "limits", "velocity", "home"):
        table.add_column(column)
    for i, j in enumerate(robot["joints"]):
        unit, k = _unit(j["type"])
        table.add_row(
            str(i),
            j["name"],
            j["type"],
            _range(j["lower"], j["upper"], j["type"]),
            _speed(j["velocity"], j["type"]),
            f"{_num(robot['home'][i] * k)}{'°' if unit == 'deg' else ' m'}",
        )
    console.print(table)
    console.print(f"URDF: {robot['urdf']}")
    console.print(f"SRDF: {robot['srdf']}")
    console.print("frames: " + ", ".join(robot["frames"]))


def _vec(v: list[float]) -> str:
    return "[" + ", ".join(_num(x) for x in v) + "]"


def _describe_feature(f: dict[str, Any]) -> str:
    if f["kind"] == "frame":
        return "origin " + _vec([row[3] for row in f["transformation"][:3]])
    parts = [_vec(f["point"])]
    for key in ("direction", "normal"):
        if key in f:
            parts.append(f"{key} {_vec(f[key])}")
    if "radius" in f:
        parts.append(f"radius {_num(f['radius'])}")
    return ", ".join(parts)


def _print_tools(data: list[dict[str, Any]]) -> None:
    console = _console()
    for tool in data:
        console.print(f"{tool['name']}: {tool['description']}")
        params = tool["parameters"]
        if params:
            text = ", ".join(
                f"{key} = {_num(p['default'])} {p['unit']} [{_num(p['min'])}, {_num(p['max'])}]"
                for key, p in params.items()
            )
            console.print(f"  parameters: {text}")
        else:
            console.print("  parameters: none")
        table = _table()
        for column in ("feature", "kind", "in the tool frame (m)", "what it is"):
            table.add_column(column)
        for key, f in tool["features"].items():
            table.add_row(key, f["kind"], _describe_feature(f), f["description"])
        console.print(table)


@click.command()
@click.argument("name", required=False)
@click.option("--tools", "show_tools", is_flag=True, help="List the tools instead of the robots.")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def robots(name: str | None, show_tools: bool, as_json: bool) -> None:
    """List the robots (DoF, joint and velocity limits, flanges), or show robot NAME.

    With --tools, list the tools (features and parameters), or show tool NAME.
    Joint limits are shown in degrees (revolute) or metres (prismatic); --json
    gives radians and metres.
    """
    if show_tools:
        from cstr.solver.robot.tool import tool_names

        names = tool_names() if name is None else (name,)
        data: Any = [tool_dict(n) for n in names]
        if as_json:
            click.echo(json.dumps(data[0] if name else {"tools": data}, indent=2))
        else:
            _print_tools(data)
        return
    from cstr.solver.robot.model import robot_names

    if name is None:
        data = [robot_dict(n) for n in robot_names()]
        if as_json:
            click.echo(json.dumps({"robots": data}, indent=2))
        else:
            _print_robots(data)
        return
    robot = robot_dict(name, frames=True)
    if as_json:
        click.echo(json.dumps(robot, indent=2))
    else:
        _print_robot(robot)
