"""JSON Schemas of the task and result files, generated from the pydantic models.

The generated text is committed as ``schemas/task.schema.json`` and
``schemas/result.schema.json`` (``make schema`` rewrites them; a test checks
they are current). ``cstr schema [--result]`` prints the same text.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Literal

__all__ = ["SCHEMA_FILES", "json_schema", "main", "render_schema", "write_schemas"]

SchemaKind = Literal["task", "result"]

SCHEMA_FILES: dict[str, str] = {"task": "task.schema.json", "result": "result.schema.json"}
"""Schema kind -> its file name in the schemas/ folder."""

_TITLES = {"task": "cstr task file", "result": "cstr result file"}


def json_schema(kind: SchemaKind) -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of the task or the result file.

    Args:
        kind: ``"task"`` or ``"result"``.

    Returns:
        The schema as a JSON-ready dict, keys as they appear in the files.
    """
    from cstr.schemas.result import Result
    from cstr.schemas.task import Task

    model = Task if kind == "task" else Result
    schema = model.model_json_schema(by_alias=True, mode="validation")
    schema["title"] = _TITLES[kind]
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", **schema}


def render_schema(kind: SchemaKind) -> str:
    """The schema as the text committed in schemas/ (2-space indent, trailing newline)."""
    return json.dumps(json_schema(kind), indent=2, ensure_ascii=False) + "\n"


def write_schemas(folder: Path) -> list[Path]:
    """Write both schema files into ``folder``; returns the paths written."""
    written = []
    for kind, name in SCHEMA_FILES.items():
        path = folder / name
        path.write_text(render_schema(kind), encoding="utf-8")  # type: ignore[arg-type]
        written.append(path)
    return written


def main() -> None:
    """Rewrite the committed schema files next to this module (``make schema``)."""
    write_schemas(Path(__file__).resolve().parent)


if __name__ == "__main__":
    main()
