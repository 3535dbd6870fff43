"""Read a task file and turn every problem in it into a located, plain-words issue.

:func:`load_task` is the one way the CLI (and anyone else) reads a task file:
JSON syntax errors, duplicate keys, schema violations and mesh file paths all
end up as :class:`cstr.solver.errors.InvalidTask`, whose issues name the JSON
path in the file's own keys (``constraints[1].fixed.normal``) and say what was
expected. A mesh file that does not exist is only a warning (thesis Listing 3.2
names ``.wrl`` files that are not shipped).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple, get_args

from pydantic import BaseModel, ValidationError

from cstr.schemas.task import ISSUES_ERROR, Feature, Task, feature_key_names
from cstr.solver.catalogue import split_geometries
from cstr.solver.errors import InvalidTask, ValidationIssue

__all__ = [
    "LoadedTask",
    "load_task",
    "validate_task",
    "resolve_file",
    "format_path",
]

Loc = Sequence[str | int]


class LoadedTask(NamedTuple):
    """A validated task and where it came from.

    ``warnings`` are problems that do not stop a solve (e.g. a missing mesh).
    """

    task: Task
    path: Path
    warnings: tuple[ValidationIssue, ...]
    scene: Any = None
    """The robots and tools (:class:`cstr.solver.robot.scene.Scene`) when the task has robots."""


def format_path(loc: Loc) -> str:
    """Location as a JSON path: ``("constraints", 1, "fixed")`` -> ``constraints[1].fixed``."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out


def resolve_file(task_file: Path, name: str) -> Path:
    """Resolve a file named in a task (e.g. ``objectPoses[].file``) against the task's folder.

    Args:
        task_file: The task file's path.
        name: The file name as written in the task, relative or absolute.

    Returns:
        The absolute, normalised path (symlinks resolved).
    """
    return (task_file.parent / name).resolve()


def load_task(path: str | os.PathLike[str], *, allow_outside_files: bool = False) -> LoadedTask:
    """Read and validate a task file.

    Args:
        path: The task file (JSON, spec/task-format.md).
        allow_outside_files: Accept mesh files outside the task file's folder
            (the CLI's ``--allow-outside-files``).

    Returns:
        The validated task, its path and any warnings.

    Raises:
        InvalidTask: The file cannot be read, is not JSON, or breaks the format;
            ``issues`` lists every problem found.
    """
    file = Path(path)
    where = os.fspath(path)
    try:
        text = file.read_bytes().decode("utf-8-sig")
    except FileNotFoundError:
        raise InvalidTask(where, [ValidationIssue("", "file not found")]) from None
    except IsADirectoryError:
        raise InvalidTask(where, [ValidationIssue("", "is a directory, expected a file")]) from None
    except UnicodeDecodeError as err:
        issue = ValidationIssue("", f"not UTF-8 text (byte {err.start})")
        raise InvalidTask(where, [issue]) from None
    except OSError as err:
        issue = ValidationIssue("", f"cannot read the file: {err.strerror or err}")
        raise InvalidTask(where, [issue]) from None
    data = _parse_json(text, where)
    task = validate_task(data, where)
    warnings = _check_files(task, file, where, allow_outside_files)
    scene = None
    if task.robots:  # names that need the robot and tool files (pinocchio: imported here only)
        from cstr.solver.robot.scene import build_scene

        scene = build_scene(task, where)
    return LoadedTask(task, file, warnings, scene)


def validate_task(data: Any, file: str = "<task>") -> Task:
    """Validate parsed JSON as a task, converting pydantic's errors into an :class:`InvalidTask`.

    Args:
        data: The parsed JSON document.
        file: The name to report in errors.

    Returns:
        The validated task.

    Raises:
        InvalidTask: With one issue per problem, in file order.
    """
    try:
        return Task.model_validate(data)
    except ValidationError as err:
        issues = [issue for error in err.errors() for issue in _issues_of(error, data)]
        raise InvalidTask(file, issues) from None


def _reject_constant(name: str) -> float:
    raise ValueError(f"'{name}' is not a JSON number; use finite numbers only")


def _parse_json(text: str, where: str) -> Any:
    """Parse JSON, reporting syntax errors with line and column, and keys given twice."""
    # id(object) -> (the object, kept alive so its id stays unique; keys seen twice in it)
    duplicates: dict[int, tuple[dict[str, Any], list[str]]] = {}

    def hook(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
        obj: dict[str, Any] = {}
        for key, value in pairs:
            if key in obj:
                duplicates.setdefault(id(obj), (obj, []))[1].append(key)
            obj[key] = value
        return obj

    try:
        data = json.loads(text, object_pairs_hook=hook, parse_constant=_reject_constant)
    except json.JSONDecodeError as err:
        message = f"not valid JSON: {err.msg} at line {err.lineno}, column {err.colno}"
        raise InvalidTask(where, [ValidationIssue("", message)]) from None
    except ValueError as err:
        raise InvalidTask(where, [ValidationIssue("", f"not valid JSON: {err}")]) from None
    if duplicates:
        issues = list(_find_duplicates(data, (), duplicates))
        raise InvalidTask(where, issues)
    return data


def _find_duplicates(
    node: Any,
    loc: tuple[str | int, ...],
    duplicates: Mapping[int, tuple[dict[str, Any], list[str]]],
) -> Iterator[ValidationIssue]:
    if isinstance(node, dict):
        _, keys = duplicates.get(id(node), (node, []))
        for key in dict.fromkeys(keys):
            yield ValidationIssue(
                format_path((*loc, key)), f"key '{key}' appears more than once in the same object"
            )
        for key, value in node.items():
            yield from _find_duplicates(value, (*loc, key), duplicates)
    elif isinstance(node, list):
        for i, value in enumerate(node):
            yield from _find_duplicates(value, (*loc, i), duplicates)


def _check_files(
    task: Task, file: Path, where: str, allow_outside: bool
) -> tuple[ValidationIssue, ...]:
    """Refuse mesh paths that leave the task's folder; warn about missing ones."""
    folder = file.parent.resolve()
    errors: list[ValidationIssue] = []
    warnings: list[ValidationIssue] = []
    for i, obj in enumerate(task.object_poses):
        if obj.file is None:
            continue
        path = format_path(("objectPoses", i, "file"))
        resolved = resolve_file(file, obj.file)
        if not allow_outside and not resolved.is_relative_to(folder):
            errors.append(
                ValidationIssue(
                    path,
                    f"'{obj.file}' is outside the task file's folder; pass "
                    "--allow-outside-files to read it anyway",
                )
            )
        elif not resolved.is_file():
            warnings.append(
                ValidationIssue(path, f"mesh file '{obj.file}' not found; continuing without it")
            )
    if errors:
        raise InvalidTask(where, errors)
    return tuple(warnings)


# --- pydantic errors -> plain words ------------------------------------------------------


def _issues_of(error: Mapping[str, Any], data: Any) -> list[ValidationIssue]:
    loc = tuple(error["loc"])
    kind = error["type"]
    ctx = error.get("ctx") or {}
    if kind == ISSUES_ERROR:
        return [ValidationIssue(format_path((*loc, *sub)), msg) for sub, msg in ctx["issues"]]
    return [ValidationIssue(format_path(loc), _message(kind, loc, ctx, error, data))]


_SIMPLE = {
    "int_type": "expected an integer",
    "int_parsing": "expected an integer",
    "int_from_float": "expected an integer",
    "float_type": "expected a number",
    "float_parsing": "expected a number",
    "finite_number": "expected a finite number",
    "bool_type": "expected true or false",
    "bool_parsing": "expected true or false",
    "string_type": "expected a string",
    "list_type": "expected a list",
    "tuple_type": "expected a list",
    "dict_type": "expected a JSON object",
}


def _message(
    kind: str,
    loc: tuple[str | int, ...],
    ctx: Mapping[str, Any],
    error: Mapping[str, Any],
    data: Any,
) -> str:
    if kind in _SIMPLE:
        return f"{_SIMPLE[kind]}, got {_json_brief(error.get('input'))}"
    if kind == "missing":
        return f"missing key '{loc[-1]}'"
    if kind == "extra_forbidden":
        allowed = ", ".join(_allowed_keys(loc[:-1], data))
        return f"unknown key '{loc[-1]}' (expected one of: {allowed})"
    if kind in ("model_type", "model_attributes_type"):
        return "expected a JSON object at the top level" if not loc else "expected a JSON object"
    if kind == "literal_error":
        return f"expected one of {ctx['expected']}, got {_json_brief(error.get('input'))}"
    if kind == "too_short":
        return f"expected at least {ctx['min_length']} entry, got none"
    if kind == "greater_than":
        got = _json_brief(error.get("input"))
        return f"expected a number greater than {ctx['gt']:g}, got {got}"
    if kind == "greater_than_equal":
        got = _json_brief(error.get("input"))
        return f"expected a number of at least {ctx['ge']:g}, got {got}"
    return str(error["msg"])


def _json_brief(value: Any, limit: int = 60) -> str:
    try:
        text = json.dumps(value)
    except (TypeError, ValueError):
        text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _allowed_keys(loc: tuple[str | int, ...], data: Any) -> list[str]:
    """File keys allowed in the object at ``loc``; a feature's depend on its kind."""
    model = _model_at(loc)
    if model is Feature and len(loc) == 3 and loc[0] == "constraints":
        kind = _feature_kind(data, loc)
        if kind is not None:
            return feature_key_names(kind)
    if model is None:
        return []
    return [info.alias or name for name, info in model.model_fields.items()]


def _feature_kind(data: Any, loc: tuple[str | int, ...]) -> str | None:
    """The kind of the feature at ``constraints[i].fixed|constrained`` from the raw data."""
    try:
        geometries = data["constraints"][loc[1]]["geometries"]
    except (KeyError, IndexError, TypeError):
        return None
    kinds = split_geometries(geometries) if isinstance(geometries, str) else None
    if kinds is None:
        return None
    return kinds[0] if loc[2] == "fixed" else kinds[1]


def _model_at(loc: tuple[str | int, ...]) -> type[BaseModel] | None:
    model: type[BaseModel] | None = Task
    for part in loc:
        if isinstance(part, int):
            continue
        if model is None:
            return None
        field = next(
            (f for name, f in model.model_fields.items() if (f.alias or name) == part), None
        )
        model = _submodel(field.annotation) if field is not None else None
    return model


def _submodel(annotation: Any) -> type[BaseModel] | None:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in get_args(annotation):
        found = _submodel(arg)
        if found is not None:
            return found
    return None
