"""Task dicts with a UR5 and a parallel gripper for the robot tests (task-format extension)."""

from __future__ import annotations

from typing import Any

__all__ = ["START", "plane", "gripper_task"]

START = [0.0, -1.2, 1.2, -1.5, -1.57, 0.0]
"""The UR5's start configuration (rad) in :func:`gripper_task`."""


def plane(obj: int, z: float, normal: list[float]) -> dict[str, Any]:
    """A plane feature of object ``obj`` through ``(0, 0, z)`` with ``normal``."""
    return {"poseIndex": obj, "point": [0, 0, z], "normal": normal}


def gripper_task(solver: str, height: float = 0.1, approach: str = "line_line") -> dict[str, Any]:
    """UR5 ``arm`` with a gripper (object 1): TCP ``height`` m above the table, approach down.

    Args:
        solver: The task's ``solver``.
        height: Distance of the TCP above the table plane z = 0 (m).
        approach: How "approach down" is written: ``"line_line"`` (approach
            parallel to the table's z axis, flipped) or ``"plane_line"``
            (perpendicular to the table plane, flipped).
    """
    if approach == "line_line":
        down: dict[str, Any] = {
            "geometries": "line_line",
            "type": "parallel",
            "flip": True,
            "fixed": {"poseIndex": 0, "point": [0, 0, 0], "direction": [0, 0, 1]},
        }
    else:
        down = {
            "geometries": "plane_line",
            "type": "perpendicular",
            "flip": True,
            "fixed": plane(0, 0, [0, 0, 1]),
        }
    return {
        "solver": solver,
        "fixedPoseId": 0,
        "objectPoses": [{"id": 0, "name": "table"}, {"id": 1, "name": "gripper"}],
        "robots": [
            {
                "name": "arm",
                "model": "ur5",
                "start": list(START),
                "tools": [{"poseId": 1, "tool": "parallel_gripper"}],
            }
        ],
        "constraints": [
            {
                "geometries": "plane_point",
                "type": "distance",
                "value": height,
                "fixed": plane(0, 0.0, [0, 0, 1]),
                "constrained": {"poseIndex": 1, "feature": "tcp"},
            },
            {**down, "constrained": {"poseIndex": 1, "feature": "approach"}},
        ],
    }
