"""Suite ``exact``: thesis Table 4.5, geometric constraints solved in operational space.

For each scenario A-F (:data:`cstr.solver.bench.scenarios.TABLE_4_5_FILES`)
the same ``samples`` random initial poses (:func:`~cstr.solver.bench.scenarios.random_starts`)
are solved by

- the exact solver, cold (``solve(p, reuse=False)``: separation, combination
  and projection in every solve) and reused (``solve(p)``: the combined
  constraints kept between solves, as a controller re-solving one task);
- the iterative solver with quaternions, NLopt SLSQP and COBYLA.

The solvers take turns block by block (:func:`~cstr.solver.bench.stats.sample_blocks`),
so all see the same machine load while each solves a block of starts in a row.
Each is warmed up on starts that are not recorded.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from cstr.solver.bench.scenarios import TABLE_4_5_FILES, TASKS_DIR, random_starts
from cstr.solver.bench.stats import (
    BLOCK,
    Progress,
    Step,
    ratio,
    sample_blocks,
    summarize,
    timed,
)
from cstr.solver.bench.thesis import TABLE_4_5

__all__ = ["SOLVERS", "WARMUP", "run"]

WARMUP = 3
"""Unrecorded solves per solver and scenario before the timed ones."""

SOLVERS = ("exact cold", "exact reused", "SLSQP", "COBYLA")
"""The solvers of the suite, in the order they take turns."""


def _solvers() -> dict[str, Callable[[Any, Any], Any]]:
    from cstr.solver import exact, iterative

    return {
        "exact cold": lambda p, q: exact.solve(p, reuse=False),
        "exact reused": lambda p, q: exact.solve(p),
        "SLSQP": lambda p, q: iterative.solve(p, solver="quaternions"),
        "COBYLA": lambda p, q: iterative.solve(q, solver="quaternions"),
    }


def run(
    samples: int,
    seed: int = 0,
    *,
    on_step: Step | None = None,
    max_seconds: float | None = None,
    tasks_dir: str | Path | None = None,
) -> dict[str, Any]:
    """Run the Table 4.5 suite.

    Args:
        samples: timed solves per solver and scenario.
        seed: seed of the random initial poses.
        on_step: called as ``on_step(done, total)`` after each start.
        max_seconds: stop a scenario's sampling after this long (s); None: no limit.
        tasks_dir: the ``tasks/`` folder.

    Returns:
        The suite's report: ``table``, ``columns``, ``rows`` (one per scenario;
        time cells are :func:`~cstr.solver.bench.stats.summarize` dicts in ms),
        ``skipped``, ``notes`` and ``raw`` (per scenario and solver: every time
        in ms and every status).
    """
    base = Path(tasks_dir) if tasks_dir is not None else TASKS_DIR
    solvers = _solvers()
    progress = Progress(len(TABLE_4_5) * samples, on_step)
    rows, raw, skipped = [], {}, []
    for spec in TABLE_4_5:
        path = base / TABLE_4_5_FILES[spec.key]
        if not path.is_file():
            skipped.append(f"Table 4.5 {spec.label}: no task file {path.name} (skipped)")
            progress.done += samples
            continue
        n = samples + WARMUP
        slsqp = random_starts(path, n, seed, algorithm="slsqp")
        cobyla = random_starts(path, n, seed, algorithm="cobyla")
        times: dict[str, list[float]] = {s: [] for s in SOLVERS}
        status: dict[str, list[str]] = {s: [] for s in SOLVERS}
        dof = None
        for block in sample_blocks(n, WARMUP, max_seconds, progress.step):
            for name, fn in solvers.items():
                for k in block:
                    solution, dt = timed(fn, slsqp[k], cobyla[k])
                    if k >= WARMUP:
                        times[name].append(dt)
                        status[name].append(solution.status)
                    if name == "exact cold" and dof is None and solution.status == "solved":
                        dof = solution.dof
        progress.done += samples - len(times["SLSQP"])
        progress.report()
        cells = {name: summarize(times[name]) for name in SOLVERS}
        solved = {
            name: 100.0 * status[name].count("solved") / max(len(status[name]), 1)
            for name in SOLVERS
        }
        rows.append(
            {
                "scenario": spec.label,
                "task": path.name,
                "constraints": spec.constraints,
                "DoF": dof,
                "exact cold (ms)": cells["exact cold"],
                "exact reused (ms)": cells["exact reused"],
                "thesis exact (ms)": spec.exact,
                "SLSQP (ms)": cells["SLSQP"],
                "COBYLA (ms)": cells["COBYLA"],
                "thesis iterative (ms)": spec.iterative,
                "thesis hybrid (ms)": spec.hybrid,
                "SLSQP ÷ exact reused": ratio(cells["SLSQP"], cells["exact reused"]),
                "thesis iterative ÷ exact": ratio(spec.iterative, spec.exact),
                "solved % (SLSQP/COBYLA)": f"{solved['SLSQP']:.0f} / {solved['COBYLA']:.0f}",
            }
        )
        raw[spec.key] = {
            name: {"times_ms": [t * 1e3 for t in times[name]], "status": status[name]}
            for name in SOLVERS
        }
    columns = list(rows[0]) if rows else ["scenario"]
    return {
        "suite": "exact",
        "table": "Table 4.5",
        "title": "Solving geometric constraints in operational space (per solve)",
        "samples": samples,
        "columns": columns,
        "rows": rows,
        "skipped": skipped,
        "notes": [
            "Time cells: median (p25-p75) in ms per solve from random initial poses "
            "(uniform rotation, position in [-1, 1]^3 m); the solvers take turns in blocks of "
            f"{BLOCK} starts (each solves a block in a row).",
            "Ratios: of medians measured in this run (ours), of the thesis' means (thesis).",
            "Iterative solver: quaternions; thesis figures are mean ± spread, C++ on an "
            "i7-6700K (Section 4.7.2).",
        ],
        "raw": raw,
    }
