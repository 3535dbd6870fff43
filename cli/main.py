"""The ``cstr`` entry point: the command group, global flags and error handling.

Exit codes (spec/task-format.md, "Exit codes"): 0 solved or done; 1 valid
input without a solution; 2 invalid input or usage; 3 an internal error (a
bug), reported in one line unless ``--debug`` asks for the traceback.
"""

from __future__ import annotations

import traceback
from typing import Any

import click

from cstr.cli.bench import bench
from cstr.cli.control import control
from cstr.cli.ik import ik
from cstr.cli.robots import robots
from cstr.cli.schema import schema
from cstr.cli.solve import solve
from cstr.cli.validate import validate

__all__ = ["EXIT_INTERNAL", "EXIT_INVALID", "EXIT_NO_SOLUTION", "main"]

EXIT_NO_SOLUTION = 1
EXIT_INVALID = 2
EXIT_INTERNAL = 3
EXIT_INTERRUPTED = 130


def _exit_code(err: BaseException) -> tuple[int, str]:
    """Exit code and one-line-or-more message for an exception that reached the top."""
    from cstr.solver.errors import CstrError, InputError, NoSolution

    if isinstance(err, InputError):
        return EXIT_INVALID, f"error: {err}"
    if isinstance(err, NoSolution):
        return EXIT_NO_SOLUTION, f"no solution ({err.status}): {err}"
    if isinstance(err, CstrError):
        return EXIT_INVALID, f"error: {err}"
    if isinstance(err, KeyboardInterrupt):
        return EXIT_INTERRUPTED, "interrupted"
    first_line = (str(err).strip().splitlines() or [""])[0]
    detail = f"{type(err).__name__}: {first_line}" if first_line else type(err).__name__
    return EXIT_INTERNAL, f"internal error: {detail} (run with --debug for the traceback)"


class _Group(click.Group):
    """A group that turns exceptions from its commands into exit codes and messages."""

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except (click.exceptions.ClickException, click.exceptions.Exit, click.Abort):
            raise
        except BrokenPipeError:
            # the reader went away (`cstr solve --json t.json | head`): not an error of ours
            import os
            import sys

            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            ctx.exit(0)
        except (Exception, KeyboardInterrupt) as err:
            code, message = _exit_code(err)
            if ctx.params.get("debug"):
                click.echo(traceback.format_exc(), err=True, nl=False)
            click.echo(message, err=True)
            ctx.exit(code)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="cstr", prog_name="cstr")
@click.option("--debug", is_flag=True, help="Show Python tracebacks of errors.")
def main(debug: bool) -> None:
    """cstr: solve robot tasks described as geometric constraints in JSON task files."""


main.add_command(solve)
main.add_command(validate)
main.add_command(schema)
main.add_command(robots)
main.add_command(ik)
main.add_command(bench)
main.add_command(control)
