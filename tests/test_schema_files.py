"""The committed JSON Schemas match the models, and accept/refuse what the models do."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cstr.schemas.export import SCHEMA_FILES, json_schema, render_schema

SCHEMAS = Path(__file__).resolve().parents[1] / "schemas"
DATA = Path(__file__).parent / "data"


@pytest.mark.parametrize("kind", sorted(SCHEMA_FILES))
def test_committed_schema_is_current(kind: str) -> None:
    committed = (SCHEMAS / SCHEMA_FILES[kind]).read_text(encoding="utf-8")
    assert committed == render_schema(kind), (
        f"schemas/{SCHEMA_FILES[kind]} is out of date: run `make schema` and commit it"
    )


def test_task_schema_lists_catalogue_pairs_and_file_keys() -> None:
    from cstr.solver.catalogue import CONSTRAINT_TYPES

    schema = json_schema("task")
    assert set(schema["properties"]) == {
        "solver",
        "fixedPoseId",
        "objectPoses",
        "constraints",
        "solver-params",
        "robots",
        "obstacles",
        "environment",
        "control",
        "meta",
    }
    constraint = schema["$defs"]["Constraint"]
    assert constraint["properties"]["geometries"]["enum"] == list(CONSTRAINT_TYPES)
    assert "poseIndex" in schema["$defs"]["Feature"]["properties"]
    assert constraint["additionalProperties"] is False


def test_thesis_listings_validate_against_the_json_schema() -> None:
    jsonschema = pytest.importorskip("jsonschema")
    document = json.loads((DATA / "thesis_listings.json").read_text())
    jsonschema.validate(document, json_schema("task"))
    document["constraints"][0]["fixed"]["normall"] = [0, 0, 1]
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(document, json_schema("task"))
