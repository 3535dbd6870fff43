"""Writers of result files, chosen by file extension, each writing atomically.

``.json`` is the result file of spec/task-format.md; ``.mcap`` is a Foxglove
scene of the task and its solution (:mod:`cstr.cli.scene_mcap`, imported only
when such a file is written, since it needs numpy, mcap and trimesh).

A writer first writes a temporary file in the target's folder and then renames
it over the target (:func:`os.replace`), so an interrupted or failed run never
leaves a half-written result and never truncates an existing one.
"""

from __future__ import annotations

import json
import os
import secrets
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import click

if TYPE_CHECKING:
    from cstr.schemas.loader import LoadedTask

__all__ = [
    "WRITERS",
    "Writer",
    "OutputError",
    "check_outputs",
    "dump_json",
    "format_json",
    "write_atomic",
    "write_json",
    "write_mcap",
    "write_output",
    "write_result",
]


class OutputError(click.ClickException):
    """An output file cannot be written (exit code 2)."""

    exit_code = 2


def write_atomic(path: Path, write: Callable[[IO[bytes]], None]) -> None:
    """Write ``path`` through a temporary file in its folder, then rename it into place.

    Args:
        path: The file to create or replace.
        write: Writes the whole content to the binary stream it is given.

    Raises:
        OSError: Writing or renaming failed; ``path`` is then unchanged and the
            temporary file is removed.
    """
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "wb") as stream:
            write(stream)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def format_json(value: Any, indent: int = 2, _level: int = 0) -> str:
    """JSON text with one key or list item per line, but lists of numbers on one line.

    A 4x4 pose then reads as four rows. NaN and infinity are refused (ValueError),
    since they are not JSON.
    """
    pad = " " * (indent * (_level + 1))
    end = " " * (indent * _level)
    if isinstance(value, Mapping) and value:
        items = (
            f"{pad}{json.dumps(str(k), ensure_ascii=False)}: {format_json(v, indent, _level + 1)}"
            for k, v in value.items()
        )
        return "{\n" + ",\n".join(items) + "\n" + end + "}"
    if isinstance(value, (list, tuple)) and any(
        isinstance(v, (Mapping, list, tuple)) for v in value
    ):
        items = (pad + format_json(v, indent, _level + 1) for v in value)
        return "[\n" + ",\n".join(items) + "\n" + end + "]"
    return json.dumps(value, ensure_ascii=False, allow_nan=False)


def dump_json(result: Mapping[str, Any], stream: IO[bytes]) -> None:
    """Write ``result`` as UTF-8 JSON text (:func:`format_json`) to ``stream``."""
    stream.write((format_json(result) + "\n").encode("utf-8"))


Writer = Callable[[Path, Mapping[str, Any], "LoadedTask"], Sequence[str]]
"""Writes a result dict, given the task it came from, to a path; returns warnings for the user."""


def write_json(path: Path, result: Mapping[str, Any], loaded: LoadedTask) -> Sequence[str]:
    """Write a result dict to ``path`` as JSON, atomically (``loaded`` is not needed)."""
    write_atomic(path, lambda stream: dump_json(result, stream))
    return ()


def write_mcap(path: Path, result: Mapping[str, Any], loaded: LoadedTask) -> Sequence[str]:
    """Write the Foxglove scene of a result to ``path`` as MCAP, atomically.

    Returns:
        Warnings, e.g. a mesh file that could not be read (its features are drawn instead).
    """
    from cstr.cli.scene_mcap import write_scene

    return write_scene(path, result, loaded)


WRITERS: dict[str, Writer] = {".json": write_json, ".mcap": write_mcap}
"""File extension -> writer of a result (spec/task-format.md, "Result file"; MCAP scenes)."""


def check_outputs(
    outputs: Iterable[Path], inputs: Iterable[Path], supported: Iterable[str] = WRITERS
) -> None:
    """Refuse, before any work, outputs that cannot be written.

    Args:
        outputs: The ``-o`` paths.
        inputs: Files the command reads; writing over them is refused.
        supported: The extensions the command writes (default: those of :data:`WRITERS`).

    Raises:
        click.BadParameter: An unsupported extension, a missing folder, or an
            output that is an input file (exit code 2).
    """
    extensions = sorted(supported)
    protected = {p.resolve() for p in inputs}
    for path in outputs:
        if path.suffix.lower() not in extensions:
            raise click.BadParameter(
                f"cannot write '{path}': unsupported extension '{path.suffix}' "
                f"(supported: {', '.join(extensions)})",
                param_hint="'-o' / '--output'",
            )
        if not path.parent.resolve().is_dir():
            raise click.BadParameter(
                f"cannot write '{path}': folder '{path.parent}' does not exist",
                param_hint="'-o' / '--output'",
            )
        if path.resolve() in protected:
            raise click.BadParameter(
                f"'{path}' is an input file; refusing to overwrite it",
                param_hint="'-o' / '--output'",
            )


def write_output(path: Path, write: Callable[[], Sequence[str]]) -> None:
    """Run ``write``, which writes ``path`` and returns warnings; echo them to stderr.

    Args:
        path: The output file ``write`` writes.
        write: Writes it (atomically) and returns warnings for the user.

    Raises:
        OutputError: The file could not be written (it is left as it was).
    """
    try:
        warnings = write()
    except OSError as err:
        raise OutputError(f"cannot write '{path}': {err.strerror or err}") from err
    for warning in warnings:
        click.echo(f"warning: {path}: {warning}", err=True)


def write_result(path: Path, result: Mapping[str, Any], loaded: LoadedTask) -> None:
    """Write ``result`` with the writer for ``path``'s extension; echo its warnings to stderr.

    Args:
        path: The output file; its extension is one of :data:`WRITERS`.
        result: The result dict.
        loaded: The task the result came from.

    Raises:
        OutputError: The file could not be written (it is left as it was).
    """
    writer = WRITERS[path.suffix.lower()]
    write_output(path, lambda: writer(path, result, loaded))
