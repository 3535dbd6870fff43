"""Suite ``ik``: inverse kinematics success and time, cstr beside TRAC-IK and pink.

cstr and TRAC-IK run in :func:`cstr.solver.robot.ik_bench.run_ik_benchmark`
(interleaved pose by pose; see it for the protocol: FK poses of random
configurations, random seeds, 5 ms budget, every solution checked by
independent FK at 1e-6 m and 1e-6 rad). pink (differential IK with daqp,
:class:`cstr.solver.bench.pink_driver.PinkDriver`, full-pose frame task) then
gets the same poses and seeds (the same ``default_rng(seed)`` draws) and the
same budget, and is checked the same way.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from cstr.solver.bench.peers import missing
from cstr.solver.bench.stats import Step, summarize

__all__ = ["ROBOTS", "BUDGET", "TOLERANCE", "run"]

ROBOTS = ("ur5", "panda", "iiwa14")
"""Robots of the suite."""

BUDGET = 0.005
"""s: time budget of every IK solve (each solver)."""

TOLERANCE = 1e-6
"""m and rad: a solution's largest position and rotation error."""

_WARMUP = 3  # unrecorded pink solves before the timed ones


def _pink(name: str, samples: int, seed: int, budget: float) -> dict[str, Any]:
    """Run pink on the poses and seeds run_ik_benchmark draws for robot ``name``."""
    import pinocchio as pin

    from cstr.solver.bench.pink_driver import PinkDriver
    from cstr.solver.robot.model import load_robot

    robot = load_robot(name)
    frame = robot.flanges[0]
    model, data = robot.model, robot.model.createData()
    fid = model.getFrameId(frame)
    rng = np.random.default_rng(seed)  # the draws of run_ik_benchmark, in its order
    targets = robot.random_configuration(rng, samples)
    seeds = robot.random_configuration(rng, samples)
    driver = PinkDriver(model, frame, robot.lower, robot.upper)
    for q in robot.random_configuration(np.random.default_rng(seed + 2), _WARMUP):  # unrecorded
        driver.solve(robot.fk(q, frame), q, budget=budget)
    times, success, steps = np.zeros(samples), np.zeros(samples, dtype=bool), np.zeros(samples)
    for k in range(samples):
        pin.framesForwardKinematics(model, data, targets[k])
        T = data.oMf[fid].homogeneous.copy()
        t0 = time.perf_counter()
        result = driver.solve(T, seeds[k], tolerance=TOLERANCE / 2, max_steps=10_000, budget=budget)
        times[k] = time.perf_counter() - t0
        steps[k] = result.steps
        q = result.q
        inside = bool(np.all(q >= robot.lower - 1e-12) and np.all(q <= robot.upper + 1e-12))
        pin.framesForwardKinematics(model, data, q)
        M = data.oMf[fid]
        ok = (
            np.linalg.norm(M.translation - T[:3, 3]) <= TOLERANCE
            and np.linalg.norm(pin.log3(M.rotation.T @ T[:3, :3])) <= TOLERANCE
        )
        success[k] = inside and ok
    cell = summarize(times)
    return {
        "success_rate": float(success.mean()) if samples else 0.0,
        "median_ms": cell["median"],
        "p95_ms": cell["p95"],
        "mean_ms": cell["mean"],
        "mean_steps": float(steps.mean()) if samples else 0.0,
        "times_ms": (times * 1e3).tolist(),
    }


def run(
    samples: int,
    seed: int = 0,
    *,
    on_step: Step | None = None,
    max_seconds: float | None = None,
    tasks_dir: Any = None,
) -> dict[str, Any]:
    """Run the IK suite (arguments as :func:`cstr.solver.bench.exact_suite.run`).

    ``max_seconds`` is not used: every robot runs all its samples.
    """
    from cstr.solver.robot.ik_bench import run_ik_benchmark

    skipped = []
    no_tracik = missing("pytracik")
    no_pink = missing("pink", "qpsolvers", "daqp")
    skipped += [w for w in (no_tracik, no_pink) if w]
    rows, raw = [], {}
    for index, name in enumerate(ROBOTS):
        report = run_ik_benchmark(
            [name], samples=samples, seed=seed, budget=BUDGET, tracik=no_tracik is None
        )
        entry = report["robots"][name]
        if no_pink is None:
            entry["pink"] = _pink(name, samples, seed, BUDGET)
        raw[name] = entry
        for solver, key in (
            ("cstr", "cstr"),
            ("cstr, numerical only", "cstr_numerical"),
            ("TRAC-IK", "tracik"),
            ("pink", "pink"),
        ):
            e = entry.get(key)
            if e is None or "skipped" in e:
                continue
            rows.append(
                {
                    "robot": name,
                    "DoF": entry["dof"],
                    "solver": solver,
                    "success (%)": 100.0 * e["success_rate"],
                    "median (ms)": e["median_ms"],
                    "p95 (ms)": e["p95_ms"],
                    "mean (ms)": e["mean_ms"],
                }
            )
        if on_step:
            on_step(index + 1, len(ROBOTS))
    return {
        "suite": "ik",
        "table": "IK",
        "title": "Inverse kinematics on random reachable poses (full pose, 5 ms budget)",
        "samples": samples,
        "columns": [
            "robot",
            "DoF",
            "solver",
            "success (%)",
            "median (ms)",
            "p95 (ms)",
            "mean (ms)",
        ],
        "rows": rows,
        "skipped": skipped,
        "notes": [
            f"{samples} FK poses of random configurations per robot, random seed "
            f"configurations, budget {BUDGET * 1e3:g} ms, success checked by independent FK "
            f"({TOLERANCE:g} m, {TOLERANCE:g} rad, within the limits). cstr and TRAC-IK "
            "alternate pose by pose; pink runs after them on the same poses and seeds.",
            "cstr tries the closed form first where the chain has one (UR-type 6R, SRS 7R: "
            "ur5, iiwa14), then the numerical solver; 'cstr, numerical only' is the numerical "
            "solver alone on the same poses and seeds.",
            "The thesis publishes no IK table; its hybrid and Exact + IK figures used an "
            "NLopt IK of the Robotics Library.",
        ],
        "raw": raw,
    }
