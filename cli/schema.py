"""``cstr schema``: print the JSON Schema of the task (or result) file."""

from __future__ import annotations

import click

__all__ = ["schema"]


@click.command()
@click.option("--result", "result", is_flag=True, help="Print the result file's schema instead.")
def schema(result: bool) -> None:
    """Print the JSON Schema of the task file (or, with --result, of the result file)."""
    from cstr.schemas.export import render_schema

    click.echo(render_schema("result" if result else "task"), nl=False)
