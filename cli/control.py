"""``cstr control``: run the real-time constraint controller on a task and report each tick.

Exit code 0 when every tick kept the priority-1 constraints, 1 when some tick
did not (the run is still reported and written), 2 for invalid input.
Deadline misses are reported, not an error: the solve times depend on the
machine.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from cstr.cli.options import allow_outside_files_option, output_option, seed_option, task_argument

if TYPE_CHECKING:
    from cstr.schemas.loader import LoadedTask
    from cstr.solver.robot.controller import ControlReport, ControlRun

__all__ = ["control", "run_to_dict", "report_to_dict", "render_report", "RUN_WRITERS"]

RUN_WRITERS = (".json", ".mcap")
"""Extensions ``-o`` accepts: the run file (every tick) or a Foxglove recording."""


def _num(x: float) -> float | None:
    """A JSON number, or null for inf/nan."""
    return float(x) if math.isfinite(x) else None


def report_to_dict(report: ControlReport) -> dict[str, Any]:
    """The run's report as JSON-ready values (times in ms)."""
    return {
        "ticks": report.ticks,
        "rate": report.rate,
        "period_ms": 1e3 * report.period,
        "duration": report.duration,
        "solver": report.solver,
        "deadline_misses": report.deadline_misses,
        "median_solve_ms": 1e3 * report.median_solve_time,
        "p95_solve_ms": 1e3 * report.p95_solve_time,
        "worst_solve_ms": 1e3 * report.worst_solve_time,
        "worst_violation": {str(p): v for p, v in report.worst_violation.items()},
        "violated_ticks": {str(p): v for p, v in report.violated_ticks.items()},
        "min_distance": _num(report.min_distance),
        "distances": {
            n: {"min": _num(d), "required": _num(m)} for n, (d, m) in report.distances.items()
        },
        "max_velocity_share": report.max_velocity_share,
        "statuses": dict(report.statuses),
        "notes": list(report.notes),
    }


def run_to_dict(run: ControlRun, task_file: Path | None = None) -> dict[str, Any]:
    """Every tick of a run as JSON-ready values (the ``-o run.json`` file).

    Keys: ``task``, ``report`` (:func:`report_to_dict`), ``joints``, ``start``,
    ``initial``, ``settled``, ``velocity_limits``, ``tools``, ``obstacles``,
    ``constraints`` (name, kind, index, type, priority, unit of each recorded
    constraint) and ``ticks``: per tick ``t``, ``configuration``,
    ``solve_ms``, ``status``, ``min_distance`` (null without obstacles),
    ``residuals`` and ``satisfied`` (one per constraint), ``tools`` and
    ``obstacles`` (name -> 4x4 world pose), and with a reference
    ``reference`` (pose) and ``reference_error`` ([m, rad]).
    """
    ticks = []
    for k, t in enumerate(run.times):
        tick: dict[str, Any] = {
            "t": float(t),
            "configuration": run.configurations[k].tolist(),
            "solve_ms": float(1e3 * run.solve_times[k]),
            "status": run.statuses[k],
            "min_distance": _num(run.min_distance[k]),
            "residuals": run.residuals[k].tolist(),
            "satisfied": run.satisfied[k].tolist(),
            "tools": {n: run.tool_poses[k, m].tolist() for m, n in enumerate(run.tool_names)},
            "obstacles": {
                n: run.obstacle_poses[k, o].tolist() for o, n in enumerate(run.obstacle_names)
            },
        }
        if run.reference_poses is not None and run.reference_error is not None:
            tick["reference"] = run.reference_poses[k].tolist()
            tick["reference_error"] = run.reference_error[k].tolist()
        ticks.append(tick)
    return {
        "task": str(task_file) if task_file is not None else None,
        "report": report_to_dict(run.report),
        "joints": list(run.joint_names),
        "start": run.start.tolist(),
        "initial": run.initial.tolist(),
        "settled": run.settled,
        "velocity_limits": run.velocity_limits.tolist(),
        "tools": list(run.tool_names),
        "obstacles": list(run.obstacle_names),
        "constraints": [r._asdict() for r in run.rows],
        "ticks": ticks,
    }


def render_report(report: ControlReport) -> None:
    """Print the report table to stdout (rich)."""
    from rich import box
    from rich.console import Console
    from rich.table import Table

    console = Console(highlight=False, markup=False)
    table = Table(title="control run", box=box.SIMPLE_HEAD, pad_edge=False)
    table.add_column("quantity", no_wrap=True)
    table.add_column("value", no_wrap=True)
    ms = 1e3
    lines: list[tuple[str, str]] = [
        ("solver", report.solver),
        ("ticks", f"{report.ticks} at {report.rate:g} Hz ({ms * report.period:.3g} ms period)"),
        ("duration", f"{report.duration:g} s"),
        ("deadline misses", f"{report.deadline_misses} of {report.ticks}"),
        ("solve time median", f"{ms * report.median_solve_time:.3g} ms"),
        ("solve time 95th percentile", f"{ms * report.p95_solve_time:.3g} ms"),
        ("solve time worst", f"{ms * report.worst_solve_time:.3g} ms"),
    ]
    for p, v in report.worst_violation.items():
        bad = report.violated_ticks.get(p, 0)
        lines.append((f"worst violation, priority {p}", f"{v:.3g} ({bad} ticks violated)"))
    for name, (least, need) in report.distances.items():
        lines.append((f"minimum distance, {name}", f"{least:.4g} m (required {need:.4g} m)"))
    lines.append(("largest joint speed", f"{100 * report.max_velocity_share:.1f} % of the limit"))
    lines.append(("statuses", ", ".join(f"{s}: {c}" for s, c in report.statuses.items())))
    for name, value in lines:
        table.add_row(name, value)
    console.print(table)
    for note in report.notes:
        console.print(f"note: {note}")


def _write(path: Path, run: ControlRun, loaded: LoadedTask, data: Mapping[str, Any]) -> None:
    from cstr.cli.writers import write_json, write_output

    if path.suffix.lower() == ".json":
        write_output(path, lambda: write_json(path, data, loaded))
    else:
        from cstr.cli.robot_mcap import write_run

        write_output(path, lambda: write_run(path, run, loaded))


@click.command()
@task_argument
@click.option("--rate", type=float, default=None, help="Control rate in Hz (default: the task's).")
@click.option("--duration", type=float, default=None, help="Run length in s (default: the task's).")
@click.option(
    "--solver",
    type=click.Choice(["quaternions", "axis-angles", "hybrid"]),
    default=None,
    help="Solver of each tick instead of the task's.",
)
@seed_option
@click.option(
    "--max-time",
    type=float,
    default=None,
    help="Time limit of each NLopt run of a tick in s (default: half the period).",
)
@click.option(
    "--lookahead/--no-lookahead",
    default=None,
    help="Read the obstacles' timelines ahead and move early to a clear part of the "
    "solution set (default: when the task leaves at most one joint DoF).",
)
@output_option("the run", ".json (every tick) or .mcap (Foxglove)")
@allow_outside_files_option
def control(
    task_file: Path,
    rate: float | None,
    duration: float | None,
    solver: str | None,
    seed: int | None,
    max_time: float | None,
    lookahead: bool | None,
    outputs: tuple[Path, ...],
    allow_outside_files: bool,
) -> None:
    """Run the constraint-based controller on TASK and report every tick.

    Each tick re-solves the task at time t (obstacles on their timelines,
    the reference pose), warm-started from the previous configuration and
    within the joint velocity limits of one period. Exit code 0 when every
    tick kept the priority-1 constraints, 1 when some did not, 2 for invalid
    input.
    """
    from cstr.cli.validate import echo_warnings
    from cstr.cli.writers import check_outputs
    from cstr.schemas.loader import load_task
    from cstr.solver.errors import InputError
    from cstr.solver.robot.controller import run_controller

    check_outputs(outputs, [task_file], RUN_WRITERS)
    for name, value in (("--rate", rate), ("--duration", duration), ("--max-time", max_time)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise click.BadParameter(f"expected a positive number, got {value:g}", param_hint=name)
    loaded = load_task(task_file, allow_outside_files=allow_outside_files)
    echo_warnings(str(task_file), loaded.warnings)
    if not loaded.task.robots:
        raise InputError(f"{task_file}: cstr control needs a task with robots (key 'robots')")
    run = run_controller(loaded, rate, duration, solver, seed, max_time, lookahead)
    data = run_to_dict(run, task_file)
    for path in outputs:
        _write(path, run, loaded, data)
    render_report(run.report)
    levels = run.report.violated_ticks
    top = min(levels, default=None)
    if top is not None and levels[top]:
        p, n = top, levels[top]
        click.echo(
            f"priority-{p} constraints violated at {n} of {run.report.ticks} ticks "
            f"(worst {run.report.worst_violation[p]:.3g})",
            err=True,
        )
        raise click.exceptions.Exit(1)
