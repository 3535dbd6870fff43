"""The result file built from a Solution has the layout of spec/task-format.md."""

from __future__ import annotations

import json

import numpy as np
import pytest
from pydantic import ValidationError

from cstr.schemas.result import Result, failure_to_dict, solution_to_dict
from cstr.solver.errors import InconsistentConstraints
from cstr.solver.solution import (
    ConstraintReport,
    ManifoldInfo,
    Nullspace,
    ObjectSolution,
    Solution,
)


def _pose(x: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, 0.0, 0.2)
    return T


def make_solution(*, mixed: bool = False) -> Solution:
    if mixed:
        nullspace = Nullspace(
            dof=2,
            rotation=None,
            translation=None,
            manifold=ManifoldInfo("Tangent", 2, {"axis": np.array([0.0, 0.0, 1.0])}),
        )
    else:
        nullspace = Nullspace(
            dof=1,
            rotation=ManifoldInfo("OneParallel", 1, {"axes": np.array([[0.0, 0.0, 1.0]])}),
            translation=ManifoldInfo("Point", 0, {"point": [0.0, 0.0, 0.0]}),
        )
    return Solution(
        status="solved",
        solver="exact",
        objects=(
            ObjectSolution(0, "tree", True, np.eye(4), None),
            ObjectSolution(1, None, False, _pose(0.3), nullspace),
        ),
        constraints=(
            ConstraintReport(0, "c0", np.float64(0.0), np.True_),
            ConstraintReport(1, "axis", 1e-9, True, redundant=True, message="implied by c0"),
        ),
        dof=nullspace.dof,
        message=None,
        timing={"solve_ms": np.float64(0.05)},
    )


def test_separable_solution_matches_the_spec_layout() -> None:
    result = solution_to_dict(make_solution(), "tasks/assembly.json")
    assert list(result) == [
        "status",
        "solver",
        "task",
        "objects",
        "nullspace",
        "constraints",
        "timing",
    ]
    assert result["task"] == "tasks/assembly.json"
    fixed, moving = result["objects"]
    assert fixed == {"id": 0, "name": "tree", "fixed": True, "transformation": np.eye(4).tolist()}
    assert moving["transformation"][0] == [1.0, 0.0, 0.0, 0.3]
    assert moving["nullspace"] == {
        "dof": 1,
        "rotation": {"manifold": "OneParallel", "dof": 1, "axes": [[0.0, 0.0, 1.0]]},
        "translation": {"manifold": "Point", "dof": 0, "point": [0.0, 0.0, 0.0]},
    }
    assert result["nullspace"] == {"dof": 1}
    assert result["constraints"] == [
        {"index": 0, "name": "c0", "residual": 0.0, "satisfied": True},
        {
            "index": 1,
            "name": "axis",
            "residual": 1e-9,
            "satisfied": True,
            "redundant": True,
            "message": "implied by c0",
        },
    ]
    assert result["timing"] == {"solve_ms": 0.05}
    # Plain JSON types only, and the model accepts it unchanged.
    text = json.dumps(result, allow_nan=False)
    model = Result.model_validate(json.loads(text))
    assert model.objects[1].nullspace is not None
    assert model.objects[1].nullspace.rotation.axes == [[0.0, 0.0, 1.0]]  # type: ignore[union-attr]


def test_mixed_nullspace_has_one_manifold_entry() -> None:
    result = solution_to_dict(make_solution(mixed=True), "t.json")
    assert result["objects"][1]["nullspace"] == {
        "dof": 2,
        "manifold": {"manifold": "Tangent", "dof": 2, "axis": [0.0, 0.0, 1.0]},
    }
    Result.model_validate(json.loads(json.dumps(result)))


def test_message_is_written_when_set() -> None:
    solution = make_solution()._replace(status="not_converged", message="stopped at max-time")
    result = solution_to_dict(solution, "t.json")
    assert (result["status"], result["message"]) == ("not_converged", "stopped at max-time")
    assert "message" not in solution_to_dict(make_solution(), "t.json")


def test_failure_result_records_status_and_reason() -> None:
    error = InconsistentConstraints("c0", "c1", "the planes are parallel and 1 m apart")
    result = failure_to_dict(error, solver="exact", task_file="t.json")
    model = Result.model_validate(result)
    assert model.status == "inconsistent"
    assert "c0" in result["message"] and "c1" in result["message"]
    assert model.objects == [] and model.nullspace is None


@pytest.mark.parametrize(
    "nullspace",
    [
        {"dof": 1, "rotation": {"manifold": "OneParallel", "dof": 1}},
        {
            "dof": 1,
            "rotation": {"manifold": "OneParallel", "dof": 1},
            "translation": {"manifold": "Point", "dof": 0},
            "manifold": {"manifold": "Tangent", "dof": 2},
        },
        {"dof": -1, "manifold": {"manifold": "Tangent", "dof": 2}},
    ],
)
def test_result_model_refuses_malformed_nullspaces(nullspace: dict) -> None:
    result = solution_to_dict(make_solution(), "t.json")
    result["objects"][1]["nullspace"] = nullspace
    with pytest.raises(ValidationError):
        Result.model_validate(result)


def test_result_model_refuses_unknown_status_and_keys() -> None:
    result = solution_to_dict(make_solution(), "t.json")
    with pytest.raises(ValidationError):
        Result.model_validate({**result, "status": "ok"})
    with pytest.raises(ValidationError):
        Result.model_validate({**result, "extra": 1})
