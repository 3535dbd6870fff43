"""Click arguments and options that ``cstr solve`` and ``cstr control`` share."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import click

__all__ = ["allow_outside_files_option", "output_option", "seed_option", "task_argument"]

F = TypeVar("F", bound=Callable[..., Any])

task_argument: Callable[[F], F] = click.argument(
    "task_file", metavar="TASK", type=click.Path(dir_okay=False, path_type=Path)
)
"""The task file, bound to the parameter ``task_file``."""

seed_option: Callable[[F], F] = click.option(
    "--seed", type=int, default=None, help="Seed for every random choice (reproducible runs)."
)
"""``--seed N``, bound to ``seed`` (None when not given)."""

allow_outside_files_option: Callable[[F], F] = click.option(
    "--allow-outside-files",
    is_flag=True,
    help="Accept mesh files outside the task file's folder.",
)
"""``--allow-outside-files``, bound to ``allow_outside_files``."""


def output_option(what: str, kinds: str) -> Callable[[F], F]:
    """``-o/--output FILE`` (repeatable), bound to ``outputs``: a tuple of paths.

    Args:
        what: What the command writes, e.g. ``"the result"``.
        kinds: What each extension holds, e.g. ``".json (result file) or .mcap (Foxglove scene)"``.
    """
    return click.option(
        "-o",
        "--output",
        "outputs",
        multiple=True,
        type=click.Path(dir_okay=False, path_type=Path),
        help=f"Write {what} to FILE, by extension: {kinds}; may be repeated.",
        metavar="FILE",
    )
