"""``cstr solve``: solve a task file, print a summary and write result files."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from cstr.cli.options import allow_outside_files_option, output_option, seed_option, task_argument
from cstr.schemas.names import SOLVED, SOLVER_NAMES

__all__ = ["solve"]


@click.command()
@task_argument
@output_option("the result", ".json (result file) or .mcap (Foxglove scene)")
@click.option("--json", "as_json", is_flag=True, help="Print the result JSON to stdout.")
@click.option(
    "--solver",
    type=click.Choice(SOLVER_NAMES),
    default=None,
    help="Solver to run instead of the task's own 'solver'.",
)
@seed_option
@allow_outside_files_option
def solve(
    task_file: Path,
    outputs: tuple[Path, ...],
    as_json: bool,
    solver: str | None,
    seed: int | None,
    allow_outside_files: bool,
) -> None:
    """Solve TASK and print the solved poses, free DoF and constraint residuals.

    Exit code 0 when solved, 1 when the task has no solution (the result file
    still records the status and why), 2 for invalid input.
    """
    from cstr.cli.validate import echo_warnings
    from cstr.cli.writers import check_outputs, format_json, write_result
    from cstr.schemas.loader import load_task
    from cstr.schemas.result import failure_to_dict, solution_to_dict
    from cstr.solver.api import solve_task
    from cstr.solver.errors import NoSolution

    check_outputs(outputs, [task_file])
    loaded = load_task(task_file, allow_outside_files=allow_outside_files)
    echo_warnings(str(task_file), loaded.warnings)
    name = solver or loaded.task.solver
    result: dict[str, Any]
    try:
        solution = solve_task(
            loaded.task, loaded.path, solver=solver, seed=seed, scene=loaded.scene
        )
    except NoSolution as err:
        result = failure_to_dict(err, solver=name, task_file=task_file)
    else:
        result = solution_to_dict(solution, task_file)

    for path in outputs:
        write_result(path, result, loaded)
    if as_json:
        click.echo(format_json(result))
    else:
        from cstr.cli.render import render_result

        render_result(result)
    if result["status"] != SOLVED:
        click.echo(f"no solution ({result['status']}): {result.get('message', '')}", err=True)
        raise click.exceptions.Exit(1)
