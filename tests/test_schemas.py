"""Task file validation: what loads, and what is rejected with which path and message."""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from cstr.schemas.loader import format_path, load_task, resolve_file, validate_task
from cstr.schemas.task import IDENTITY, Task
from cstr.solver.errors import InputError, InvalidTask

DATA = Path(__file__).parent / "data"
LISTINGS = DATA / "thesis_listings.json"


def assembly() -> dict[str, Any]:
    """The two-object assembly of thesis Fig. 3.7: plane coincident + cylinders concentric."""
    return {
        "solver": "exact",
        "fixedPoseId": 0,
        "objectPoses": [
            {"id": 0, "name": "tree"},
            {
                "id": 1,
                "name": "bearing",
                "transformation": [[1, 0, 0, 0.3], [0, 1, 0, 0], [0, 0, 1, 0.2], [0, 0, 0, 1]],
            },
        ],
        "constraints": [
            {
                "geometries": "plane_plane",
                "type": "coincident",
                "fixed": {"poseIndex": 0, "point": [0, 0, 0], "normal": [0, 0, -1]},
                "constrained": {"poseIndex": 1, "point": [0, 0, 0], "normal": [0, 0, 1]},
            },
            {
                "geometries": "cylinder_cylinder",
                "type": "concentric",
                "fixed": {
                    "poseIndex": 0,
                    "point": [0, 0, 0],
                    "direction": [0, 0, 1],
                    "radius": 0.02,
                },
                "constrained": {
                    "poseIndex": 1,
                    "point": [0, 0, 0],
                    "direction": [0, 0, 1],
                    "radius": 0.02,
                },
            },
        ],
    }


def write(tmp_path: Path, data: Any, name: str = "task.json") -> Path:
    path = tmp_path / name
    path.write_text(json.dumps(data), encoding="utf-8")
    return path


def rejection(data: Any) -> InvalidTask:
    with pytest.raises(InvalidTask) as info:
        validate_task(data, "task.json")
    return info.value


def issue_at(error: InvalidTask, path: str) -> str:
    """The message of the issue at ``path``; fails listing all issues if there is none."""
    for issue in error.issues:
        if issue.path == path:
            return issue.message
    pytest.fail(f"no issue at {path!r}; issues: {[str(i) for i in error.issues]}")


# --- what loads ------------------------------------------------------------------------------


def test_thesis_listings_load_unchanged() -> None:
    loaded = load_task(LISTINGS)
    task = loaded.task
    assert task.solver == "exact"
    assert task.fixed_pose_id == 1
    assert [o.id for o in task.objects] == [0, 1]
    assert [o.file for o in task.objects] == ["mechanical-tree.wrl", "bearing.wrl"]
    assert task.objects[0].transformation == IDENTITY
    (c,) = task.constraints
    assert (c.geometries, c.type, c.flip, c.priority) == ("plane_plane", "coincident", False, 1)
    assert c.fixed.normal == (0.0, 0.0, -1.0)
    assert c.constrained.pose_index == 1
    params = task.solver_params
    assert (params.f_tol, params.x_tol, params.constraint_tol, params.stopval) == (1e-6,) * 4
    assert params.max_time == pytest.approx(0.05)


def test_missing_mesh_files_are_warnings_naming_the_key() -> None:
    warnings = load_task(LISTINGS).warnings
    assert [w.path for w in warnings] == ["objectPoses[0].file", "objectPoses[1].file"]
    assert "mechanical-tree.wrl" in warnings[0].message
    assert "not found" in warnings[0].message


def test_existing_mesh_file_gives_no_warning(tmp_path: Path) -> None:
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "tree.stl").write_text("solid tree\nendsolid tree\n")
    data = assembly()
    data["objectPoses"][0]["file"] = "meshes/tree.stl"
    loaded = load_task(write(tmp_path, data))
    assert loaded.warnings == ()
    assert resolve_file(loaded.path, "meshes/tree.stl") == (tmp_path / "meshes/tree.stl").resolve()


def test_defaults_when_optional_sections_are_absent() -> None:
    data = assembly()
    del data["objectPoses"]
    task = validate_task(data)
    assert [(o.id, o.transformation) for o in task.objects] == [(0, IDENTITY), (1, IDENTITY)]
    assert task.object_poses == []
    assert task.solver_params.max_time == 0.05
    assert task.meta is None


def test_meta_accepts_any_keys() -> None:
    data = assembly()
    data["meta"] = {"author": "me", "anything": {"nested": [1, 2]}}
    assert validate_task(data).meta == {"author": "me", "anything": {"nested": [1, 2]}}


def test_bounds_frames_and_optional_keys_load() -> None:
    data = assembly()
    data["constraints"] += [
        {
            "geometries": "plane_plane",
            "type": "angle",
            "min": 0,
            "max": math.pi / 36,
            "priority": 2,
            "name": "upright",
            "fixed": {"poseIndex": 0, "point": [0, 0, 0], "normal": [0, 0, 1]},
            "constrained": {"poseIndex": 1, "point": [0, 0, 0], "normal": [0, 0, 2]},
        },
        {
            "geometries": "point_point",
            "type": "distance",
            "value": 0.1,
            "fixed": {"poseIndex": 0, "point": [0, 0, 0]},
            "constrained": {"poseIndex": 1, "point": [1, 2, 3]},
        },
        {
            "geometries": "frame_frame",
            "type": "transform",
            "transformation": [[0, -1, 0, 0.1], [1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
            "fixed": {"poseIndex": 0, "transformation": IDENTITY},
            "constrained": {"poseIndex": 1, "transformation": IDENTITY},
        },
    ]
    data["constraints"][1]["fixed"]["height"] = 0.05
    task = validate_task(data)
    assert task.constraints[2].max == pytest.approx(math.pi / 36)
    assert task.constraints[2].name == "upright"
    assert task.constraints[4].transformation[0] == (0.0, -1.0, 0.0, 0.1)
    assert task.constraints[1].fixed.height == 0.05


def test_task_is_immutable() -> None:
    task = validate_task(assembly())
    with pytest.raises(ValueError):
        task.solver = "hybrid"  # type: ignore[misc]


# --- what is rejected, where, and in which words -------------------------------------------


def _set(path: list[str | int], value: Any) -> Callable[[dict[str, Any]], None]:
    def mutate(data: dict[str, Any]) -> None:
        node: Any = data
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value

    return mutate


def _delete(path: list[str | int]) -> Callable[[dict[str, Any]], None]:
    def mutate(data: dict[str, Any]) -> None:
        node: Any = data
        for key in path[:-1]:
            node = node[key]
        del node[path[-1]]

    return mutate


def _replace_constraint(constraint: dict[str, Any]) -> Callable[[dict[str, Any]], None]:
    def mutate(data: dict[str, Any]) -> None:
        data["constraints"][0] = constraint

    return mutate


def _points(kind_keys: dict[str, Any], **extra: Any) -> dict[str, Any]:
    return {
        "geometries": "point_point",
        "type": "distance",
        "fixed": {"poseIndex": 0, "point": [0, 0, 0]},
        "constrained": {"poseIndex": 1, "point": [0, 0, 0]},
        **kind_keys,
        **extra,
    }


def _planes(**extra: Any) -> dict[str, Any]:
    return {
        "geometries": "plane_plane",
        "fixed": {"poseIndex": 0, "point": [0, 0, 0], "normal": [0, 0, 1]},
        "constrained": {"poseIndex": 1, "point": [0, 0, 0], "normal": [0, 0, 1]},
        **extra,
    }


SCALED = [[2, 0, 0, 0], [0, 2, 0, 0], [0, 0, 2, 0], [0, 0, 0, 1]]
MIRROR = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, -1, 0], [0, 0, 0, 1]]
ROUNDED_30_DEG = [[0.866, -0.5, 0, 0], [0.5, 0.866, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]

REJECTIONS = {
    "typo in a feature key": (
        lambda d: d["constraints"][0]["fixed"].update(
            normall=d["constraints"][0]["fixed"].pop("normal")
        ),
        "constraints[0].fixed.normall",
        "unknown key 'normall' (expected one of: point, normal, poseIndex)",
    ),
    "unknown top-level key": (
        _set(["solverParams"], {}),
        "solverParams",
        "unknown key 'solverParams' (expected one of: solver, fixedPoseId, objectPoses",
    ),
    "unknown solver-params key": (
        _set(["solver-params"], {"f_tol": 1e-6}),
        "solver-params.f_tol",
        "unknown key 'f_tol' (expected one of: f-tol, x-tol, constraint-tol, stopval, max-time, "
        "f-tol-abs, x-tol-abs, max-evals, algorithm, restarts, samples, ik-budget)",
    ),
    "vector of 2": (
        _set(["constraints", 0, "fixed", "normal"], [0, 1]),
        "constraints[0].fixed.normal",
        "expected 3 finite numbers",
    ),
    "vector of strings": (
        _set(["constraints", 1, "constrained", "point"], ["0", "0", "0"]),
        "constraints[1].constrained.point",
        "expected 3 finite numbers",
    ),
    "vector of booleans": (
        _set(["constraints", 1, "constrained", "point"], [True, False, False]),
        "constraints[1].constrained.point",
        "expected 3 finite numbers",
    ),
    "zero direction": (
        _set(["constraints", 1, "fixed", "direction"], [0, 0, 0]),
        "constraints[1].fixed.direction",
        "a zero vector is not a direction",
    ),
    "zero normal": (
        _set(["constraints", 0, "constrained", "normal"], [0.0, 0.0, 0.0]),
        "constraints[0].constrained.normal",
        "a zero vector is not a direction",
    ),
    "unknown geometry pair": (
        _set(["constraints", 0, "geometries"], "plane_sphere"),
        "constraints[0].geometries",
        "no geometry pair 'plane_sphere' (valid: point_point, line_point",
    ),
    "reversed geometry pair": (
        _set(["constraints", 0, "geometries"], "point_plane"),
        "constraints[0].geometries",
        "did you mean 'plane_point'?",
    ),
    "type the pair does not take": (
        _set(["constraints", 1, "type"], "coincident"),
        "constraints[1].type",
        "'cylinder_cylinder' has no constraint type 'coincident' (valid: concentric, parallel",
    ),
    "feature key missing for its kind": (
        _delete(["constraints", 1, "fixed", "radius"]),
        "constraints[1].fixed.radius",
        "missing key 'radius' (a cylinder has: point, direction, radius, height, poseIndex)",
    ),
    "feature key of another kind": (
        _set(["constraints", 0, "constrained", "radius"], 0.1),
        "constraints[0].constrained.radius",
        "unknown key 'radius' for a plane (expected one of: point, normal, poseIndex)",
    ),
    "missing poseIndex": (
        _delete(["constraints", 0, "fixed", "poseIndex"]),
        "constraints[0].fixed.poseIndex",
        "missing key 'poseIndex'",
    ),
    "bounds on a type without bounds": (
        _set(["constraints", 0, "value"], 0.1),
        "constraints[0].value",
        "a 'coincident' constraint takes no 'value'",
    ),
    "distance without bounds": (
        _replace_constraint(_points({})),
        "constraints[0]",
        "a 'distance' constraint needs 'value', or 'min' and/or 'max'",
    ),
    "value and range together": (
        _replace_constraint(_points({"value": 0.1, "max": 0.2})),
        "constraints[0].value",
        "give either 'value' or 'min'/'max', not both",
    ),
    "min above max": (
        _replace_constraint(_points({"min": 0.3, "max": 0.1})),
        "constraints[0].min",
        "min (0.3) is greater than max (0.1)",
    ),
    "negative euclidean distance": (
        _replace_constraint(_points({"value": -0.1})),
        "constraints[0].value",
        "a point_point distance is not signed: it must be >= 0, got -0.1",
    ),
    "angle above pi": (
        _replace_constraint(_planes(type="angle", max=4.0)),
        "constraints[0].max",
        "an angle must be in [0, pi] radians, got 4",
    ),
    "negative angle": (
        _replace_constraint(_planes(type="angle", value=-0.1)),
        "constraints[0].value",
        "an angle must be in [0, pi] radians",
    ),
    "transform without its target": (
        _replace_constraint(
            {
                "geometries": "frame_frame",
                "type": "transform",
                "fixed": {"poseIndex": 0, "transformation": IDENTITY},
                "constrained": {"poseIndex": 1, "transformation": IDENTITY},
            }
        ),
        "constraints[0].transformation",
        "missing key 'transformation'",
    ),
    "transformation on a constraint that is not a transform": (
        _set(["constraints", 0, "transformation"], IDENTITY),
        "constraints[0].transformation",
        "a 'coincident' constraint takes no 'transformation' (only 'transform' does)",
    ),
    "scaled pose": (
        _set(["objectPoses", 1, "transformation"], SCALED),
        "objectPoses[1].transformation",
        "is not orthonormal",
    ),
    "rounded rotation": (
        _set(["objectPoses", 1, "transformation"], ROUNDED_30_DEG),
        "objectPoses[1].transformation",
        "give rotation entries to at least 7 significant digits",
    ),
    "reflection": (
        _set(["objectPoses", 1, "transformation"], MIRROR),
        "objectPoses[1].transformation",
        "determinant -1, expected +1",
    ),
    "last row not 0 0 0 1": (
        _set(
            ["objectPoses", 0, "transformation"],
            [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]],
        ),
        "objectPoses[0].transformation",
        "the last row of a pose must be [0, 0, 0, 1]",
    ),
    "3x4 matrix": (
        _set(["objectPoses", 0, "transformation"], [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]),
        "objectPoses[0].transformation",
        "expected a 4x4 matrix: 4 rows of 4 finite numbers",
    ),
    "duplicate object id": (
        _set(["objectPoses", 1, "id"], 0),
        "objectPoses[1].id",
        "duplicate object id 0 (also objectPoses[0])",
    ),
    "poseIndex of no object": (
        _set(["constraints", 1, "constrained", "poseIndex"], 7),
        "constraints[1].constrained.poseIndex",
        "no object with id 7 (objects: 0, 1)",
    ),
    "fixedPoseId of no object": (
        _set(["fixedPoseId"], 9),
        "fixedPoseId",
        "no object with id 9 (objects: 0, 1)",
    ),
    "fixedPoseId missing with two objects": (
        _delete(["fixedPoseId"]),
        "fixedPoseId",
        "required when the task has more than one object",
    ),
    "both features on one object": (
        _set(["constraints", 0, "constrained", "poseIndex"], 0),
        "constraints[0].constrained.poseIndex",
        "must be on another object than the fixed one (both are on object 0)",
    ),
    "priority 0": (
        _set(["constraints", 0, "priority"], 0),
        "constraints[0].priority",
        "expected a number of at least 1, got 0",
    ),
    "negative radius": (
        _set(["constraints", 1, "fixed", "radius"], -0.02),
        "constraints[1].fixed.radius",
        "expected a number greater than 0, got -0.02",
    ),
    "zero max-time": (
        _set(["solver-params"], {"max-time": 0}),
        "solver-params.max-time",
        "expected a number greater than 0",
    ),
    "negative tolerance": (
        _set(["solver-params"], {"f-tol": -1e-6}),
        "solver-params.f-tol",
        "expected a number of at least 0",
    ),
    "unknown solver": (
        _set(["solver"], "exakt"),
        "solver",
        "expected one of 'exact', 'quaternions', 'axis-angles' or 'hybrid', got \"exakt\"",
    ),
    "string as integer": (
        _set(["constraints", 0, "fixed", "poseIndex"], "0"),
        "constraints[0].fixed.poseIndex",
        'expected an integer, got "0"',
    ),
    "float as integer": (
        _set(["objectPoses", 0, "id"], 0.5),
        "objectPoses[0].id",
        "expected an integer, got 0.5",
    ),
    "string as number": (
        _set(["constraints", 1, "fixed", "radius"], "0.02"),
        "constraints[1].fixed.radius",
        'expected a number, got "0.02"',
    ),
    "string as boolean": (
        _set(["constraints", 0, "flip"], "false"),
        "constraints[0].flip",
        'expected true or false, got "false"',
    ),
    "feature that is not an object": (
        _set(["constraints", 0, "fixed"], [0, 0, 1]),
        "constraints[0].fixed",
        "expected a JSON object",
    ),
    "no constraints": (
        _set(["constraints"], []),
        "constraints",
        "expected at least 1 entry",
    ),
    "constraints key missing": (
        _delete(["constraints"]),
        "constraints",
        "missing key 'constraints'",
    ),
}


@pytest.mark.parametrize("case", REJECTIONS, ids=list(REJECTIONS))
def test_rejection_names_path_and_expectation(case: str) -> None:
    mutate, path, expected = REJECTIONS[case]
    data = assembly()
    mutate(data)
    error = rejection(data)
    assert expected in issue_at(error, path)
    assert isinstance(error, InputError)


def test_every_problem_is_reported_at_once() -> None:
    data = assembly()
    data["constraints"][0]["fixed"]["normal"] = [0, 0]
    data["constraints"][1]["type"] = "tangent"
    data["solver"] = "fast"
    paths = [issue.path for issue in rejection(data).issues]
    assert paths == ["solver", "constraints[0].fixed.normal", "constraints[1].type"]


def test_top_level_must_be_an_object() -> None:
    assert "expected a JSON object at the top level" in issue_at(rejection([assembly()]), "")


def test_message_names_the_file_and_every_issue(tmp_path: Path) -> None:
    data = assembly()
    data["constraints"][1]["fixed"]["direction"] = [0, 0, 0]
    path = write(tmp_path, data)
    with pytest.raises(InvalidTask) as info:
        load_task(path)
    assert info.value.file == str(path)
    text = str(info.value)
    assert text.startswith(f"{path}: invalid task file")
    assert "constraints[1].fixed.direction: a zero vector is not a direction" in text


# --- file-level problems ---------------------------------------------------------------------


def load_issues(path: Path, **kwargs: Any) -> list[str]:
    with pytest.raises(InvalidTask) as info:
        load_task(path, **kwargs)
    return [str(issue) for issue in info.value.issues]


def test_json_syntax_error_gives_line_and_column(tmp_path: Path) -> None:
    path = tmp_path / "task.json"
    path.write_text('{\n  "solver": "exact",\n  "constraints": [1,]\n}\n')
    (issue,) = load_issues(path)
    assert issue.startswith("not valid JSON: ")
    assert "line 3, column 21" in issue


@pytest.mark.parametrize("constant", ["NaN", "Infinity", "-Infinity"])
def test_non_finite_json_constants_are_refused(tmp_path: Path, constant: str) -> None:
    text = json.dumps(assembly()).replace('"radius": 0.02', f'"radius": {constant}', 1)
    path = tmp_path / "task.json"
    path.write_text(text)
    (issue,) = load_issues(path)
    assert f"'{constant}' is not a JSON number" in issue


def test_duplicate_keys_are_refused_with_their_path(tmp_path: Path) -> None:
    text = json.dumps(assembly()).replace(
        '"normal": [0, 0, -1]', '"normal": [0, 0, -1], "normal": [0, 0, 1]', 1
    )
    path = tmp_path / "task.json"
    path.write_text(text)
    assert load_issues(path) == [
        "constraints[0].fixed.normal: key 'normal' appears more than once in the same object"
    ]


def test_missing_unreadable_and_binary_files(tmp_path: Path) -> None:
    assert load_issues(tmp_path / "nope.json") == ["file not found"]
    assert load_issues(tmp_path) == ["is a directory, expected a file"]
    binary = tmp_path / "task.json"
    binary.write_bytes(b"\xff\xfe\x00{")
    assert load_issues(binary)[0].startswith("not UTF-8 text")


def test_utf8_byte_order_mark_is_accepted(tmp_path: Path) -> None:
    path = tmp_path / "task.json"
    path.write_bytes(b"\xef\xbb\xbf" + json.dumps(assembly()).encode())
    assert isinstance(load_task(path).task, Task)


@pytest.mark.parametrize("name", ["../outside.stl", "sub/../../outside.stl", "/etc/hostname"])
def test_mesh_outside_the_task_folder_needs_permission(tmp_path: Path, name: str) -> None:
    folder = tmp_path / "task"
    folder.mkdir()
    data = assembly()
    data["objectPoses"][1]["file"] = name
    path = write(folder, data)
    (issue,) = load_issues(path)
    assert issue.startswith("objectPoses[1].file: ")
    assert "outside the task file's folder" in issue
    assert "--allow-outside-files" in issue
    assert load_task(path, allow_outside_files=True).task.objects[1].file == name


def test_mesh_inside_a_subfolder_is_allowed(tmp_path: Path) -> None:
    data = assembly()
    data["objectPoses"][1]["file"] = "a/../b/mesh.stl"
    loaded = load_task(write(tmp_path, data))
    assert [w.path for w in loaded.warnings] == ["objectPoses[1].file"]


def test_format_path() -> None:
    assert format_path(()) == ""
    assert format_path(("constraints", 1, "fixed", "normal")) == "constraints[1].fixed.normal"
    assert format_path(("solver-params", "max-time")) == "solver-params.max-time"


def test_validation_does_not_mutate_input() -> None:
    data = assembly()
    before = copy.deepcopy(data)
    validate_task(data)
    assert data == before
