"""The solver's view of a task: objects, features and constraints as numpy data.

:func:`build_problem` is the only place that reads the pydantic task model;
everything downstream works on the NamedTuples defined here.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from cstr.solver.catalogue import DIRECTED_KEY, split_geometries
from cstr.solver.geometry.features import Feature, feature
from cstr.solver.geometry.tolerances import REPORT_TOL

if TYPE_CHECKING:
    from cstr.schemas.task import Constraint as ConstraintModel
    from cstr.schemas.task import Feature as FeatureModel
    from cstr.schemas.task import Task
    from cstr.solver.robot.scene import Scene

__all__ = ["ObjectSpec", "ConstraintSpec", "Problem", "build_problem"]


class ObjectSpec(NamedTuple):
    """One object: its id, name, initial pose (4, 4) in the world frame and whether it is fixed."""

    id: int
    name: str | None
    T_world_object: np.ndarray
    fixed: bool
    file: str | None = None

    @property
    def label(self) -> str:
        """A name for messages: ``"bearing"`` or ``"object 1"``."""
        return self.name or f"object {self.id}"


class ConstraintSpec(NamedTuple):
    """One constraint between a feature of the fixed side and one of the constrained side.

    ``fixed``/``constrained`` are in the frames of objects ``fixed_object`` /
    ``constrained_object``. ``value``/``lower``/``upper`` are the bounds
    (metres or radians); ``target`` is the (4, 4) relative pose of a
    ``transform`` constraint.
    """

    index: int
    name: str
    geometries: str
    type: str
    flip: bool
    fixed: Feature
    constrained: Feature
    fixed_object: int
    constrained_object: int
    priority: int = 1
    value: float | None = None
    lower: float | None = None
    upper: float | None = None
    target: np.ndarray | None = None


class Problem(NamedTuple):
    """A whole task: objects by id, constraints in file order, tolerances."""

    objects: dict[int, ObjectSpec]
    constraints: tuple[ConstraintSpec, ...]
    fixed_id: int
    solver: str
    constraint_tol: float = REPORT_TOL
    task_file: Path | None = None
    params: dict[str, Any] | None = None


def _feature(kind: str, f: FeatureModel, named: Mapping[int, Mapping[str, Feature]]) -> Feature:
    if f.feature is not None:  # a tool's named feature, in the tool (= object) frame
        return named[f.pose_index][f.feature]
    key = DIRECTED_KEY[kind]
    axis = None if key is None else getattr(f, key)
    return feature(
        kind,
        point=None if f.point is None else np.asarray(f.point, dtype=float),
        axis=None if axis is None else np.asarray(axis, dtype=float),
        radius=f.radius,
        height=f.height,
        transformation=None if f.transformation is None else np.asarray(f.transformation),
    )


def _constraint(
    index: int, c: ConstraintModel, named: Mapping[int, Mapping[str, Feature]]
) -> ConstraintSpec:
    pair = split_geometries(c.geometries)
    assert pair is not None  # validated by the schema
    return ConstraintSpec(
        index=index,
        name=c.name or f"c{index}",
        geometries=c.geometries,
        type=c.type,
        flip=c.flip,
        fixed=_feature(pair[0], c.fixed, named),
        constrained=_feature(pair[1], c.constrained, named),
        fixed_object=c.fixed.pose_index,
        constrained_object=c.constrained.pose_index,
        priority=c.priority,
        value=c.value,
        lower=c.min,
        upper=c.max,
        target=None if c.transformation is None else np.asarray(c.transformation, dtype=float),
    )


def build_problem(task: Task, task_file: Path | None = None, scene: Scene | None = None) -> Problem:
    """Turn a validated task model into a :class:`Problem`.

    Objects implied only by a ``poseIndex`` (no ``objectPoses``) start at the
    identity. A task with a single object has it fixed. With a ``scene``
    (:func:`cstr.solver.robot.scene.build_scene`), tool-bound and grasped
    objects start where the robots' start configurations put them, and named
    tool features are resolved.
    """
    objects = {
        o.id: ObjectSpec(o.id, o.name, np.asarray(o.transformation, dtype=float), False, o.file)
        for o in task.objects
    }
    named: Mapping[int, Mapping[str, Feature]] = {}
    if scene is not None and scene.robots:
        for obj, T in scene.object_poses(scene.start).items():
            objects[obj] = objects[obj]._replace(T_world_object=T)
        named = scene.tool_features
    fixed_id = task.fixed_pose_id if task.fixed_pose_id is not None else next(iter(objects))
    objects[fixed_id] = objects[fixed_id]._replace(fixed=True)
    params = task.solver_params
    return Problem(
        objects=objects,
        constraints=tuple(_constraint(i, c, named) for i, c in enumerate(task.constraints)),
        fixed_id=fixed_id,
        solver=task.solver,
        constraint_tol=params.constraint_tol,
        task_file=task_file,
        params=params.model_dump(by_alias=True, exclude_unset=True),  # unset: the defaults
    )
