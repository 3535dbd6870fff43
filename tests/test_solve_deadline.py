"""The configuration-space solver's deadline (``solve(..., deadline=...)``)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from cstr.solver.bench.scenarios import load_robot_problem
from cstr.solver.robot.configuration import solve, violation

TASKS = Path(__file__).resolve().parent.parent / "tasks" / "robots"
TRAY = TASKS / "table47_tray_grasp.json"
CTOL = 1e-6


def _starts(cp, n: int, seed: int) -> list[np.ndarray]:
    lower, upper = cp.limits
    rng = np.random.default_rng(seed)
    return [rng.uniform(lower, upper) for _ in range(n)]


def _q(solution) -> np.ndarray:
    return np.concatenate([r.configuration for r in solution.robots])


def test_past_deadline_returns_the_start_as_not_converged() -> None:
    _, cp = load_robot_problem(TRAY)
    for q0 in _starts(cp, 5, 3):
        cpk = cp.advanced(q0)
        # an independent check that the start misses the grasp: rows over their bounds
        assert max(violation(r, q0) for r in cpk.rows) > CTOL
        solution = solve(cpk, deadline=time.perf_counter() - 1.0)
        assert solution.status == "not_converged"
        assert "deadline" in solution.message
        np.testing.assert_array_equal(_q(solution), np.clip(q0, cpk.lower, cpk.upper))
        # every violated constraint is reported as such
        assert any(not c.satisfied for c in solution.constraints)


def test_generous_deadline_changes_nothing() -> None:
    _, cp = load_robot_problem(TRAY)
    for q0 in _starts(cp, 4, 11):
        plain = solve(cp.advanced(q0), seed=1)
        bounded = solve(cp.advanced(q0), seed=1, deadline=time.perf_counter() + 600.0)
        assert bounded.status == plain.status
        assert bounded.message == plain.message
        np.testing.assert_array_equal(_q(bounded), _q(plain))


def test_max_time_is_the_tasks_own_when_set_and_the_default_when_not(monkeypatch) -> None:
    import json

    from cstr.solver.robot import configuration

    limits: list[float] = []

    def record(cp, q0, settings, ctol, clock):
        limits.append(settings.max_time)
        return q0, False

    monkeypatch.setattr(configuration, "_attempt", record)
    raw = json.loads(TRAY.read_text())
    for given, expected in ((0.05, 0.05), (0.3, 0.3), (None, configuration._DEFAULT_MAX_TIME)):
        task = json.loads(json.dumps(raw))
        params = task.setdefault("solver-params", {})
        params.pop("max-time", None)
        if given is not None:  # 0.05 is the schema default: set explicitly, it still counts
            params["max-time"] = given
        _, cp = load_robot_problem(task)
        solve(cp.advanced(np.array(cp.start, dtype=float)))
        assert limits[-1] == expected
