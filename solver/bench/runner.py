"""Run suites of the bench and write the report folder (``cstr bench``, issue 7).

Suites (thesis Chapter 4): ``exact`` (Table 4.5), ``environment`` (Table 4.6),
``convergence`` (Table 4.7), ``frameworks`` (Table 4.8) and ``ik``. Each is
imported when it runs, so listing them is cheap.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

__all__ = ["Suite", "SUITES", "DEFAULT_SUITES", "run_bench"]


class Suite(NamedTuple):
    """A suite: where its ``run`` function is and its default sample count.

    ``default_samples`` keeps ``make bench`` (all default suites) within about
    ten minutes on a shared 2-core machine; ``--samples 10000`` is the thesis'.
    """

    module: str
    function: str
    table: str
    default_samples: int

    def load(self) -> Callable[..., dict[str, Any]]:
        """The suite's run function (imports its module)."""
        return getattr(importlib.import_module(self.module), self.function)


SUITES: dict[str, Suite] = {
    "exact": Suite("cstr.solver.bench.exact_suite", "run", "Table 4.5", 200),
    "environment": Suite("cstr.solver.bench.robot_suites", "run_environment", "Table 4.6", 20),
    "convergence": Suite("cstr.solver.bench.robot_suites", "run_convergence", "Table 4.7", 30),
    "frameworks": Suite("cstr.solver.bench.frameworks_suite", "run", "Table 4.8", 200),
    "ik": Suite("cstr.solver.bench.ik_suite", "run", "IK", 500),
}
"""Suite name -> :class:`Suite`, in report order."""

DEFAULT_SUITES: tuple[str, ...] = tuple(SUITES)
"""The suites ``cstr bench`` runs without arguments."""

Progress = Callable[[str, int, int], None]


def run_bench(
    names: Sequence[str],
    out: str | Path,
    *,
    samples: int | None = None,
    seed: int = 0,
    max_seconds: float | None = None,
    tasks_dir: str | Path | None = None,
    progress: Progress | None = None,
    done: Callable[[dict[str, Any]], None] | None = None,
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Run the suites ``names`` and write ``report.md``, ``report.json`` and plots to ``out``.

    Args:
        names: suite names (keys of :data:`SUITES`), run in this order.
        out: the report folder (created).
        samples: samples per scenario and solver for every suite; each suite's
            default when None.
        seed: seed of every random draw.
        max_seconds: stop sampling a scenario after this many seconds (None: never).
        tasks_dir: the ``tasks/`` folder of the scenario files.
        progress: called as ``progress(suite, done, total)``.
        done: called with each suite's report when it finishes.

    Returns:
        ``(reports, meta)`` as written to ``report.json``.

    Raises:
        InputError: an unknown suite name or a sample count below 1.
    """
    from cstr.solver.bench.machine import machine_info
    from cstr.solver.bench.report import write_json, write_markdown, write_plots
    from cstr.solver.errors import InputError

    unknown = [n for n in names if n not in SUITES]
    if unknown:
        raise InputError(f"unknown suite {unknown[0]!r} (suites: {', '.join(SUITES)})")
    if samples is not None and samples < 1:
        raise InputError(f"--samples must be at least 1, got {samples}")
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    meta: dict[str, Any] = {
        "seed": seed,
        "samples": {},
        "seconds": {},
        "max_seconds": max_seconds,
        "machine": machine_info(),
        "skipped": [],
    }
    reports = []
    for name in names:
        suite = SUITES[name]
        n = samples if samples is not None else suite.default_samples
        began = time.perf_counter()

        def step(k: int, total: int, name: str = name) -> None:
            if progress:
                progress(name, k, total)

        report = suite.load()(n, seed, on_step=step, max_seconds=max_seconds, tasks_dir=tasks_dir)
        meta["samples"][name] = n
        meta["seconds"][name] = time.perf_counter() - began
        reports.append(report)
        if done:
            done(report)
    _, skipped = write_plots(folder, reports)
    meta["skipped"] += skipped
    write_markdown(folder / "report.md", reports, meta)
    write_json(folder / "report.json", reports, meta)
    return reports, meta
