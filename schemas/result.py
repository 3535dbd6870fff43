"""The result file: its pydantic model and the builder from a solver's Solution.

The model (:class:`Result`) documents the format (its JSON Schema is committed
as ``schemas/result.schema.json``) and lets tests check what the CLI writes;
:func:`solution_to_dict` and :func:`failure_to_dict` build the JSON-ready
dictionary the CLI writes (spec/task-format.md, "Result file").
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from cstr.schemas.names import STATUSES
from cstr.schemas.task import Mat4, SolverName

if TYPE_CHECKING:
    from cstr.solver.errors import NoSolution
    from cstr.solver.solution import ManifoldInfo, Nullspace, Solution

__all__ = [
    "Status",
    "ManifoldEntry",
    "ObjectNullspace",
    "ResultObject",
    "TotalNullspace",
    "ResultConstraint",
    "ResultRobot",
    "ResultEnvironment",
    "Result",
    "solution_to_dict",
    "failure_to_dict",
]

Status = Literal[STATUSES]  # type: ignore[valid-type]
"""Outcome of a solve; every status but ``solved`` exits with code 1."""

_CONFIG = ConfigDict(extra="forbid", strict=True, use_attribute_docstrings=True)


class ManifoldEntry(BaseModel):
    """A manifold of free motion: its name, DoF and defining vectors (world frame).

    Besides ``manifold`` and ``dof`` it carries the manifold's own parameters,
    e.g. ``axes`` for OneParallel or ``point``/``normal`` for a Plane.
    """

    model_config = ConfigDict(extra="allow", strict=True, use_attribute_docstrings=True)

    manifold: str
    """Manifold name (thesis Tables 2.4, 2.5), e.g. ``OneParallel``, ``Plane``, ``Point``."""
    dof: int = Field(ge=0)
    """Dimension of the manifold."""


class ObjectNullspace(BaseModel):
    """Free motion left to one constrained object (thesis Section 2.4.1).

    Separable: ``rotation`` and ``translation``; mixed: one ``manifold``.
    """

    model_config = _CONFIG

    dof: int = Field(ge=0)
    """Free degrees of freedom of the object's pose."""
    rotation: ManifoldEntry | None = None
    """The rotation submanifold (separable nullspace)."""
    translation: ManifoldEntry | None = None
    """The translation submanifold (separable nullspace)."""
    manifold: ManifoldEntry | None = None
    """The mixed rotation-translation manifold (non-separable nullspace)."""

    @model_validator(mode="after")
    def _one_form(self) -> ObjectNullspace:
        separable = self.rotation is not None and self.translation is not None
        partial = (self.rotation is None) != (self.translation is None)
        if partial or separable == (self.manifold is not None):
            raise ValueError("give 'rotation' and 'translation', or 'manifold' alone")
        return self


class ResultObject(BaseModel):
    """One object of the task after solving."""

    model_config = _CONFIG

    id: int
    """The object's id, as in the task."""
    name: str | None = None
    """The object's name, as in the task."""
    fixed: bool
    """True for the task's fixed object, which keeps its pose."""
    transformation: Mat4
    """The solved pose, in the same frame as the task's poses."""
    nullspace: ObjectNullspace | None = None
    """Free motion left to the object; absent for the fixed object."""


class TotalNullspace(BaseModel):
    """Free motion left to the whole task."""

    model_config = _CONFIG

    dof: int = Field(ge=0)
    """Sum of the constrained objects' nullspace DoF."""


class ResultConstraint(BaseModel):
    """How well one constraint of the task holds in the solution."""

    model_config = _CONFIG

    index: int = Field(ge=0)
    """Position of the constraint in the task's ``constraints`` list."""
    name: str
    """The constraint's name (its own, or one the solver gave it)."""
    residual: float
    """Violation in the constraint's own units (m or rad); 0 inside its bounds."""
    satisfied: bool
    """Whether the residual is within tolerance."""
    redundant: Literal[True] | None = None
    """Present (true) when the constraint is implied by the others."""
    message: str | None = None
    """A note from the solver about this constraint."""


class ResultRobot(BaseModel):
    """One robot after solving: its joint configuration (extension)."""

    model_config = _CONFIG

    name: str
    """The robot's name, as in the task."""
    model: str
    """The robot model."""
    joints: list[str]
    """Joint names, in configuration order."""
    configuration: list[float]
    """The solved joint positions (rad or m)."""
    start: list[float]
    """The start configuration (rad or m)."""


class ResultEnvironment(BaseModel):
    """How one environment constraint or goal holds (extension, thesis Table 2.6)."""

    model_config = _CONFIG

    index: int = Field(ge=0)
    """Position of the entry in the task's ``environment`` list."""
    name: str
    """The entry's name (its own, or one the solver gave it)."""
    type: str
    """The entry's type (``collision``, ``manipulability``, ...)."""
    value: float
    """Its measure: least distance (m), manipulability, share of a speed limit used, or the
    goal's value."""
    residual: float
    """Violation (m for distances, the term's units otherwise); 0 inside bounds and for goals."""
    satisfied: bool
    """Whether the residual is within tolerance."""
    message: str | None = None
    """A note from the solver about this entry."""


class Result(BaseModel):
    """A whole result file (spec/task-format.md, "Result file")."""

    model_config = _CONFIG

    status: Status
    """``solved``, or why there is no solution."""
    solver: SolverName
    """The solver that ran."""
    task: str
    """The task file, as named on the command line."""
    message: str | None = None
    """Why there is no solution, or a note from the solver."""
    objects: list[ResultObject] = Field(default_factory=list)
    """The task's objects with their solved poses; empty when there is no solution."""
    nullspace: TotalNullspace | None = None
    """Free motion left to the whole task; absent when there is no solution."""
    constraints: list[ResultConstraint] = Field(default_factory=list)
    """One entry per constraint of the task, in task order."""
    timing: dict[str, float] = Field(default_factory=dict)
    """Durations in ms, e.g. ``solve_ms``."""
    robots: list[ResultRobot] | None = None
    """Each robot's solved configuration, for tasks with robots."""
    environment: list[ResultEnvironment] | None = None
    """One entry per ``environment`` entry of the task, for tasks with robots."""


def _jsonable(value: Any) -> Any:
    """Turn numpy arrays and scalars (anything with ``tolist``) into plain JSON values."""
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    return value


def _manifold(info: ManifoldInfo) -> dict[str, Any]:
    params = {k: _jsonable(v) for k, v in info.params.items() if k not in ("manifold", "dof")}
    return {"manifold": info.name, "dof": int(info.dof), **params}


def _nullspace(nullspace: Nullspace) -> dict[str, Any]:
    out: dict[str, Any] = {"dof": int(nullspace.dof)}
    if nullspace.manifold is not None:
        out["manifold"] = _manifold(nullspace.manifold)
    else:
        if nullspace.rotation is not None:
            out["rotation"] = _manifold(nullspace.rotation)
        if nullspace.translation is not None:
            out["translation"] = _manifold(nullspace.translation)
    return out


def solution_to_dict(solution: Solution, task_file: str | os.PathLike[str]) -> dict[str, Any]:
    """Build the result file's JSON object from a solver's :class:`Solution`.

    Args:
        solution: What :func:`cstr.solver.api.solve_task` returned.
        task_file: The task file as the user named it (written to ``task``).

    Returns:
        A JSON-ready dict in the layout of :class:`Result`.
    """
    out: dict[str, Any] = {
        "status": solution.status,
        "solver": solution.solver,
        "task": os.fspath(task_file),
    }
    if solution.message:
        out["message"] = solution.message
    objects = []
    for obj in solution.objects:
        entry: dict[str, Any] = {
            "id": int(obj.id),
            "name": obj.name,
            "fixed": bool(obj.fixed),
            "transformation": [[float(x) for x in row] for row in obj.T_world_object],
        }
        if obj.nullspace is not None:
            entry["nullspace"] = _nullspace(obj.nullspace)
        objects.append(entry)
    out["objects"] = objects
    out["nullspace"] = {"dof": int(solution.dof)}
    constraints = []
    for report in solution.constraints:
        item: dict[str, Any] = {
            "index": int(report.index),
            "name": report.name,
            "residual": float(report.residual),
            "satisfied": bool(report.satisfied),
        }
        if report.redundant:
            item["redundant"] = True
        if report.message:
            item["message"] = report.message
        constraints.append(item)
    out["constraints"] = constraints
    out["timing"] = {str(k): float(v) for k, v in solution.timing.items()}
    if solution.robots:
        out["robots"] = [
            {
                "name": r.name,
                "model": r.model,
                "joints": list(r.joints),
                "configuration": [float(v) for v in r.configuration],
                "start": [float(v) for v in r.start],
            }
            for r in solution.robots
        ]
        out["environment"] = [
            {
                "index": int(e.index),
                "name": e.name,
                "type": e.type,
                "value": float(e.value),
                "residual": float(e.residual),
                "satisfied": bool(e.satisfied),
                **({"message": e.message} if e.message else {}),
            }
            for e in solution.environment
        ]
    return out


def failure_to_dict(
    error: NoSolution, *, solver: str, task_file: str | os.PathLike[str]
) -> dict[str, Any]:
    """Build the result file's JSON object for a solve that raised :class:`NoSolution`.

    Args:
        error: The exception; its ``status`` and message are written.
        solver: The solver that was asked to run.
        task_file: The task file as the user named it.

    Returns:
        A JSON-ready dict in the layout of :class:`Result`, with no objects.
    """
    return {
        "status": error.status,
        "solver": solver,
        "task": os.fspath(task_file),
        "message": str(error),
        "objects": [],
        "constraints": [],
        "timing": {},
    }
