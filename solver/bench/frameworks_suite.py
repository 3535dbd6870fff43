"""Suite ``frameworks``: thesis Table 4.8, one and two plane-plane constraints on a UR5.

The task (:func:`cstr.solver.bench.scenarios.plane_task`): the parallel
gripper's tool frame on a table plane (3 DoF fixed), then also on a wall
plane (5 DoF fixed). From the same ``samples`` start configurations (the
task's start plus ``N(0, 0.3 rad)`` per joint, within the limits) it is solved by

- ``exact``: the exact solver on the tool as a free object, started at the
  tool's pose at the start configuration (output: a pose, ``x``);
- ``exact + IK``: that, then full-pose inverse kinematics of the flange
  (:class:`cstr.solver.robot.ik.IKSolver`, seeded with the start; output ``q``);
- ``iterative (x)``: the iterative solver in operational space (quaternions)
  on the free tool;
- ``iterative (q)``: the configuration-space solver (SLSQP);
- ``hybrid (q)``: the hybrid solver;
- ``pink (q)``: pink's differential IK (QP solver daqp) driven to convergence
  (:class:`cstr.solver.bench.pink_driver.PinkDriver`) on a frame task whose
  target lies on the planes, with zero cost on the free axes.

The task error of every result is measured independently: the largest
distance of the tool-frame origin from a plane and angle between the
normals (tool pose from the solver's pose, or forward kinematics of its
configuration). A result counts as solved when that error is within
:data:`TOLERANCE`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from cstr.solver.bench.peers import missing
from cstr.solver.bench.scenarios import (
    PLANE_PAIRS,
    PLANE_TASK_START,
    load_robot_problem,
    plane_task,
)
from cstr.solver.bench.stats import BLOCK, Progress, Step, sample_blocks, summarize, timed
from cstr.solver.bench.thesis import TABLE_4_8

__all__ = ["TOLERANCE", "WARMUP", "SOLVERS", "task_error", "run"]

TOLERANCE = 1e-6
"""Task-error tolerance (m and rad) of Table 4.8."""

WARMUP = 3
"""Unrecorded solves per solver before the timed ones."""

SOLVERS: dict[str, tuple[str, str, str | None]] = {
    "exact": ("Exact", "x", "exact"),
    "iterative_x": ("Iterative, operational space (NLopt)", "x", "iterative_x"),
    "exact_ik": ("Exact + IK", "q", "exact_ik"),
    "iterative_q": ("Iterative, configuration space (NLopt)", "q", "iterative_q"),
    "hybrid": ("Hybrid", "q", None),
    "pink": ("pink differential IK (daqp)", "q", None),
}
"""Our solver key -> (label, output, key of the thesis row it corresponds to)."""

_START_SPREAD = 0.3  # rad: standard deviation of the start configurations about the task's start


def task_error(T_world_tool: np.ndarray, constraints: int) -> float:
    """Largest violation of the first ``constraints`` plane pairs by a tool pose.

    Args:
        T_world_tool: (4, 4) pose of the tool frame.
        constraints: 1 or 2.

    Returns:
        The largest point-to-plane distance (m) and normal angle (rad) over the
        constraints (coincident planes: opposite normals).
    """
    R, t = T_world_tool[:3, :3], T_world_tool[:3, 3]
    worst = 0.0
    for fixed, tool in PLANE_PAIRS[:constraints]:
        P, N = np.asarray(fixed["point"]), np.asarray(fixed["normal"])
        p = R @ np.asarray(tool["point"]) + t
        n = R @ np.asarray(tool["normal"])
        distance = abs(float((p - P) @ N))
        angle = float(np.arctan2(np.linalg.norm(np.cross(n, -N)), n @ -N))
        worst = max(worst, distance, angle)
    return worst


def _pink_target(constraints: int) -> tuple[np.ndarray, list[float], list[float]]:
    """The pink frame target on the planes and its per-axis costs (body axes of the target)."""
    (table, _), (wall, _) = PLANE_PAIRS
    z = -np.asarray(table["normal"], dtype=float)
    y = -np.asarray(wall["normal"], dtype=float)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([np.cross(y, z), y, z])
    T[:3, 3] = [0.0, wall["point"][1], table["point"][2]]
    if constraints == 1:
        return T, [0.0, 0.0, 1.0], [1.0, 1.0, 0.0]
    return T, [0.0, 1.0, 1.0], [1.0, 1.0, 1.0]


def _case(constraints: int, starts: list[np.ndarray], with_pink: bool, seed: int) -> dict:
    """Every solver on one task: functions ``start index -> (T_world_tool, result)``."""
    from cstr.schemas.loader import validate_task
    from cstr.solver import exact, iterative
    from cstr.solver.problem import build_problem
    from cstr.solver.robot.configuration import solve as solve_configuration
    from cstr.solver.robot.hybrid import solve as solve_hybrid
    from cstr.solver.robot.ik import IKSolver

    _, cp = load_robot_problem(plane_task(constraints, robot=True))
    mount = cp.scene.bound[1]
    robot = cp.scene.robots[mount.robot].robot
    T_flange_tool = np.asarray(mount.T_flange_tool)
    flange = mount.flange
    T_tool_flange = np.linalg.inv(T_flange_tool)
    base = build_problem(validate_task(plane_task(constraints, robot=False)))
    problems = []
    for q in starts:
        T0 = robot.fk(q, flange) @ T_flange_tool
        problems.append(
            base._replace(
                objects={
                    i: (o if o.fixed else o._replace(T_world_object=T0))
                    for i, o in base.objects.items()
                }
            )
        )
    ik = IKSolver(robot.model, flange, robot.lower, robot.upper)
    ik_rng = np.random.default_rng(seed + 1)

    def tool_of(solution: Any) -> np.ndarray:
        return next(o.T_world_object for o in solution.objects if o.id == 1)

    def by_fk(q: np.ndarray) -> np.ndarray:
        return robot.fk(q, flange) @ T_flange_tool

    def q_of(solution: Any) -> np.ndarray:
        return np.asarray(solution.robots[0].configuration)

    def exact_ik(k: int) -> Any:
        solution = exact.solve(problems[k])
        return ik.solve(tool_of(solution) @ T_tool_flange, starts[k], rng=ik_rng)

    functions: dict[str, tuple[Callable[[int], Any], Callable[[Any], np.ndarray]]] = {
        "exact": (lambda k: exact.solve(problems[k]), tool_of),
        "iterative_x": (lambda k: iterative.solve(problems[k], solver="quaternions"), tool_of),
        "exact_ik": (exact_ik, lambda r: by_fk(r.q)),
        # the joint-space solves without the DoF rank and nullspaces, as in Tables 4.6/4.7
        "iterative_q": (
            lambda k: solve_configuration(cp.advanced(starts[k]), details=False),
            lambda s: by_fk(q_of(s)),
        ),
        "hybrid": (
            lambda k: solve_hybrid(cp.advanced(starts[k]), seed_value=seed + k, details=False),
            lambda s: by_fk(q_of(s)),
        ),
    }
    if with_pink:
        from cstr.solver.bench.pink_driver import PinkDriver

        driver = PinkDriver(robot.model, flange, robot.lower, robot.upper, T_flange_tool)
        target, p_cost, r_cost = _pink_target(constraints)
        functions["pink"] = (
            lambda k: driver.solve(
                target,
                starts[k],
                position_cost=p_cost,
                orientation_cost=r_cost,
                tolerance=TOLERANCE / 2,
            ),
            lambda r: by_fk(r.q),
        )
    return functions


def run(
    samples: int,
    seed: int = 0,
    *,
    on_step: Step | None = None,
    max_seconds: float | None = None,
    tasks_dir: Any = None,
) -> dict[str, Any]:
    """Run the Table 4.8 suite (arguments as :func:`cstr.solver.bench.exact_suite.run`)."""
    from cstr.solver.robot.model import load_robot

    skipped = []
    why = missing("pink", "qpsolvers", "daqp")
    if why:
        skipped.append(why)
    robot = load_robot("ur5")
    rng = np.random.default_rng(seed)
    n = samples + WARMUP
    starts = [
        np.clip(
            np.asarray(PLANE_TASK_START) + rng.normal(0, _START_SPREAD, robot.nq),
            robot.lower,
            robot.upper,
        )
        for _ in range(n)
    ]
    progress = Progress(2 * samples, on_step)
    raw: dict[str, Any] = {}
    for constraints in (1, 2):
        functions = _case(constraints, starts, why is None, seed)
        record = {name: {"times_ms": [], "errors": []} for name in functions}
        for block in sample_blocks(n, WARMUP, max_seconds, progress.step):
            for name, (solve, pose_of) in functions.items():
                for k in block:
                    result, dt = timed(solve, k)
                    if k < WARMUP:
                        continue
                    record[name]["times_ms"].append(dt * 1e3)
                    record[name]["errors"].append(task_error(pose_of(result), constraints))
        progress.done = constraints * samples
        raw[str(constraints)] = record
    thesis = {r.ours: r for r in TABLE_4_8 if r.ours}
    rows = []
    for key, (label, output, thesis_key) in SOLVERS.items():
        if key not in raw["1"]:
            continue  # a peer that is not installed (a skip line)
        row: dict[str, Any] = {"framework": label, "output": output}
        for constraints, word in ((1, "1 constraint"), (2, "2 constraints")):
            entry = raw[str(constraints)][key]
            published = thesis[thesis_key] if thesis_key in thesis else None
            if key == "hybrid":
                published = next(r for r in TABLE_4_8 if r.label == "Hybrid")
            fig = (published.one if constraints == 1 else published.two) if published else None
            errors = np.asarray(entry["errors"])
            row[f"{word} (ms)"] = summarize(np.asarray(entry["times_ms"]) * 1e-3)
            row[f"thesis {word} (ms)"] = fig
            row[f"{word}: max error"] = float(errors.max()) if errors.size else None
            row[f"{word}: solved %"] = (
                100.0 * float(np.mean(errors <= TOLERANCE)) if errors.size else None
            )
        rows.append(row)
    for r in TABLE_4_8:
        if r.ours is None and r.label != "Hybrid":
            rows.append(
                {
                    "framework": f"{r.label} (thesis only)",
                    "output": r.output,
                    "1 constraint (ms)": None,
                    "thesis 1 constraint (ms)": r.one,
                    "1 constraint: max error": None,
                    "1 constraint: solved %": None,
                    "2 constraints (ms)": None,
                    "thesis 2 constraints (ms)": r.two,
                    "2 constraints: max error": None,
                    "2 constraints: solved %": None,
                }
            )
    return {
        "suite": "frameworks",
        "table": "Table 4.8",
        "title": "Control frameworks: plane-plane coincident on a UR5 with a gripper",
        "samples": samples,
        "columns": list(rows[0]),
        "rows": rows,
        "skipped": skipped,
        "notes": [
            "Time cells: median (p25-p75) in ms per solve; the same start configurations "
            f"(task start + N(0, {_START_SPREAD} rad) per joint) for every solver, taking turns in "
            f"blocks of {BLOCK} starts.",
            f"max error: largest plane distance (m) or normal angle (rad) over the samples, "
            f"measured by forward kinematics; solved: error <= {TOLERANCE:g}.",
            "The joint-space solves (iterative (q), hybrid) are timed to their configuration "
            "and residuals, without the result's DoF rank and nullspaces (details=False).",
            "Our hybrid outputs joints (q); the thesis' hybrid row is a Cartesian pose (x). "
            "The thesis' TSID and WBCF rows (torque controllers with a forward-dynamics step) "
            "are the peers of its time; pink plays that role here.",
        ],
        "raw": raw,
    }
