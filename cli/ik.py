"""``cstr ik``: inverse kinematics of one robot frame for a pose given on the command line."""

from __future__ import annotations

import json
import math
from typing import Any

import click

__all__ = ["ik"]


def _parse_start(text: str | None, robot: Any) -> Any:
    """The ``--start`` configuration, or the robot's home when not given."""
    import numpy as np

    if text is None:
        return robot.home.copy()
    try:
        q = np.array([float(v) for v in text.replace(" ", "").split(",") if v != ""])
    except ValueError:
        raise click.BadParameter(
            f"'{text}' is not a comma-separated list of numbers", param_hint="'--start'"
        ) from None
    if q.shape != (robot.nq,):
        raise click.BadParameter(
            f"robot {robot.name} has {robot.nq} joints, got {q.size} values",
            param_hint="'--start'",
        )
    outside = np.flatnonzero((q < robot.lower) | (q > robot.upper) | ~np.isfinite(q))
    if outside.size:
        i = int(outside[0])
        raise click.BadParameter(
            f"joint {robot.joint_names[i]} = {q[i]} is outside its limits "
            f"[{robot.lower[i]}, {robot.upper[i]}]",
            param_hint="'--start'",
        )
    return q


def _pose_matrix(pose: tuple[float, ...]) -> Any:
    """(4, 4) pose from ``x y z qx qy qz qw`` (the quaternion is normalised)."""
    import numpy as np
    import pinocchio as pin

    x, y, z, qx, qy, qz, qw = pose
    norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    if not all(math.isfinite(v) for v in pose) or norm < 1e-9:
        raise click.BadParameter(
            "the quaternion qx qy qz qw must be finite and non-zero", param_hint="'--pose'"
        )
    T = np.eye(4)
    T[:3, :3] = pin.Quaternion(qw / norm, qx / norm, qy / norm, qz / norm).toRotationMatrix()
    T[:3, 3] = [x, y, z]
    return T


@click.command()
@click.argument("robot_name", metavar="ROBOT")
@click.option(
    "--pose",
    nargs=7,
    type=float,
    required=True,
    metavar="X Y Z QX QY QZ QW",
    help="Target pose of the frame in the world: position in metres, then the orientation "
    "as a unit quaternion in x, y, z, w order (normalised if it is not).",
)
@click.option("--frame", default=None, help="Frame to place (default: the robot's first flange).")
@click.option(
    "--start",
    default=None,
    metavar="Q1,...,QN",
    help="Seed configuration, one value per joint (rad or m), comma-separated; the robot's "
    "home by default. The solution closest to it is preferred.",
)
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the random restarts.")
@click.option(
    "--budget",
    type=float,
    default=0.005,
    show_default=True,
    help="Time budget in seconds.",
)
@click.option("--position-only", is_flag=True, help="Constrain the position only (3 DoF).")
@click.option(
    "--axis",
    type=click.Choice(["x", "y", "z"]),
    default=None,
    help="Constrain the position and this frame axis's direction only (5 DoF): the rotation "
    "about the axis is free.",
)
@click.option(
    "--closest",
    is_flag=True,
    help="Search for the whole budget and return the solution closest to the seed "
    "(default: the first solution found).",
)
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
def ik(
    robot_name: str,
    pose: tuple[float, ...],
    frame: str | None,
    start: str | None,
    seed: int,
    budget: float,
    position_only: bool,
    axis: str | None,
    closest: bool,
    as_json: bool,
) -> None:
    """Solve the inverse kinematics of ROBOT's frame for a pose.

    Prints the joint configuration (rad or m), the position error (m), the
    rotation error (rad) and the time. Exit code 0 when solved within the
    budget (errors at most 1e-6 m and 1e-6 rad, joint limits respected), 1 when
    no solution was found (the closest configuration is still printed), 2 for
    invalid input.

    Example: cstr ik ur5 --pose 0.4 0.1 0.3 1 0 0 0
    """
    from cstr.solver.errors import NoSolution, UnknownFrame
    from cstr.solver.robot.ik import IKSolver
    from cstr.solver.robot.ik_targets import PoseTarget
    from cstr.solver.robot.model import load_robot

    if not budget > 0 or not math.isfinite(budget):
        raise click.BadParameter(
            f"must be a positive number of seconds, got {budget}", param_hint="'--budget'"
        )
    if position_only and axis is not None:
        raise click.BadParameter("give either --position-only or --axis", param_hint="'--axis'")
    robot = load_robot(robot_name)
    frame = frame or robot.flanges[0]
    try:
        robot.frame_id(frame)
    except UnknownFrame as err:
        raise click.BadParameter(str(err), param_hint="'--frame'") from None
    q_start = _parse_start(start, robot)
    T = _pose_matrix(pose)
    rotation = "none" if position_only else ("axis" if axis else "full")
    target = PoseTarget(T, rotation=rotation, axis=axis or "z")
    solver = IKSolver(robot.model, frame, robot.lower, robot.upper)
    result = solver.solve(
        target, q_start, budget=budget, mode="closest" if closest else "first", rng=seed
    )
    record = {
        "robot": robot.name,
        "frame": frame,
        "success": bool(result.success),
        "q": [float(v) for v in result.q],
        "joint_names": list(robot.joint_names),
        "position_error": result.position_error,
        "rotation_error": result.rotation_error,
        "time": result.time,
        "attempts": result.attempts,
        "solver": result.solver,
    }
    if as_json:
        click.echo(json.dumps(record, indent=2))
    else:
        click.echo(f"robot {robot.name}, frame {frame}")
        click.echo("q " + " ".join(f"{v:.9f}" for v in result.q))
        click.echo(
            f"position error {result.position_error:.3e} m, "
            f"rotation error {result.rotation_error:.3e} rad"
        )
        click.echo(
            f"time {result.time * 1e3:.3f} ms, {result.attempts} attempt(s)"
            + (f", solver {result.solver}" if result.success else "")
        )
    if not result.success:
        raise NoSolution(
            f"IK solution not found within {budget} s: best position error "
            f"{result.position_error:.3e} m, rotation error {result.rotation_error:.3e} rad"
        )
