"""Solvers survive a non-finite NLopt step (SLSQP's degenerate QP returns NaN coordinates).

The start below is the bench's sample 4719 of Table 4.7 "Plane distance" (seed 0,
``--solve-max-time 0.1``): SLSQP stepped to NaN joint values after 92 evaluations,
the run kept evaluating NaN until its time limit, and the DoF rank's SVD raised.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cstr.solver.bench.scenarios import load_robot_problem
from cstr.solver.robot.configuration import solve, violation

TASK = Path(__file__).resolve().parent.parent / "tasks" / "robots" / "table46_plane_distance.json"


def test_nan_step_is_stopped_and_retried() -> None:
    _, cp = load_robot_problem(TASK)
    params = {**(cp.problem.params or {}), "max-time": 0.1, "algorithm": "slsqp"}
    cp = cp._replace(problem=cp.problem._replace(params=params))
    lower, upper = cp.limits
    rng = np.random.default_rng(0)
    starts = [rng.uniform(lower, upper) for _ in range(4720)]
    cpk = cp.advanced(starts[4719])
    solution = solve(cpk)
    q = np.concatenate([r.configuration for r in solution.robots])
    assert np.isfinite(q).all()
    # the reported status agrees with an independent check of the rows at q
    worst = max(violation(r, q) for r in cpk.rows)
    assert (solution.status == "solved") == (worst <= 1e-6)
    assert solution.status == "solved"  # the perturbed retry converges
