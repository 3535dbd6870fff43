"""The task file as typed, validated pydantic models (spec/task-format.md, "Task file").

The format is the one of thesis Section 3.7.2 (Listings 3.1-3.3): constraints
between features of objects, the objects' starting poses and the solver's
parameters. Which geometry pairs and constraint types exist, and which keys a
feature of each kind carries, is read from :mod:`cstr.solver.catalogue`; this
module only checks a file against it.

Validation errors raised here are pydantic ``ValidationError``s;
:func:`cstr.schemas.loader.load_task` turns them into
:class:`cstr.solver.errors.InvalidTask` with JSON paths and plain messages.
Checks that concern several keys at once report through :func:`_fail`, which
carries each problem's own location so the loader can name the exact key.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any, Literal

from pydantic import (
    BaseModel,
    Field,
    ValidationInfo,
    field_validator,
    model_validator,
)
from pydantic_core import PydanticCustomError

from cstr.schemas.fields import (
    IDENTITY,
    ISSUES_ERROR,
    MODEL_CONFIG,
    RIGID_TOL,
    ZERO_VECTOR_TOL,
    Mat4,
    Vec3,
    fail,
)
from cstr.schemas.names import SOLVER_NAMES
from cstr.schemas.robots import (
    EnvironmentConstraint,
    Obstacle,
    PoseKey,
    RobotEntry,
    timeline_issues,
)
from cstr.solver.catalogue import (
    CONSTRAINT_TYPES,
    FEATURE_KEYS,
    SIGNED_DISTANCE,
    Bounds,
    constraint_types_for,
    split_geometries,
)

__all__ = [
    "RIGID_TOL",
    "ZERO_VECTOR_TOL",
    "IDENTITY",
    "ISSUES_ERROR",
    "Vec3",
    "Mat4",
    "SolverName",
    "Feature",
    "Constraint",
    "ObjectPose",
    "SolverParams",
    "Reference",
    "Control",
    "Task",
    "feature_key_names",
]

SolverName = Literal[SOLVER_NAMES]  # type: ignore[valid-type]
"""The solvers a task may name."""


class Feature(BaseModel):
    """A feature (point, line, plane, circle, cylinder, sphere or frame) of one object.

    Coordinates are in the frame of the object ``poseIndex`` names. Which keys
    must be present depends on the feature kind, given by the constraint's
    ``geometries``; :class:`Constraint` checks that against the catalogue.
    """

    model_config = MODEL_CONFIG

    pose_index: int = Field(alias="poseIndex")
    """Id of the object the feature belongs to."""
    point: Vec3 | None = None
    """A point on the feature (m): a point's position, a line's or cylinder's point on the axis,
    a plane's point, a circle's or sphere's centre."""
    normal: Vec3 | None = None
    """Normal of a plane or circle; need not be unit length, must not be zero."""
    direction: Vec3 | None = None
    """Axis direction of a line or cylinder; need not be unit length, must not be zero."""
    radius: float | None = Field(default=None, gt=0)
    """Radius of a circle, cylinder or sphere (m)."""
    height: float | None = Field(default=None, gt=0)
    """Height of a cylinder, centred on ``point`` (m); unbounded when absent."""
    transformation: Mat4 | None = None
    """Pose of a frame feature relative to its object."""
    feature: str | None = None
    """A named feature of the tool bound to this object (``robots[].tools[]``), e.g.
    ``"tcp"``; it replaces the coordinate keys (extension)."""

    @field_validator("normal", "direction")
    @classmethod
    def _nonzero(cls, value: tuple[float, ...] | None) -> tuple[float, ...] | None:
        if value is not None and math.sqrt(sum(x * x for x in value)) <= ZERO_VECTOR_TOL:
            raise PydanticCustomError("zero_vector", "a zero vector is not a direction")
        return value

    def given_keys(self) -> set[str]:
        """File keys of this feature that hold a value (``poseIndex`` excluded)."""
        return {
            info.alias or name
            for name, info in type(self).model_fields.items()
            if name not in ("pose_index", "feature") and getattr(self, name) is not None
        }


def feature_key_names(kind: str) -> list[str]:
    """The file keys a feature of ``kind`` may carry, in a stable order, ``poseIndex`` last.

    Args:
        kind: A feature kind of :data:`cstr.solver.catalogue.FEATURE_KEYS`.

    Returns:
        Key names ordered as the fields of :class:`Feature`, e.g.
        ``["point", "normal", "poseIndex"]`` for a plane.
    """
    keys = FEATURE_KEYS[kind]
    allowed = keys.required | keys.optional
    return [name for name in Feature.model_fields if name in allowed] + ["poseIndex"]


def _names(values: Iterable[str]) -> str:
    return ", ".join(values)


class Constraint(BaseModel):
    """One geometric constraint between a feature of a fixed and of a constrained object.

    ``geometries`` is ``"<fixed kind>_<constrained kind>"`` and ``type`` one of
    the types the catalogue lists for that pair (thesis Tables 2.2, 3.3).
    """

    model_config = MODEL_CONFIG

    geometries: str = Field(json_schema_extra={"enum": list(CONSTRAINT_TYPES)})
    """The feature pair, ``"<fixed>_<constrained>"``, e.g. ``plane_plane``, ``line_point``."""
    type: str = Field(
        json_schema_extra={
            "enum": sorted({name for types in CONSTRAINT_TYPES.values() for name in types})
        }
    )
    """The constraint type; which types a pair accepts is checked against the catalogue."""
    flip: bool = False
    """Relative direction of directed features (spec/task-format.md, the ``flip`` table)."""
    fixed: Feature
    """The feature of the object the constraint is relative to."""
    constrained: Feature
    """The feature of the object whose pose the constraint restricts."""
    priority: int = Field(default=1, ge=1)
    """1 is the highest priority."""
    name: str | None = None
    """A name used in messages and results."""
    value: float | None = None
    """Exact distance (m) or angle (rad) for types that take bounds."""
    min: float | None = None
    """Lower bound of a distance (m) or angle (rad)."""
    max: float | None = None
    """Upper bound of a distance (m) or angle (rad)."""
    transformation: Mat4 | None = None
    """The target pose of the constrained frame relative to the fixed frame (``transform``)."""

    @field_validator("geometries")
    @classmethod
    def _known_pair(cls, value: str) -> str:
        if value in CONSTRAINT_TYPES:
            return value
        parts = split_geometries(value)
        hint = ""
        if parts is not None and f"{parts[1]}_{parts[0]}" in CONSTRAINT_TYPES:
            hint = f"the fixed feature comes first: did you mean '{parts[1]}_{parts[0]}'? "
        raise PydanticCustomError(
            "geometries",
            "no geometry pair '{pair}' ({hint}valid: {valid})",
            {"pair": value, "hint": hint, "valid": _names(CONSTRAINT_TYPES)},
        )

    @field_validator("type")
    @classmethod
    def _known_type(cls, value: str, info: ValidationInfo) -> str:
        pair = info.data.get("geometries")
        if pair is None:  # the pair itself is invalid and reported already
            return value
        types = constraint_types_for(pair)
        if value not in types:
            raise PydanticCustomError(
                "constraint_type",
                "'{pair}' has no constraint type '{type}' (valid: {valid})",
                {"pair": pair, "type": value, "valid": _names(types)},
            )
        return value

    @model_validator(mode="after")
    def _matches_catalogue(self) -> Constraint:
        issues: list[tuple[tuple[str | int, ...], str]] = []
        kinds = split_geometries(self.geometries)
        assert kinds is not None  # every catalogue pair splits (internal invariant)
        for side, kind, feature in (
            ("fixed", kinds[0], self.fixed),
            ("constrained", kinds[1], self.constrained),
        ):
            keys = FEATURE_KEYS[kind]
            given = feature.given_keys()
            expected = _names(feature_key_names(kind))
            if feature.feature is not None:
                issues.extend(
                    ((side, key), f"give either 'feature' or '{key}', not both")
                    for key in sorted(given)
                )
                continue
            for key in sorted(keys.required - given):
                issues.append(((side, key), f"missing key '{key}' (a {kind} has: {expected})"))
            for key in sorted(given - keys.required - keys.optional):
                issues.append(
                    ((side, key), f"unknown key '{key}' for a {kind} (expected one of: {expected})")
                )
        issues.extend(self._bounds_issues())
        if issues:
            fail(issues)
        return self

    def _bounds_issues(self) -> list[tuple[tuple[str | int, ...], str]]:
        """Check value/min/max/transformation against the bounds the type takes."""
        bounds = CONSTRAINT_TYPES[self.geometries][self.type]
        given = [key for key in ("value", "min", "max") if getattr(self, key) is not None]
        issues: list[tuple[tuple[str | int, ...], str]] = []
        if bounds is not Bounds.TRANSFORM and self.transformation is not None:
            issues.append(
                (
                    ("transformation",),
                    f"a '{self.type}' constraint takes no 'transformation' (only 'transform' does)",
                )
            )
        if bounds is Bounds.TRANSFORM:
            if self.transformation is None:
                issues.append(
                    (
                        ("transformation",),
                        "missing key 'transformation' (the target pose of "
                        "the constrained frame relative to the fixed frame)",
                    )
                )
            issues.extend(((key,), f"a '{self.type}' constraint takes no '{key}'") for key in given)
        elif bounds is Bounds.NONE:
            issues.extend(((key,), f"a '{self.type}' constraint takes no '{key}'") for key in given)
        elif bounds is Bounds.VALUE_OR_RANGE:
            if not given:
                message = f"a '{self.type}' constraint needs 'value', or 'min' and/or 'max'"
                issues.append(((), message))
            elif self.value is not None and len(given) > 1:
                issues.append((("value",), "give either 'value' or 'min'/'max', not both"))
            if self.min is not None and self.max is not None and self.min > self.max:
                issues.append((("min",), f"min ({self.min:g}) is greater than max ({self.max:g})"))
            if self.type == "distance" and self.geometries not in SIGNED_DISTANCE:
                issues.extend(
                    (
                        (key,),
                        f"a {self.geometries} distance is not signed: it must be >= 0, "
                        f"got {getattr(self, key):g}",
                    )
                    for key in given
                    if getattr(self, key) < 0
                )
            if self.type == "angle":
                issues.extend(
                    ((key,), f"an angle must be in [0, pi] radians, got {getattr(self, key):g}")
                    for key in given
                    if not 0.0 <= getattr(self, key) <= math.pi
                )
        return issues


class ObjectPose(BaseModel):
    """An object of the task and its starting pose (thesis Listing 3.2)."""

    model_config = MODEL_CONFIG

    id: int
    """The object's id, referred to by features' ``poseIndex`` and by ``fixedPoseId``."""
    name: str | None = None
    """A name used in messages and results."""
    file: str | None = None
    """A mesh file (STL, OBJ, PLY, ...), relative to the task file's folder."""
    transformation: Mat4 = IDENTITY
    """Starting pose of the object in the world frame."""
    attached_to: int | None = Field(default=None, alias="attachedTo")
    """Id of a tool-bound object that holds this one (a grasped object); it keeps its start
    pose relative to the tool (extension)."""


class SolverParams(BaseModel):
    """Parameters of the iterative solvers' NLopt runs (thesis Listing 3.3, Section 3.5.4).

    The first five keys are the thesis' own; ``f-tol-abs``, ``x-tol-abs``,
    ``max-evals``, ``algorithm`` and ``restarts`` are our extensions. Each
    NLopt run of a solve (one per priority level, and one per restart) gets the
    same limits.
    """

    model_config = MODEL_CONFIG

    f_tol: float = Field(default=1e-8, ge=0, alias="f-tol")
    """Relative tolerance on the change of the objective function (0 disables it; the default
    is the thesis' evaluation setting, Section 4.7)."""
    x_tol: float = Field(default=1e-8, ge=0, alias="x-tol")
    """Relative tolerance on the change of the optimisation variables (0 disables it; the
    default is the thesis' evaluation setting, Section 4.7)."""
    constraint_tol: float = Field(default=1e-6, ge=0, alias="constraint-tol")
    """Largest violation (m or rad) at which a constraint counts as satisfied."""
    stopval: float = Field(default=1e-6, ge=0, alias="stopval")
    """Stop as soon as a pose satisfying the constraints is closer than this to the
    initial pose (the distance of thesis eq. 3.5)."""
    max_time: float = Field(default=0.05, gt=0, alias="max-time")
    """Time limit of one optimisation (s)."""
    f_tol_abs: float = Field(default=1e-14, ge=0, alias="f-tol-abs")
    """Absolute tolerance on the change of the objective function (0 disables it)."""
    x_tol_abs: float = Field(default=1e-10, ge=0, alias="x-tol-abs")
    """Absolute tolerance on the change of every optimisation variable (0 disables it)."""
    max_evals: int | None = Field(default=None, ge=1, alias="max-evals")
    """Largest number of objective evaluations of one optimisation (no limit when absent)."""
    algorithm: Literal["slsqp", "cobyla"] = "slsqp"
    """NLopt back end: derivative-based SLSQP or derivative-free COBYLA (thesis Section 3.5)."""
    restarts: int = Field(default=0, ge=0)
    """Extra runs from random perturbations of the initial poses (seeded by ``--seed``);
    the best feasible solution is kept."""
    samples: int = Field(default=100, ge=0)
    """Hybrid solver: poses drawn on an object's nullspace manifold (direct sampling,
    Algorithm 4) when the projection of the current pose is out of the robot's reach."""
    ik_budget: float = Field(default=0.005, gt=0, alias="ik-budget")
    """Hybrid solver: time budget (s) of each inverse-kinematics solve."""


class Reference(BaseModel):
    """A trajectory for a robot frame to follow at low priority (``cstr control``)."""

    model_config = MODEL_CONFIG

    robot: str | None = None
    """Name of the robot (``robots[].name``); may be left out when there is one robot."""
    frame: str = "tool"
    """The frame that follows: ``tool`` (the robot's first tool), a tool's ``poseId`` as text,
    or a frame of the robot model."""
    waypoints: list[PoseKey] = Field(min_length=1)
    """World poses of the frame at increasing times, interpolated like an obstacle timeline."""
    priority: int | None = Field(default=None, ge=1)
    """Priority of the goal (default: below every goal of the task)."""
    rotation_weight: float = Field(default=0.1, ge=0, alias="rotationWeight")
    """Metres per radian of the orientation error (0: follow the position only)."""

    @model_validator(mode="after")
    def _times(self) -> Reference:
        issues = timeline_issues(self.waypoints, "waypoints")
        if issues:
            fail(issues)
        return self


class Control(BaseModel):
    """Settings of the real-time controller ``cstr control`` (thesis Chapter 4, Section 4.7.2)."""

    model_config = MODEL_CONFIG

    rate: float = Field(default=100.0, gt=0)
    """Control rate (Hz); one solve per period ``1 / rate``."""
    duration: float | None = Field(default=None, gt=0)
    """Length of the run (s); default: the last key of the obstacle timelines and the
    reference, else 1 s."""
    solver: Literal["quaternions", "axis-angles", "hybrid"] | None = None
    """Solver of each tick (default: the task's ``solver`` when it is one of these, else
    ``quaternions``)."""
    reference: Reference | None = None
    """A trajectory for a robot frame to follow, as a low-priority goal."""


class Task(BaseModel):
    """A whole task file: solver, objects, constraints and solver parameters.

    When ``objectPoses`` is empty the objects are those the features'
    ``poseIndex`` values name, at the identity pose (:attr:`objects`).
    """

    model_config = MODEL_CONFIG

    solver: SolverName = "exact"
    """Which solver to run: exact, quaternions, axis-angles (iterative) or hybrid."""
    fixed_pose_id: int | None = Field(default=None, alias="fixedPoseId")
    """Id of the object that does not move; required when there is more than one object."""
    object_poses: list[ObjectPose] = Field(default_factory=list, alias="objectPoses")
    """The objects and their starting poses."""
    constraints: list[Constraint] = Field(min_length=1)
    """The constraints to satisfy (at least one)."""
    solver_params: SolverParams = Field(default_factory=SolverParams, alias="solver-params")
    """Parameters of the iterative solvers."""
    robots: list[RobotEntry] = Field(default_factory=list)
    """Robots of the scene and the tools they carry (extension, README "Robots")."""
    obstacles: list[Obstacle] = Field(default_factory=list)
    """Shapes the robots keep away from (extension)."""
    environment: list[EnvironmentConstraint] = Field(default_factory=list)
    """Robot and workcell constraints and goals, thesis Table 2.6 (extension)."""
    control: Control | None = None
    """Settings of ``cstr control``: rate, duration, solver, reference trajectory (extension)."""
    meta: dict[str, Any] | None = None
    """Free-form data for the user; the only place unknown keys are allowed."""

    @property
    def objects(self) -> tuple[ObjectPose, ...]:
        """The task's objects: ``objectPoses``, or those implied by the features, by id."""
        if self.object_poses:
            return tuple(self.object_poses)
        ids = sorted({f.pose_index for c in self.constraints for f in (c.fixed, c.constrained)})
        return tuple(ObjectPose(id=i) for i in ids)

    @model_validator(mode="after")
    def _cross_check(self) -> Task:
        issues: list[tuple[tuple[str | int, ...], str]] = []
        first_seen: dict[int, int] = {}
        for i, obj in enumerate(self.object_poses):
            if obj.id in first_seen:
                issues.append(
                    (
                        ("objectPoses", i, "id"),
                        f"duplicate object id {obj.id} (also objectPoses[{first_seen[obj.id]}])",
                    )
                )
            else:
                first_seen[obj.id] = i
        ids = [obj.id for obj in self.objects]
        listed = _names(str(i) for i in dict.fromkeys(ids))
        for i, c in enumerate(self.constraints):
            if self.object_poses:
                for side, feature in (("fixed", c.fixed), ("constrained", c.constrained)):
                    if feature.pose_index not in first_seen:
                        issues.append(
                            (
                                ("constraints", i, side, "poseIndex"),
                                f"no object with id {feature.pose_index} (objects: {listed})",
                            )
                        )
            if c.fixed.pose_index == c.constrained.pose_index:
                issues.append(
                    (
                        ("constraints", i, "constrained", "poseIndex"),
                        f"the constrained feature must be on another object than the fixed one "
                        f"(both are on object {c.fixed.pose_index})",
                    )
                )
        if self.fixed_pose_id is None:
            if len(ids) > 1:
                issues.append(
                    (
                        ("fixedPoseId",),
                        f"missing key 'fixedPoseId': required when the task has more than one "
                        f"object (objects: {listed})",
                    )
                )
        elif self.fixed_pose_id not in ids:
            issues.append(
                (("fixedPoseId",), f"no object with id {self.fixed_pose_id} (objects: {listed})")
            )
        issues.extend(self._scene_issues(first_seen))
        if issues:
            fail(issues)
        return self

    def bound_objects(self) -> dict[int, tuple[int, int]]:
        """Object id -> (robot index, tool index) of every tool-bound object."""
        return {
            mount.pose_id: (r, t)
            for r, robot in enumerate(self.robots)
            for t, mount in enumerate(robot.tools)
        }

    def _scene_issues(self, first_seen: dict[int, int]) -> list[tuple[tuple[str | int, ...], str]]:
        """Cross-checks of robots, tools, attached objects, obstacles and environment entries."""
        issues: list[tuple[tuple[str | int, ...], str]] = []
        ids = [obj.id for obj in self.objects]
        listed = _names(str(i) for i in dict.fromkeys(ids))
        robot_names: dict[str, int] = {}
        bound: dict[int, tuple[int, int]] = {}
        for r, robot in enumerate(self.robots):
            if robot.name in robot_names:
                issues.append((("robots", r, "name"), f"duplicate robot name '{robot.name}'"))
            robot_names.setdefault(robot.name, r)
            for t, mount in enumerate(robot.tools):
                loc: tuple[str | int, ...] = ("robots", r, "tools", t, "poseId")
                if mount.pose_id not in ids:
                    issues.append((loc, f"no object with id {mount.pose_id} (objects: {listed})"))
                elif mount.pose_id in bound:
                    issues.append((loc, f"object {mount.pose_id} is bound to two tools"))
                elif mount.pose_id == self.fixed_pose_id:
                    issues.append(
                        (loc, f"object {mount.pose_id} is the fixed object; a tool moves")
                    )
                bound.setdefault(mount.pose_id, (r, t))
        for i, obj in enumerate(self.object_poses):
            if obj.id in bound and "transformation" in obj.model_fields_set:
                issues.append(
                    (
                        ("objectPoses", i, "transformation"),
                        f"object {obj.id} is a robot's tool: its pose follows from the robot's "
                        "start configuration; remove 'transformation'",
                    )
                )
            if obj.attached_to is None:
                continue
            loc = ("objectPoses", i, "attachedTo")
            if obj.attached_to not in bound:
                tools = _names(str(k) for k in bound) or "none"
                issues.append(
                    (loc, f"object {obj.attached_to} is not bound to a tool (tools: {tools})")
                )
            elif obj.id in bound or obj.id == self.fixed_pose_id:
                issues.append((loc, f"object {obj.id} cannot be attached: it is a tool or fixed"))
        for c, entry in enumerate(self.constraints):
            for side, feat in (("fixed", entry.fixed), ("constrained", entry.constrained)):
                if feat.feature is not None and feat.pose_index not in bound:
                    issues.append(
                        (
                            ("constraints", c, side, "feature"),
                            f"object {feat.pose_index} is not bound to a tool, so it has no "
                            "named features; give its coordinates",
                        )
                    )
        seen_obstacles: set[str] = set()
        for o, obstacle in enumerate(self.obstacles):
            if obstacle.name in seen_obstacles:
                issues.append((("obstacles", o, "name"), f"duplicate obstacle '{obstacle.name}'"))
            seen_obstacles.add(obstacle.name)
        robots = _names(robot_names) or "none"
        for e, env in enumerate(self.environment):
            if env.robot is None:
                if len(self.robots) != 1:
                    issues.append(
                        (
                            ("environment", e, "robot"),
                            f"missing key 'robot': required unless the task has exactly one "
                            f"robot (robots: {robots})",
                        )
                    )
            elif env.robot not in robot_names:
                issues.append(
                    (("environment", e, "robot"), f"no robot '{env.robot}' (robots: {robots})")
                )
            for k, name in enumerate(env.obstacles or ()):
                if name not in seen_obstacles:
                    issues.append(
                        (
                            ("environment", e, "obstacles", k),
                            f"no obstacle '{name}' (obstacles: "
                            f"{_names(sorted(seen_obstacles)) or 'none'})",
                        )
                    )
        reference = self.control.reference if self.control is not None else None
        if self.control is not None and not self.robots:
            issues.append((("control",), "a 'control' section needs robots (key 'robots')"))
        elif reference is not None:
            loc = ("control", "reference", "robot")
            if reference.robot is None and len(self.robots) != 1:
                issues.append(
                    (
                        loc,
                        "missing key 'robot': required unless the task has exactly one "
                        f"robot (robots: {robots})",
                    )
                )
            elif reference.robot is not None and reference.robot not in robot_names:
                issues.append((loc, f"no robot '{reference.robot}' (robots: {robots})"))
        return issues
