"""Human-readable summaries of a result, rendered with rich.

Everything here reads the JSON-ready result dict (spec/task-format.md,
"Result file"), so what the user sees is what the result file holds.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

__all__ = ["format_nullspace", "format_rotation", "format_translation", "render_result"]


def _num(x: float) -> str:
    """A short number for display: 4 significant digits, with rounding noise shown as 0."""
    return "0" if abs(x) < 1e-9 else f"{x:.4g}"


def format_translation(pose: Sequence[Sequence[float]]) -> str:
    """The translation of a 4x4 pose as ``x, y, z`` in metres."""
    return ", ".join(_num(pose[i][3]) for i in range(3))


def format_rotation(pose: Sequence[Sequence[float]]) -> str:
    """The rotation of a 4x4 pose as an angle in degrees about a unit axis."""
    import numpy as np

    from cstr.solver.geometry.rotations import matrix_to_rotvec

    rotvec = np.degrees(matrix_to_rotvec(np.asarray(pose, dtype=float)[:3, :3]))
    angle = float(np.linalg.norm(rotvec))
    if angle < 1e-7:
        return "0°"
    axis = ", ".join(_num(x) for x in rotvec / angle)
    return f"{angle:.4g}° about [{axis}]"


def format_nullspace(nullspace: Mapping[str, Any] | None) -> str:
    """An object's free motion as ``"1 DoF: OneParallel × Point"`` (empty when fixed)."""
    if nullspace is None:
        return ""
    if "manifold" in nullspace:
        names = f"{nullspace['manifold']['manifold']} (mixed)"
    else:
        names = f"{nullspace['rotation']['manifold']} × {nullspace['translation']['manifold']}"
    return f"{nullspace['dof']} DoF: {names}"


def render_result(result: Mapping[str, Any]) -> None:
    """Print a summary of ``result`` to stdout: status line, objects table, constraints table.

    Args:
        result: A result dict as built by :func:`cstr.schemas.result.solution_to_dict`
            or :func:`cstr.schemas.result.failure_to_dict`.
    """
    from rich import box
    from rich.console import Console
    from rich.table import Table

    # User text (names, messages) may contain brackets: never read it as rich markup.
    console = Console(highlight=False, markup=False)
    parts = [f"status: {result['status']}", f"solver: {result['solver']}"]
    if result.get("nullspace") is not None:
        parts.append(f"nullspace: {result['nullspace']['dof']} DoF")
    for name, ms in result.get("timing", {}).items():
        parts.append(f"{name}: {ms:.3g}")
    console.print("  ".join(parts))

    if result.get("objects"):
        table = Table(title="objects", box=box.SIMPLE_HEAD, pad_edge=False)
        table.add_column("object", no_wrap=True)
        table.add_column("position (m)", no_wrap=True)
        table.add_column("rotation", no_wrap=True)
        table.add_column("nullspace", no_wrap=True)
        for obj in result["objects"]:
            label = str(obj["id"]) + (f" {obj['name']}" if obj.get("name") else "")
            table.add_row(
                label,
                format_translation(obj["transformation"]),
                format_rotation(obj["transformation"]),
                "fixed" if obj["fixed"] else format_nullspace(obj.get("nullspace")),
            )
        console.print(table)

    if result.get("constraints"):
        table = Table(title="constraints", box=box.SIMPLE_HEAD, pad_edge=False)
        for column in ("#", "name", "residual", "satisfied"):
            table.add_column(column)
        for item in result["constraints"]:
            satisfied = "yes" if item["satisfied"] else "NO"
            if item.get("redundant"):
                satisfied += " (redundant)"
            table.add_row(str(item["index"]), item["name"], f"{item['residual']:.3g}", satisfied)
        console.print(table)
        for item in result["constraints"]:
            if item.get("message"):
                console.print(f"constraint {item['index']} ({item['name']}): {item['message']}")

    if result.get("robots"):
        table = Table(title="robots", box=box.SIMPLE_HEAD, pad_edge=False)
        for column in ("robot", "model", "configuration (rad / m)"):
            table.add_column(column)
        for robot in result["robots"]:
            values = ", ".join(_num(v) for v in robot["configuration"])
            table.add_row(robot["name"], robot["model"], values)
        console.print(table)

    if result.get("environment"):
        table = Table(title="environment", box=box.SIMPLE_HEAD, pad_edge=False)
        for column in ("#", "name", "type", "value", "residual", "satisfied"):
            table.add_column(column)
        for item in result["environment"]:
            table.add_row(
                str(item["index"]),
                item["name"],
                item["type"],
                f"{item['value']:.4g}",
                f"{item['residual']:.3g}",
                "yes" if item["satisfied"] else "NO",
            )
        console.print(table)
