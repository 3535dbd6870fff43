"""Suites ``environment`` (thesis Table 4.6) and ``convergence`` (Table 4.7), in joint space.

Both draw ``samples`` start configurations uniformly within the joint limits
(one ``default_rng(seed)`` per scenario) and solve the scenario's task from
each (:meth:`ConfigurationProblem.advanced`: velocity limits and goals that
follow the start refer to it). Obstacles with a timeline are moved along it,
sample ``k`` of ``N`` at ``t = end k / (N - 1)`` (the thesis moves the colliding
object along a predefined trajectory, Section 4.7.2.1). The solvers take
turns block by block (:func:`~cstr.solver.bench.stats.sample_blocks` of
:data:`ROBOT_BLOCK` starts, as the exact suite): all see the same machine
load, while each solves a block of starts in a row, as a loop of one solver
does, instead of finding its caches emptied by the other solvers at every
start (a 0.15 ms hybrid solve right after a 20 ms SLSQP solve takes 0.35 ms).
Each is warmed up on starts that are not recorded.

- ``environment``: the configuration-space solver with SLSQP and with COBYLA
  and the hybrid solver (SLSQP stage). Scenarios with a collision entry are
  also split like the thesis: "obstacle far" samples, whose least distance at
  the solution is more than :data:`ACTIVE_MARGIN` above the entry's ``min``,
  and "collision active" samples, the others. A scenario whose obstacles
  have a timeline is a tracking run instead of random starts (the thesis
  moves the colliding object along a predefined trajectory and re-solves,
  Section 4.7.2.1, Fig. 4.22): each solver starts from the task's start
  configuration (moved onto the task first, as the controller settles it)
  and then from its own previous solution, with the obstacles at sample
  ``k``'s time, as a controller does tick by tick.
- ``convergence``: the configuration-space solver (SLSQP) and the hybrid
  solver; convergence is the share of starts whose solution is ``solved``
  (every priority-1 constraint within its tolerance), the runtime the mean
  over all starts, as in the thesis.

A sample's time is the solver's runtime to its configuration, status and
per-constraint residuals (what thesis Section 4.7.2.2 times per solution,
exact stage and inverse kinematics included); the result's local DoF rank and nullspace
descriptions, which ``cstr solve`` adds once to the result it writes, are
left out (``details=False``), for every solver alike. As the controller
does before its loop, the heap built before a scenario's samples (models,
task, starts) is frozen (``gc.freeze``): the collector's passes during the
solves do not traverse it.
"""

from __future__ import annotations

import gc
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from cstr.solver.bench.scenarios import RobotScenario, find_robot_scenarios, load_robot_problem
from cstr.solver.bench.stats import (
    Progress,
    Step,
    ratio,
    sample_blocks,
    summarize,
    timed,
)

__all__ = ["ACTIVE_MARGIN", "WARMUP", "run_environment", "run_convergence", "merge"]

ACTIVE_MARGIN = 1e-3
"""m: a collision constraint is active at a solution whose least distance is within this of min."""

WARMUP = 1
"""Unrecorded solves per solver and scenario before the timed ones."""

ROBOT_BLOCK = 100
"""Starts per block of turns (:func:`sample_blocks`): a random-start SLSQP solve takes tens of
ms, after which the first solve of the next solver's block finds its caches cold."""

_RUNTIME_NOTE = (
    f"The solvers take turns in blocks of {ROBOT_BLOCK} starts (each solves a block in a row). "
    "Times are solver runtime to the configuration, status and residuals; the result's DoF "
    "rank and nullspaces (which cstr solve adds once per result) are not computed. The "
    "heap built before a scenario's samples is frozen (gc.freeze), as cstr control does "
    "before its loop."
)


def _collision_slack(task: Any, solution: Any) -> float | None:
    """Least ``distance - min`` over the collision entries at the solution (m); None: none."""
    slack = None
    for report in solution.environment:
        if report.type != "collision":
            continue
        minimum = task.environment[report.index].min or 0.0
        s = float(report.value) - float(minimum)
        slack = s if slack is None else min(slack, s)
    return slack


def _starts(cp: Any, task: Any, n: int, seed: int) -> list[tuple[np.ndarray, dict]]:
    """``n`` (start configuration, obstacle poses) pairs of a scenario."""
    from cstr.solver.robot.timeline import PoseTimeline

    lower, upper = cp.limits if cp.limits is not None else (cp.lower, cp.upper)
    rng = np.random.default_rng(seed)
    qs = [rng.uniform(lower, upper) for _ in range(n)]
    timelines = {o.name: PoseTimeline.from_keys(o.timeline) for o in task.obstacles if o.timeline}
    out = []
    for k, q in enumerate(qs):
        poses = {}
        for name, line in timelines.items():
            poses[name] = line.pose(line.end * k / max(n - 1, 1))
        out.append((q, poses))
    return out


def _configuration(solution: Any) -> np.ndarray:
    """(n,) scene joint vector of a joint-space solution (its robots in scene order)."""
    return np.concatenate([np.asarray(r.configuration, dtype=float) for r in solution.robots])


def _settled_starts(
    cp: Any, poses: dict, solvers: dict[str, Callable[[Any, int], Any]], seed: int
) -> dict[str, np.ndarray]:
    """Every solver's first start of a tracking run: the task's start, moved onto the task.

    One untimed hybrid solve at the first obstacle poses, as the controller
    settles a start that violates the task; the task's start configuration
    itself when that solve does not succeed.
    """
    from cstr.solver.robot.hybrid import solve as solve_hybrid

    q0 = np.array(cp.start, dtype=float)
    solution = solve_hybrid(cp.advanced(q0, poses), seed_value=seed)
    if solution.status == "solved" and solution.robots:
        q0 = _configuration(solution)
    return {name: q0.copy() for name in solvers}


def _run_scenario(
    scenario: RobotScenario,
    solvers: dict[str, Callable[[Any, int], Any]],
    samples: int,
    seed: int,
    max_seconds: float | None,
    tick: Callable[[], None],
    solve_max_time: float | None = None,
    tracking: bool = False,
) -> dict[str, Any]:
    """Time every solver on the scenario's starts; raw per-sample figures.

    ``solve_max_time`` (s) replaces the task's ``max-time`` (the time limit of
    each NLopt run of a solve) when given. ``tracking``: when the scenario's
    obstacles have timelines, every solver starts from the task's start
    configuration and then from its own previous solution (module docstring).
    """
    task, cp = load_robot_problem(scenario.path)
    if solve_max_time is not None:
        params = {**(cp.problem.params or {}), "max-time": float(solve_max_time)}
        cp = cp._replace(problem=cp.problem._replace(params=params))
    n = samples + WARMUP
    starts = _starts(cp, task, n, seed)
    tracking = tracking and any(o.timeline for o in task.obstacles) and cp.start is not None
    previous = _settled_starts(cp, starts[0][1], solvers, seed) if tracking else {}
    raw: dict[str, Any] = {
        name: {"times_ms": [], "status": [], "collision_slack_m": []} for name in solvers
    }
    gc.freeze()  # as the controller's loop: collections in the solves skip the loaded models
    try:
        for block in sample_blocks(len(starts), WARMUP, max_seconds, tick, ROBOT_BLOCK):
            for name, fn in solvers.items():
                for k in block:
                    # advanced() moves the shared terms: once per solve, right before it
                    q0 = previous[name] if tracking else starts[k][0]
                    solution, dt = timed(fn, cp.advanced(q0, starts[k][1]), seed + k)
                    if tracking and solution.robots:
                        previous[name] = _configuration(solution)
                    if k < WARMUP:
                        continue
                    raw[name]["times_ms"].append(dt * 1e3)
                    raw[name]["status"].append(solution.status)
                    raw[name]["collision_slack_m"].append(_collision_slack(task, solution))
    finally:
        gc.unfreeze()
    dims = int(sum(r.term.size for r in cp.rows))
    levels = len({r.priority for r in cp.rows} | {g.priority for g in cp.goals})
    collision = any(e.type == "collision" for e in task.environment)
    return {
        "task": str(scenario.path.name),
        "fallback": scenario.fallback,
        "dimensions": dims,
        "levels": levels,
        "collision": collision,
        "tracking": tracking,
        "solvers": raw,
    }


def _solver_functions(algorithms: dict[str, str | None]) -> dict[str, Callable[[Any, int], Any]]:
    """Name -> ``fn(cp, seed)``: the configuration-space solver per algorithm, or the hybrid.

    Each returns the solution without its DoF rank and nullspaces (module docstring).
    """
    from cstr.solver.robot.configuration import solve as solve_configuration
    from cstr.solver.robot.hybrid import solve as solve_hybrid

    def configuration(algorithm: str) -> Callable[[Any, int], Any]:
        def fn(cp: Any, s: int) -> Any:
            params = {**(cp.problem.params or {}), "algorithm": algorithm}
            cp = cp._replace(problem=cp.problem._replace(params=params))
            return solve_configuration(cp, details=False)

        return fn

    def hybrid(cp: Any, s: int) -> Any:
        return solve_hybrid(cp, seed_value=s, details=False)

    return {name: configuration(a) if a else hybrid for name, a in algorithms.items()}


def _solved(raw: dict[str, Any]) -> float:
    status = raw["status"]
    return 100.0 * status.count("solved") / len(status) if status else 0.0


def _subset(raw: dict[str, Any], active: bool) -> dict[str, Any]:
    """Summary of the samples whose collision constraint is (not) active at the solution."""
    picked = [
        t
        for t, s in zip(raw["times_ms"], raw["collision_slack_m"], strict=True)
        if s is not None and (s <= ACTIVE_MARGIN) == active
    ]
    return summarize(np.asarray(picked) * 1e-3)


def _weight(scenario: RobotScenario, tracking: bool) -> float:
    """Expected work of a scenario's samples, for splitting a suite into parts.

    A random-start sample costs about its constraint rows times its priority
    levels (each level is one NLopt run over every row); a tracking sample
    starts next to its solution and counts as one row.
    """
    task, cp = load_robot_problem(scenario.path)
    if tracking and any(o.timeline for o in task.obstacles) and cp.start is not None:
        return 1.0
    rows = sum(r.term.size for r in cp.rows)
    levels = len({r.priority for r in cp.rows} | {g.priority for g in cp.goals})
    return float(max(rows, 1) * max(levels, 1))


def _part(
    scenarios: list[RobotScenario], index: int, count: int, tracking: bool
) -> list[RobotScenario]:
    """Part ``index`` of ``count`` parts of about equal expected work, in table order.

    Longest first, each scenario goes to the part with the least work so far
    (ties to the lower index), so the parts of one suite finish near together.
    """
    weights = [_weight(s, tracking) for s in scenarios]
    load = [0.0] * count
    owner = [0] * len(scenarios)
    for i in sorted(range(len(scenarios)), key=lambda i: (-weights[i], i)):
        owner[i] = min(range(count), key=lambda k: (load[k], k))
        load[owner[i]] += weights[i]
    return [s for s, k in zip(scenarios, owner, strict=True) if k == index]


def _loop(
    table: str,
    algorithms: dict[str, str | None],
    samples: int,
    seed: int,
    on_step: Step | None,
    max_seconds: float | None,
    tasks_dir: str | Path | None,
    solve_max_time: float | None,
    tracking: bool = False,
    part: tuple[int, int] | None = None,
) -> tuple[list[tuple[RobotScenario, dict]], list[str]]:
    """Measure the scenarios of ``table`` (or of one ``part`` of them); results, skip lines."""
    scenarios, skipped = find_robot_scenarios(table, tasks_dir)
    if part is not None:  # part 0 carries the skip lines
        index, count = part
        scenarios, skipped = _part(scenarios, index, count, tracking), skipped if index == 0 else []
    solvers = _solver_functions(algorithms)
    progress = Progress(max(len(scenarios) * samples, 1), on_step)
    results = []
    for index, scenario in enumerate(scenarios):
        results.append(
            (
                scenario,
                _run_scenario(
                    scenario,
                    solvers,
                    samples,
                    seed,
                    max_seconds,
                    progress.step,
                    solve_max_time,
                    tracking,
                ),
            )
        )
        progress.done = (index + 1) * samples
        progress.report()
    return results, skipped


def run_environment(
    samples: int,
    seed: int = 0,
    *,
    on_step: Step | None = None,
    max_seconds: float | None = None,
    tasks_dir: str | Path | None = None,
    solve_max_time: float | None = None,
    part: tuple[int, int] | None = None,
) -> dict[str, Any]:
    """Run the Table 4.6 suite (arguments as :func:`cstr.solver.bench.exact_suite.run`).

    ``part=(i, n)`` measures part ``i`` of ``n`` parts of about equal expected
    work only (:func:`_part`); :func:`merge` joins the parts' reports into the
    whole table.
    """
    algorithms = {"SLSQP": "slsqp", "COBYLA": "cobyla", "hybrid": None}
    results, skipped = _loop(
        "4.6",
        algorithms,
        samples,
        seed,
        on_step,
        max_seconds,
        tasks_dir,
        solve_max_time,
        True,
        part,
    )
    return _environment_report(results, skipped, samples)


def _environment_report(
    results: list[tuple[RobotScenario, dict]], skipped: list[str], samples: int
) -> dict[str, Any]:
    """The Table 4.6 report of measured scenarios."""
    algorithms = ("SLSQP", "COBYLA", "hybrid")
    rows, raw = [], {}
    for scenario, result in results:
        r, s = scenario.row, result["solvers"]
        label = scenario.label + (f" ({result['task']})" if scenario.fallback else "")
        cells = {name: summarize(np.asarray(s[name]["times_ms"]) * 1e-3) for name in algorithms}
        rows.append(
            {
                "scenario": label,
                "rows / levels": f"{result['dimensions']} / {result['levels']}",
                "thesis dims / levels": f"{r.dimensions} / {r.levels}" if r else None,
                "COBYLA (ms)": cells["COBYLA"],
                "thesis COBYLA (ms)": r.cobyla if r else None,
                "SLSQP (ms)": cells["SLSQP"],
                "thesis SLSQP (ms)": r.slsqp if r else None,
                "hybrid (ms)": cells["hybrid"],
                "thesis hybrid (ms)": r.hybrid if r else None,
                "SLSQP ÷ hybrid": ratio(cells["SLSQP"], cells["hybrid"]),
                "thesis SLSQP ÷ hybrid": ratio(r.slsqp, r.hybrid) if r else None,
                "solved % (C/S/H)": " / ".join(
                    f"{_solved(s[name]):.0f}" for name in ("COBYLA", "SLSQP", "hybrid")
                ),
            }
        )
        if result["collision"]:
            for active, what in ((False, "obstacle far"), (True, "collision active")):
                split = {name: _subset(s[name], active) for name in ("COBYLA", "SLSQP", "hybrid")}
                rows.append(
                    {
                        "scenario": f"{scenario.label}: {what}",
                        "rows / levels": None,
                        "thesis dims / levels": None,
                        "COBYLA (ms)": split["COBYLA"],
                        "thesis COBYLA (ms)": None,
                        "SLSQP (ms)": split["SLSQP"],
                        "thesis SLSQP (ms)": None,
                        "hybrid (ms)": split["hybrid"],
                        "thesis hybrid (ms)": None,
                        "SLSQP ÷ hybrid": ratio(split["SLSQP"], split["hybrid"]),
                        "thesis SLSQP ÷ hybrid": None,
                        "solved % (C/S/H)": "n = "
                        + " / ".join(str(split[k]["n"]) for k in ("COBYLA", "SLSQP", "hybrid")),
                    }
                )
        raw[scenario.label] = result
    return {
        "suite": "environment",
        "table": "Table 4.6",
        "title": "Geometric constraints with environment constraints and goals (joint space)",
        "samples": samples,
        "columns": list(rows[0]) if rows else ["scenario"],
        "rows": rows,
        "skipped": skipped,
        "notes": [
            "Time cells: median (p25-p75) in ms per solve from random start configurations "
            "(uniform within the joint limits).",
            _RUNTIME_NOTE,
            "Scenarios with a moving obstacle (the collision ones) are tracking runs instead, as "
            "the thesis' (Section 4.7.2.1): sample k puts the obstacle at k/(n-1) of its "
            "timeline, and each solver starts from its own previous solution (the first from "
            "the task's start configuration moved onto the task by one untimed hybrid solve).",
            "Ratios: of medians measured in this run (ours), of the thesis' means (thesis).",
            "'rows' counts our constraint rows (geometric + environment); the thesis counts "
            "constraint dimensions. Our hybrid runs SLSQP after the seed; the thesis' hybrid "
            "column used COBYLA.",
            f"Collision scenarios: 'obstacle far' samples end more than {ACTIVE_MARGIN * 1e3:g} mm "
            "above the collision min, 'collision active' ones within it (each solver's own "
            "solutions; n per solver in the last column).",
            "A row named after a bundled example file stands in for its missing table46_ file.",
            "Pick-Place + Manipulability: random start configurations with the object held as "
            "the task gives it; the thesis drew random object poses on the table instead.",
        ],
        "raw": raw,
    }


def run_convergence(
    samples: int,
    seed: int = 0,
    *,
    on_step: Step | None = None,
    max_seconds: float | None = None,
    tasks_dir: str | Path | None = None,
    solve_max_time: float | None = None,
    part: tuple[int, int] | None = None,
) -> dict[str, Any]:
    """Run the Table 4.7 suite (arguments as :func:`run_environment`)."""
    algorithms = {"iterative": "slsqp", "hybrid": None}
    results, skipped = _loop(
        "4.7",
        algorithms,
        samples,
        seed,
        on_step,
        max_seconds,
        tasks_dir,
        solve_max_time,
        part=part,
    )
    return _convergence_report(results, skipped, samples)


def _convergence_report(
    results: list[tuple[RobotScenario, dict]], skipped: list[str], samples: int
) -> dict[str, Any]:
    """The Table 4.7 report of measured scenarios."""
    rows, raw = [], {}
    for scenario, result in results:
        r = scenario.row
        label = scenario.label + (f" ({result['task']})" if scenario.fallback else "")
        means = {
            name: summarize(np.asarray(result["solvers"][name]["times_ms"]) * 1e-3)["mean"]
            for name in ("iterative", "hybrid")
        }
        for name in ("iterative", "hybrid"):
            s = result["solvers"][name]
            cell = summarize(np.asarray(s["times_ms"]) * 1e-3)
            thesis_ms = (r.iterative_ms if name == "iterative" else r.hybrid_ms) if r else None
            rows.append(
                {
                    "scenario": label,
                    "framework": name,
                    "convergence (%)": _solved(s),
                    "thesis convergence (%)": (
                        (r.iterative_convergence if name == "iterative" else r.hybrid_convergence)
                        if r
                        else None
                    ),
                    "mean (ms)": cell["mean"],
                    "median (ms)": cell,
                    "thesis mean (ms)": thesis_ms,
                    "mean ÷ hybrid mean": ratio(means[name], means["hybrid"]),
                    "thesis ÷ hybrid": ratio(thesis_ms, r.hybrid_ms) if r else None,
                    "n": cell["n"],
                }
            )
        raw[scenario.label] = result
    return {
        "suite": "convergence",
        "table": "Table 4.7",
        "title": "Convergence from random start configurations (iterative vs hybrid)",
        "samples": samples,
        "columns": list(rows[0]) if rows else ["scenario"],
        "rows": rows,
        "skipped": skipped,
        "notes": [
            "Convergence: share of starts whose solution is 'solved' (every priority-1 "
            "constraint within tolerance). Runtime: mean over all starts, as the thesis; the "
            "median (p25-p75) beside it. Iterative: configuration-space SLSQP from the start; "
            "hybrid: exact seed + IK, then the same solver.",
            _RUNTIME_NOTE,
            "A row named after a bundled example file stands in for its missing table47_ file.",
        ],
        "raw": raw,
    }


def merge(reports: list[dict[str, Any]], tasks_dir: str | Path | None = None) -> dict[str, Any]:
    """One suite report from the reports of its parts (``part=(i, n)``, ``i = 0 .. n - 1``).

    The scenarios come back in the table's order; the skip lines are part 0's.
    """
    table = reports[0]["table"].removeprefix("Table ")
    raw = {label: result for report in reports for label, result in report["raw"].items()}
    scenarios, _ = find_robot_scenarios(table, tasks_dir)
    results = [(s, raw[s.label]) for s in scenarios if s.label in raw]
    skipped = [line for report in reports for line in report["skipped"]]
    tabulate = _environment_report if table == "4.6" else _convergence_report
    return tabulate(results, skipped, reports[0]["samples"])
