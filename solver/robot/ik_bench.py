"""IK benchmark: cstr's solver beside TRAC-IK on the same random reachable poses and seeds.

Issue 5, "Performance": for each robot, ``samples`` target poses are the FK
of configurations drawn uniformly within the joint limits, each with a seed
configuration drawn the same way (one ``default_rng(seed)``). Both solvers get
the same poses, seeds and time budget, in "first solution" mode (TRAC-IK's
``Speed``). A solve counts as a success only if an independent FK check of
the returned configuration is within ``1e-6`` m and ``1e-6`` rad of the target
and inside the joint limits. TRAC-IK's ``epsilon`` bounds each twist
component, so it is given ``1e-6 / sqrt(3)`` (then the norms are within 1e-6).
TRAC-IK is given cstr's joint limits (``set_joint_limits``; it reads the
example-robot-data Panda's as zeros). Times are wall-clock per call, measured
around the Python call of each solver (for TRAC-IK: the pybind11 call of its
C++ solver).

TRAC-IK comes from the ``pytracik`` package (the ``bench`` extra); it is
imported lazily and, when missing, its entry says so instead of failing.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import pinocchio as pin

from cstr.solver.robot.ik import DEFAULT_BUDGET, IKSolver
from cstr.solver.robot.model import load_robot, robot_spec

__all__ = ["TRACIK_CHAINS", "run_ik_benchmark"]

#: Robot -> (base link, tip link) of the chain given to TRAC-IK; the tip is cstr's flange.
TRACIK_CHAINS: dict[str, tuple[str, str]] = {
    "ur5": ("base_link", "tool0"),
    "panda": ("panda_link0", "panda_link8"),
    "iiwa14": ("iiwa_link_0", "iiwa_link_ee"),
}

_TOLERANCE = 1e-6


def _summary(success: np.ndarray, times: np.ndarray) -> dict[str, float]:
    return {
        "success_rate": float(np.mean(success)),
        "median_ms": float(np.median(times) * 1e3),
        "p95_ms": float(np.percentile(times, 95) * 1e3),
        "mean_ms": float(np.mean(times) * 1e3),
    }


def _verified(
    model: pin.Model,
    data: Any,
    fid: int,
    q: np.ndarray,
    T: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
) -> bool:
    """Whether ``q`` places frame ``fid`` within the tolerances of ``T``, inside the limits."""
    if q.shape != lower.shape or np.any(q < lower) or np.any(q > upper):
        return False
    pin.forwardKinematics(model, data, q)
    M = pin.updateFramePlacement(model, data, fid)
    position = np.linalg.norm(M.translation - T[:3, 3])
    rotation = np.linalg.norm(pin.log3(M.rotation.T @ T[:3, :3]))
    return bool(position <= _TOLERANCE and rotation <= _TOLERANCE)


def _tracik(name: str, robot: Any, budget: float) -> tuple[Any, Any] | str:
    """A TRAC-IK solve function ``(T_world, seed) -> q or None`` for the robot, or why not."""
    try:
        import pytracik
    except ImportError:
        return "pytracik is not installed (pip install pytracik, the 'bench' extra)"
    if name not in TRACIK_CHAINS:
        return f"no TRAC-IK chain defined for robot {name}"
    base, tip = TRACIK_CHAINS[name]
    urdf = robot_spec(name).urdf.read_text()
    solver = pytracik.TRAC_IK(
        base, tip, urdf, float(budget), _TOLERANCE / math.sqrt(3.0), pytracik.SolveType.Speed
    )
    if pytracik.get_num_joints(solver) != robot.nq:
        return f"TRAC-IK chain {base} -> {tip} does not have {robot.nq} joints"
    # the same limits as cstr (pytracik reads the Panda URDF's limits as zeros)
    pytracik.set_joint_limits(solver, list(robot.lower), list(robot.upper))
    model, data = robot.model, robot.model.createData()
    pin.framesForwardKinematics(model, data, robot.home)
    T_world_base = data.oMf[model.getFrameId(base)].homogeneous.copy()
    T_base_world = np.linalg.inv(T_world_base)
    # the chain's joint order must be cstr's: check the FK at the home configuration
    T_check = T_world_base @ np.asarray(pytracik.fk(solver, np.asarray(robot.home)))
    if not np.allclose(T_check, data.oMf[model.getFrameId(tip)].homogeneous, atol=1e-6):
        return "TRAC-IK's chain FK differs from cstr's model"

    def solve(T: np.ndarray, seed: np.ndarray) -> np.ndarray | None:
        T_base = T_base_world @ T
        quat = pin.Quaternion(T_base[:3, :3])
        p = T_base[:3, 3]
        r = pytracik.ik(solver, seed, p[0], p[1], p[2], quat.x, quat.y, quat.z, quat.w)
        return np.asarray(r[1:]) if r[0] >= 0 else None

    return solve, pytracik


def run_ik_benchmark(
    robot_names: Sequence[str] = ("ur5", "panda", "iiwa14"),
    samples: int = 10_000,
    seed: int = 0,
    budget: float = DEFAULT_BUDGET,
    tracik: bool = True,
) -> dict[str, Any]:
    """IK success rate and times of cstr and TRAC-IK on random reachable poses.

    The solvers alternate pose by pose, so all see the same load of the
    machine.

    Args:
        robot_names: Robots to run (names of :func:`~cstr.solver.robot.model.load_robot`).
        samples: Target poses per robot.
        seed: Seed of the poses, the IK seeds and cstr's restarts.
        budget: Time budget per solve (s), the same for both solvers.
        tracik: Whether to run TRAC-IK too (when pytracik is installed).

    Returns:
        ``{"samples", "seed", "budget", "robots": {name: {"frame", "dof",
        "cstr": {...}, "cstr_numerical": {...}, "tracik": {...}}}}`` (``cstr``
        tries the closed form first where the chain has one; ``cstr_numerical``,
        present for those chains only, is the numerical solver alone,
        ``IKSolver(analytic=False)``); each solver entry holds
        ``success_rate`` (0..1), ``median_ms``, ``p95_ms`` and ``mean_ms``
        (cstr's also ``mean_attempts``, ``slsqp_share`` of its solutions and
        ``failures_starved``, the failures that got less than 60 % of the budget
        as CPU time of the thread, i.e. lost to other processes; TRAC-IK's its
        ``epsilon``), or ``skipped`` with the reason.
    """
    report: dict[str, Any] = {
        "samples": int(samples),
        "seed": int(seed),
        "budget": float(budget),
        "robots": {},
    }
    for name in robot_names:
        robot = load_robot(name)
        frame = robot.flanges[0]
        model, data = robot.model, robot.model.createData()
        fid = model.getFrameId(frame)
        lower, upper = np.asarray(robot.lower), np.asarray(robot.upper)
        rng = np.random.default_rng(seed)
        targets = robot.random_configuration(rng, samples)
        seeds = robot.random_configuration(rng, samples)
        poses = np.empty((samples, 4, 4))
        for k, q in enumerate(targets):
            pin.framesForwardKinematics(model, data, q)
            poses[k] = data.oMf[fid].homogeneous
        solvers = {"cstr": IKSolver(model, frame, lower, upper)}
        if solvers["cstr"].analytic is not None:  # the closed form's chain: numerical too
            solvers["cstr_numerical"] = IKSolver(model, frame, lower, upper, analytic=False)
        other = _tracik(name, robot, budget) if tracik else "not requested"
        tracik_solve = other[0] if isinstance(other, tuple) else None
        restarts = {key: np.random.default_rng(seed + 1) for key in solvers}
        columns = [*solvers, "tracik"]
        success = np.zeros((len(columns), samples), dtype=bool)
        times = np.zeros((len(columns), samples))
        attempts = np.zeros((len(solvers), samples))
        slsqp = np.zeros((len(solvers), samples), dtype=bool)
        cpu = np.zeros((len(solvers), samples))
        for k in range(samples):
            T = poses[k]
            for i, (key, solver) in enumerate(solvers.items()):
                t0, c0 = time.perf_counter(), time.thread_time()
                result = solver.solve(T, seeds[k], budget=budget, rng=restarts[key])
                times[i, k] = time.perf_counter() - t0
                cpu[i, k] = time.thread_time() - c0
                attempts[i, k] = result.attempts
                slsqp[i, k] = result.solver == "slsqp"
                success[i, k] = result.success and _verified(
                    model, data, fid, result.q, T, lower, upper
                )
            if tracik_solve is not None:
                t0 = time.perf_counter()
                q = tracik_solve(T, seeds[k])
                times[-1, k] = time.perf_counter() - t0
                success[-1, k] = q is not None and _verified(model, data, fid, q, T, lower, upper)
        entry: dict[str, Any] = {"frame": frame, "dof": robot.nq}
        for i, key in enumerate(solvers):
            ours = _summary(success[i], times[i])
            ours["mean_attempts"] = float(attempts[i].mean())
            ours["slsqp_share"] = float(slsqp[i][success[i]].mean()) if success[i].any() else 0.0
            # failures that ran less than 60 % of the budget on the CPU: the machine was busy
            ours["failures_starved"] = int(np.sum(~success[i] & (cpu[i] < 0.6 * budget)))
            entry[key] = ours
        if tracik_solve is not None:
            entry["tracik"] = {
                **_summary(success[-1], times[-1]),
                "epsilon": _TOLERANCE / math.sqrt(3.0),
            }
        elif tracik:
            entry["tracik"] = {"skipped": other}
        report["robots"][name] = entry
    return report
