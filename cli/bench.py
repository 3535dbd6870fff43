"""``cstr bench``: rerun the thesis' evaluation tables (Chapter 4) beside the peers."""

from __future__ import annotations

from typing import Any

import click

__all__ = ["bench"]


def _print_tables(reports: list[dict[str, Any]]) -> None:
    from rich.console import Console
    from rich.table import Table

    from cstr.solver.bench.report import format_cell

    console = Console()
    console = Console(width=max(console.width, 200))  # wide tables fold less; report.md has them
    for report in reports:
        table = Table(title=f"{report['table']}: {report['title']}", title_justify="left")
        for column in report["columns"]:
            table.add_column(column, overflow="fold")
        for row in report["rows"]:
            table.add_row(*(format_cell(row.get(c)) for c in report["columns"]))
        console.print(table)
        for line in report.get("skipped", []):
            console.print(f"skipped: {line}", highlight=False)


def _max_seconds(values: tuple[str, ...], suites: Any) -> float | dict[str, float] | None:
    """``--max-time`` values: one number for every suite, or ``SUITE=S`` entries."""
    if not values:
        return None
    every: float | None = None
    per: dict[str, float] = {}
    for value in values:
        name, _, number = value.rpartition("=")
        try:
            seconds = float(number)
        except ValueError:
            raise click.BadParameter(
                f"expected S or SUITE=S with S in seconds, got {value!r}", param_hint="'--max-time'"
            ) from None
        if not seconds > 0:
            raise click.BadParameter(f"must be positive, got {value!r}", param_hint="'--max-time'")
        if not name:
            every = seconds
        elif name in suites:
            per[name] = seconds
        else:
            raise click.BadParameter(
                f"unknown suite {name!r} (suites: {', '.join(suites)})", param_hint="'--max-time'"
            )
    if not per:
        return every
    if every is not None:
        per = {name: per.get(name, every) for name in suites}
    return per


@click.command()
@click.argument("suites", nargs=-1, metavar="[SUITE]...")
@click.option(
    "--samples",
    type=int,
    default=None,
    help="Samples per scenario and solver for every suite (default: each suite's own, sized "
    "for about 10 minutes in all; 10000 reproduces the thesis' counts).",
)
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of every random draw.")
@click.option(
    "-o",
    "--output",
    "output",
    type=click.Path(file_okay=False),
    default="report",
    show_default=True,
    help="Report folder: report.md, report.json and PNG plots.",
)
@click.option(
    "--max-time",
    "max_time",
    multiple=True,
    metavar="[SUITE=]S",
    help="Stop sampling a scenario after S seconds (the report gives the n run); "
    "SUITE=S limits that suite only (repeatable).",
)
@click.option(
    "--solve-max-time",
    "solve_max_time",
    type=float,
    default=None,
    help="Time limit (s) of each NLopt run in the joint-space suites (environment, "
    "convergence), instead of the tasks' own max-time.",
)
@click.option(
    "--jobs",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="Run the suites side by side in this many processes, the joint-space suites split "
    "by scenario (their timings then share the cores).",
)
@click.option(
    "--tasks",
    "tasks_dir",
    type=click.Path(file_okay=False, exists=True),
    default=None,
    help="Folder of the scenario task files (default: the checkout's tasks/).",
)
def bench(
    suites: tuple[str, ...],
    samples: int | None,
    seed: int,
    output: str,
    max_time: tuple[str, ...],
    solve_max_time: float | None,
    jobs: int,
    tasks_dir: str | None,
) -> None:
    """Run benchmark SUITEs (default: all) and write a report folder.

    Suites: exact (Table 4.5), environment (Table 4.6), convergence (Table
    4.7), frameworks (Table 4.8), ik (IK beside TRAC-IK and pink). Peers come
    from the 'bench' extra (pip install .[bench]); a missing one is skipped
    with a line saying so.
    """
    from cstr.solver.bench.runner import DEFAULT_SUITES, SUITES, run_bench

    unknown = [s for s in suites if s not in SUITES]
    if unknown:
        raise click.BadParameter(
            f"unknown suite '{unknown[0]}' (suites: {', '.join(SUITES)})",
            param_hint="'SUITE'",
        )
    if samples is not None and samples < 1:
        raise click.BadParameter("must be at least 1", param_hint="'--samples'")
    if solve_max_time is not None and not solve_max_time > 0:
        raise click.BadParameter("must be positive", param_hint="'--solve-max-time'")
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    names = list(suites) or list(DEFAULT_SUITES)
    tasks: dict[str, Any] = {}
    with Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        transient=False,
    ) as bar:

        def progress(suite: str, done: int, total: int) -> None:
            if suite not in tasks:
                tasks[suite] = bar.add_task(suite, total=total)
            bar.update(tasks[suite], completed=done, total=total)

        reports, meta = run_bench(
            names,
            output,
            samples=samples,
            seed=seed,
            max_seconds=_max_seconds(max_time, SUITES),
            tasks_dir=tasks_dir,
            progress=progress,
            solve_max_time=solve_max_time,
            jobs=jobs,
        )
    _print_tables(reports)
    for line in meta["skipped"]:
        click.echo(f"skipped: {line}")
    total = sum(meta["seconds"].values())
    click.echo(f"report: {output}/report.md, {output}/report.json ({total:.0f} s)")
