"""Iterative solver speed: Table 4.5 scenarios from random initial poses, SLSQP and COBYLA.

Run with ``make bench`` (``pytest benchmarks --benchmark-only``). Each benchmark
round is one whole ``solve()`` (model, row selection, NLopt, residuals, DoF)
from the next of 200 random initial poses (seeded), so the reported median is
the median per solve. The starts share their constraints (as a controller or
the benchmark of the thesis re-solving one task would), so the model's
compiled rows are reused; ``..._cold`` gives every start its own copy of the
constraints, so each solve compiles them too. Thesis Table 4.5, "Iterative"
column (C++, NLopt): A 0.6, B 0.8, C 0.8, D 1.2, E 2.0 ms. Target of issue 4:
SLSQP median <= 1 ms for A-E. ``extra_info["solved"]`` is the share of starts
that ended ``solved``. Figures go in the closing notes, not in assertions.
"""

from __future__ import annotations

import itertools

import pytest

from cstr.solver.bench.scenarios import TABLE_4_5_FILES, TASKS_DIR, random_starts
from cstr.solver.bench.thesis import TABLE_4_5 as THESIS_4_5
from cstr.solver.iterative import solve

TABLE_4_5 = {
    row.key: (TABLE_4_5_FILES[row.key], row.iterative[0] if row.iterative else None)
    for row in THESIS_4_5
}
"""Scenario -> (bundled task, thesis iterative runtime in ms; F: N/A in the thesis)."""


def _random_starts(name: str, algorithm: str, n: int = 200, cold: bool = False) -> list:
    """The task with ``n`` random initial poses of its moving objects (seed 0)."""
    return random_starts(TASKS_DIR / name, n, 0, algorithm=algorithm, cold=cold)


@pytest.mark.parametrize("solver", ["quaternions", "axis-angles"])
@pytest.mark.parametrize("algorithm", ["slsqp", "cobyla"])
@pytest.mark.parametrize("scenario", list(TABLE_4_5))
def test_table_4_5_iterative(benchmark, scenario: str, algorithm: str, solver: str) -> None:
    name, thesis_ms = TABLE_4_5[scenario]
    problems = _random_starts(name, algorithm)
    starts = itertools.cycle(problems)
    statuses = []

    def one(problem):
        sol = solve(problem, solver=solver)
        statuses.append(sol.status)
        return sol

    benchmark.group = f"Table 4.5 iterative ({algorithm}): one solve from a random initial pose"
    benchmark.extra_info["thesis_ms"] = thesis_ms
    benchmark.pedantic(one, setup=lambda: ((next(starts),), {}), rounds=len(problems),
                       warmup_rounds=5)
    benchmark.extra_info["solved"] = statuses.count("solved") / len(statuses)


@pytest.mark.parametrize("solver", ["quaternions", "axis-angles"])
@pytest.mark.parametrize("scenario", list(TABLE_4_5))
def test_table_4_5_iterative_cold(benchmark, scenario: str, solver: str) -> None:
    """SLSQP, every start with its own constraints: the rows are compiled in every solve."""
    name, thesis_ms = TABLE_4_5[scenario]
    starts = iter(_random_starts(name, "slsqp", 205, cold=True))
    benchmark.group = "Table 4.5 iterative (slsqp), constraints compiled in each solve"
    benchmark.extra_info["thesis_ms"] = thesis_ms
    benchmark.pedantic(lambda p: solve(p, solver=solver), setup=lambda: ((next(starts),), {}),
                       rounds=200, warmup_rounds=5)
