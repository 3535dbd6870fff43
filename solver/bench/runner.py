"""Run suites of the bench and write the report folder (``cstr bench``, issue 7).

Suites (thesis Chapter 4): ``exact`` (Table 4.5), ``environment`` (Table 4.6),
``convergence`` (Table 4.7), ``frameworks`` (Table 4.8) and ``ik``. Each is
imported when it runs, so listing them is cheap.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Callable, Mapping, Sequence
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

    @property
    def joint_space(self) -> bool:
        """Whether the suite's solves are joint-space ones (``solve_max_time`` applies)."""
        return self.function in ("run_environment", "run_convergence")

    @property
    def divisible(self) -> bool:
        """Whether parts of the suite's scenarios can run in separate processes.

        Its run function then takes ``part=(i, n)`` and its module has
        ``merge(reports, tasks_dir)``.
        """
        return self.joint_space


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
    max_seconds: float | Mapping[str, float] | None = None,
    tasks_dir: str | Path | None = None,
    progress: Progress | None = None,
    done: Callable[[dict[str, Any]], None] | None = None,
    solve_max_time: float | None = None,
    jobs: int = 1,
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Run the suites ``names`` and write ``report.md``, ``report.json`` and plots to ``out``.

    Args:
        names: suite names (keys of :data:`SUITES`), run in this order.
        out: the report folder (created).
        samples: samples per scenario and solver for every suite; each suite's
            default when None.
        seed: seed of every random draw.
        max_seconds: stop sampling a scenario after this many seconds (None: never);
            a mapping gives it per suite name (suites not in it: never).
        tasks_dir: the ``tasks/`` folder of the scenario files.
        progress: called as ``progress(suite, done, total)``.
        done: called with each suite's report when it finishes.
        solve_max_time: time limit (s) of each NLopt run in the joint-space
            suites (environment, convergence), replacing the tasks' ``max-time``;
            None: the tasks' own.
        jobs: suites run side by side in this many worker processes (1: in
            this process, one after the other); the joint-space suites are
            split by scenario into ``jobs`` parts. Timings then share the cores.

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
    if jobs < 1:
        raise InputError(f"--jobs must be at least 1, got {jobs}")
    if solve_max_time is not None and not solve_max_time > 0:
        raise InputError(f"--solve-max-time must be positive, got {solve_max_time}")
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    meta: dict[str, Any] = {
        "seed": seed,
        "samples": {},
        "seconds": {},
        "max_seconds": dict(max_seconds) if isinstance(max_seconds, Mapping) else max_seconds,
        "machine": machine_info(),
        "skipped": [],
    }
    plans = [
        _Plan(
            name,
            samples if samples is not None else SUITES[name].default_samples,
            seed,
            max_seconds.get(name) if isinstance(max_seconds, Mapping) else max_seconds,
            tasks_dir,
            solve_max_time,
        )
        for name in names
    ]
    if jobs > 1:
        outcomes = _run_split(plans, jobs, progress, done)
        meta["jobs"] = jobs
    else:
        outcomes = [_run_plan(plan, progress, done) for plan in plans]
    reports = []
    failure: BaseException | None = None
    for plan, outcome in zip(plans, outcomes, strict=True):
        if isinstance(outcome, BaseException):  # a suite that raised (parallel runs)
            meta["skipped"].append(f"suite {plan.name} failed: {type(outcome).__name__}: {outcome}")
            failure = failure or outcome
            continue
        report, seconds = outcome
        meta["samples"][plan.name] = plan.samples
        meta["seconds"][plan.name] = seconds
        reports.append(report)
    if solve_max_time is not None:
        meta["solve_max_time"] = solve_max_time
    _, skipped = write_plots(folder, reports)
    meta["skipped"] += skipped
    write_markdown(folder / "report.md", reports, meta)
    write_json(folder / "report.json", reports, meta)
    if failure is not None:  # the other suites' report is written; the error still surfaces
        raise failure
    return reports, meta


class _Plan(NamedTuple):
    """One suite's run: its name and the arguments of its run function."""

    name: str
    samples: int
    seed: int
    max_seconds: float | None
    tasks_dir: str | Path | None
    solve_max_time: float | None
    part: tuple[int, int] | None = None  # (i, n): part i of n (robot_suites._part)


def _run_plan(
    plan: _Plan,
    progress: Progress | None,
    done: Callable[[dict[str, Any]], None] | None = None,
) -> tuple[dict[str, Any], float]:
    """Run one suite; its report and wall time (s)."""
    suite = SUITES[plan.name]
    began = time.perf_counter()

    def step(k: int, total: int) -> None:
        if progress:
            progress(plan.name, k, total)

    options: dict[str, Any] = {}
    if suite.joint_space and plan.solve_max_time is not None:
        options["solve_max_time"] = plan.solve_max_time
    if plan.part is not None:
        options["part"] = plan.part
    report = suite.load()(
        plan.samples,
        plan.seed,
        on_step=step,
        max_seconds=plan.max_seconds,
        tasks_dir=plan.tasks_dir,
        **options,
    )
    if done:
        done(report)
    return report, time.perf_counter() - began


def _worker(plan: _Plan, queue: Any) -> tuple[dict[str, Any], float]:
    """A worker process's suite run; progress goes through ``queue``."""
    part = plan.part[0] if plan.part is not None else 0

    def forward(name: str, k: int, total: int) -> None:
        queue.put((name, part, k, total))

    return _run_plan(plan, forward)


Outcome = tuple[dict[str, Any], float] | BaseException


def _run_split(
    plans: list[_Plan],
    jobs: int,
    progress: Progress | None,
    done: Callable[[dict[str, Any]], None] | None,
) -> list[Outcome]:
    """Run the plans in ``jobs`` processes, divisible suites in ``jobs`` parts; joined.

    A suite run in parts gets the merged report of its parts and the longest
    part's wall time; when a part raises, the suite's outcome is that error.
    """
    parts: list[_Plan] = []
    owner: list[int] = []
    for i, plan in enumerate(plans):
        pieces = jobs if SUITES[plan.name].divisible else 1
        for k in range(pieces):
            parts.append(plan._replace(part=(k, pieces)) if pieces > 1 else plan)
            owner.append(i)

    def finished(report: dict[str, Any]) -> None:  # a part's report waits for the others
        if done and not SUITES[report["suite"]].divisible:
            done(report)

    outcomes = _run_parallel(parts, jobs, progress, finished)
    joined: list[Outcome] = []
    for i, plan in enumerate(plans):
        mine = [o for o, j in zip(outcomes, owner, strict=True) if j == i]
        errors = [o for o in mine if isinstance(o, BaseException)]
        if errors:
            joined.append(errors[0])
            continue
        if len(mine) == 1:
            joined.append(mine[0])
        else:
            module = importlib.import_module(SUITES[plan.name].module)
            report = module.merge([o[0] for o in mine], plan.tasks_dir)
            joined.append((report, max(o[1] for o in mine)))
        if done and SUITES[plan.name].divisible:
            done(joined[-1][0])
    return joined


def _run_parallel(
    plans: list[_Plan],
    jobs: int,
    progress: Progress | None,
    done: Callable[[dict[str, Any]], None] | None,
) -> list[tuple[dict[str, Any], float] | BaseException]:
    """Run the plans in ``jobs`` worker processes (spawned); results in plan order.

    A suite that raises gives its exception in its place, and the others run on.

    The longest suites (by default sample count times a rough cost) start
    first so that the processes finish at about the same time.
    """
    import multiprocessing
    import queue as queues
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    context = multiprocessing.get_context("spawn")
    manager = context.Manager()
    channel = manager.Queue()
    order = sorted(
        range(len(plans)),
        key=lambda i: -_COST.get(plans[i].name, 1.0) / (plans[i].part or (0, 1))[1],
    )
    results: dict[int, tuple[dict[str, Any], float] | BaseException] = {}
    counts: dict[str, dict[int, tuple[int, int]]] = {}  # suite -> part -> (done, total)
    try:
        with ProcessPoolExecutor(max_workers=jobs, mp_context=context) as pool:
            futures = {pool.submit(_worker, plans[i], channel): i for i in order}
            pending = set(futures)
            while pending:
                finished, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                while True:
                    try:
                        name, part, k, total = channel.get_nowait()
                    except queues.Empty:
                        break
                    counts.setdefault(name, {})[part] = (k, total)
                    if progress:  # a suite in parts: the sum of its parts
                        mine = counts[name].values()
                        progress(name, sum(d for d, _ in mine), sum(t for _, t in mine))
                for future in finished:
                    error = future.exception()
                    if error is not None:  # the others go on; run_bench raises after the report
                        results[futures[future]] = error
                        continue
                    results[futures[future]] = future.result()
                    if done:
                        done(results[futures[future]][0])
    finally:
        manager.shutdown()
    return [results[i] for i in range(len(plans))]


_COST = {"environment": 5.0, "convergence": 3.0, "exact": 2.0, "ik": 1.0, "frameworks": 0.5}
"""Rough relative wall time of the suites (scheduling order of :func:`_run_parallel`)."""
