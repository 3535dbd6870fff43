"""Human-readable summaries of a result, rendered with rich.

Everything here reads the JSON-ready result dict (spec/task-format.md,
"Result file"), so what the user sees is what the result file holds.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

__all__ = ["format_rotation", "format_translation", "render_result"]


def format_translation(pose: Sequence[Sequence[float]]) -> str:
    """The translation of a 4x4 pose as ``x, y, z`` in metres."""
    return ", ".join(f"{pose[i][3]:.4g}" for i in range(3))


def format_rotation(pose: Sequence[Sequence[float]]) -> str:
    """The rotation of a 4x4 pose as an angle in degrees about a unit axis."""
    import numpy as np
    from scipy.spatial.transform import Rotation

    rotvec = Rotation.from_matrix(np.asarray(pose, dtype=float)[:3, :3]).as_rotvec(degrees=True)
    angle = float(np.linalg.norm(rotvec))
    if angle < 1e-9:
        return "0°"
    axis = ", ".join(f"{x:.3g}" for x in rotvec / angle)
    return f"{angle:.4g}° about [{axis}]"


def _manifold_names(nullspace: Mapping[str, Any] | None) -> tuple[str, str]:
    if nullspace is None:
        return "", ""
    if "manifold" in nullspace:
        return f"{nullspace['manifold']['manifold']} (mixed)", "(mixed)"
    return nullspace["rotation"]["manifold"], nullspace["translation"]["manifold"]


def render_result(result: Mapping[str, Any]) -> None:
    """Print a summary of ``result`` to stdout: status line, objects table, constraints table.

    Args:
        result: A result dict as built by :func:`cstr.schemas.result.solution_to_dict`
            or :func:`cstr.schemas.result.failure_to_dict`.
    """
    from rich.console import Console
    from rich.table import Table

    console = Console(highlight=False)
    parts = [f"status: {result['status']}", f"solver: {result['solver']}"]
    if result.get("nullspace") is not None:
        parts.append(f"nullspace: {result['nullspace']['dof']} DoF")
    for name, ms in result.get("timing", {}).items():
        parts.append(f"{name}: {ms:.3g}")
    console.print("  ".join(parts))

    if result.get("objects"):
        table = Table(title="objects")
        for column in (
            "object",
            "fixed",
            "translation [m]",
            "rotation",
            "DoF",
            "rotation mf.",
            "translation mf.",
        ):
            table.add_column(column)
        for obj in result["objects"]:
            nullspace = obj.get("nullspace")
            rotation_mf, translation_mf = _manifold_names(nullspace)
            label = str(obj["id"]) + (f" {obj['name']}" if obj.get("name") else "")
            table.add_row(
                label,
                "yes" if obj["fixed"] else "no",
                format_translation(obj["transformation"]),
                format_rotation(obj["transformation"]),
                "" if nullspace is None else str(nullspace["dof"]),
                rotation_mf,
                translation_mf,
            )
        console.print(table)

    if result.get("constraints"):
        table = Table(title="constraints")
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
