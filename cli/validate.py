"""``cstr validate``: check a task file without solving it."""

from __future__ import annotations

from pathlib import Path

import click

__all__ = ["validate", "echo_warnings"]


def echo_warnings(file: str, warnings: object) -> None:
    """Print a loaded task's warnings to stderr, one per line."""
    for warning in warnings:  # type: ignore[attr-defined]
        click.echo(f"warning: {file}: {warning}", err=True)


@click.command()
@click.argument("task_file", metavar="TASK", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--allow-outside-files",
    is_flag=True,
    help="Accept mesh files outside the task file's folder.",
)
def validate(task_file: Path, allow_outside_files: bool) -> None:
    """Check TASK against the task format; exit 0 if valid, 2 with the problems if not."""
    from cstr.schemas.loader import load_task

    loaded = load_task(task_file, allow_outside_files=allow_outside_files)
    echo_warnings(str(task_file), loaded.warnings)
    task = loaded.task
    click.echo(f"valid: {len(task.objects)} objects, {len(task.constraints)} constraints")
