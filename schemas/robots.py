"""Task-file extension for robots, tools, obstacles and environment constraints (README, "Robots").

A task may put robots in the scene (thesis Chapter 4): each robot entry names a
model of ``cstr robots``, its base pose, its start configuration and the tools
mounted on its flanges. A mounted tool is *bound* to an object of
``objectPoses`` (``poseId``): that object's pose is the tool frame's pose,
``FK(q) T_flange_tool``, and its features may be the tool's named features
(``{"poseIndex": 1, "feature": "tcp"}``). An object with ``attachedTo`` is
grasped by a tool-bound object and moves with it. ``obstacles`` are shapes the
robots must keep away from, and ``environment`` lists the robot and workcell
constraints and goals of thesis Section 2.5 / Table 2.6, each with a priority.

The pydantic models here check each entry's own keys; names that need the
robot and tool files (models, flanges, frames, tool features, configuration
lengths and limits) are checked by :mod:`cstr.schemas.scene_check`.
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, Field, model_validator

from cstr.schemas.fields import IDENTITY, MODEL_CONFIG, Mat4, Vec3, fail

__all__ = [
    "ENVIRONMENT_KEYS",
    "ToolMount",
    "RobotEntry",
    "Obstacle",
    "PoseKey",
    "Zone",
    "timeline_issues",
    "EnvironmentConstraint",
]


class ToolMount(BaseModel):
    """A tool on one of a robot's flanges, bound to an object of the task."""

    model_config = MODEL_CONFIG

    pose_id: int = Field(alias="poseId")
    """Id of the object (``objectPoses``) whose pose is this tool's frame."""
    tool: str | None = None
    """A tool of ``cstr robots --tools``; without it the object is the bare flange frame."""
    flange: str | None = None
    """The flange frame the tool is mounted on (default: the robot's first flange)."""
    parameters: dict[str, float] = Field(default_factory=dict)
    """Tool parameters, e.g. ``{"opening_width": 0.06}`` for the parallel gripper."""


class RobotEntry(BaseModel):
    """One robot of the scene: model, base pose, start configuration and tools."""

    model_config = MODEL_CONFIG

    name: str
    """Name used by ``environment`` entries and in results."""
    model: str
    """A robot model listed by ``cstr robots`` (e.g. ``ur5``, ``panda``, ``iiwa14``)."""
    base: Mat4 = IDENTITY
    """Pose of the robot's base in the world frame."""
    start: list[float] | None = None
    """Start configuration (rad or m, one value per joint); default: the model's home."""
    tools: list[ToolMount] = Field(default_factory=list)
    """Tools mounted on the robot, each bound to an object."""


ShapeName = Literal["box", "sphere", "cylinder", "capsule", "mesh"]


class PoseKey(BaseModel):
    """One key of a pose timeline: a world pose at a time (``cstr control``)."""

    model_config = MODEL_CONFIG

    t: float = Field(ge=0)
    """Time of the key (s from the start of the run)."""
    transformation: Mat4
    """The pose in the world frame at time ``t``."""


def timeline_issues(
    keys: list[PoseKey] | None, key: str
) -> list[tuple[tuple[str | int, ...], str]]:
    """Times of a timeline must increase strictly (``key`` is its name in the file)."""
    keys = keys or []
    issues: list[tuple[tuple[str | int, ...], str]] = []
    for k in range(1, len(keys)):
        if not keys[k].t > keys[k - 1].t:
            issues.append(
                (
                    (key, k, "t"),
                    f"times must increase: {keys[k].t:g} s after {keys[k - 1].t:g} s "
                    f"({key}[{k - 1}].t)",
                )
            )
    return issues


def _shape_issues(
    shape: str,
    size: tuple[float, ...] | None,
    radius: float | None,
    length: float | None,
    file: str | None,
) -> list[tuple[tuple[str | int, ...], str]]:
    """Which of ``size``/``radius``/``length``/``file`` a shape needs and takes."""
    needs = {
        "box": {"size"},
        "sphere": {"radius"},
        "cylinder": {"radius", "length"},
        "capsule": {"radius", "length"},
        "mesh": {"file"},
    }[shape]
    given = {
        key
        for key, value in (("size", size), ("radius", radius), ("length", length), ("file", file))
        if value is not None
    }
    issues: list[tuple[tuple[str | int, ...], str]] = []
    for key in sorted(needs - given):
        issues.append(((key,), f"missing key '{key}' (a {shape} has: {', '.join(sorted(needs))})"))
    for key in sorted(given - needs):
        issues.append(((key,), f"a {shape} takes no '{key}' (it has: {', '.join(sorted(needs))})"))
    if size is not None and min(size) <= 0:
        issues.append((("size",), "box side lengths must be positive"))
    return issues


class Obstacle(BaseModel):
    """A shape the robots must keep their distance from (thesis eq. 2.3)."""

    model_config = MODEL_CONFIG

    name: str
    """Name used by ``collision`` entries and in results."""
    shape: ShapeName
    """``box``, ``sphere``, ``cylinder``, ``capsule`` (both along the local z axis, centred) or
    ``mesh`` (its convex hull is used)."""
    size: Vec3 | None = None
    """Box side lengths (m), full lengths along the local x, y, z axes."""
    radius: float | None = Field(default=None, gt=0)
    """Sphere, cylinder or capsule radius (m)."""
    length: float | None = Field(default=None, gt=0)
    """Cylinder or capsule length along z (m; a capsule's without its end caps)."""
    file: str | None = None
    """Mesh file, relative to the task file's folder."""
    scale: float = Field(default=1.0, gt=0)
    """Scale of the mesh file's coordinates to metres."""
    transformation: Mat4 = IDENTITY
    """Pose of the shape in the world frame (``cstr solve``; ``cstr control`` uses the timeline
    when there is one)."""
    timeline: list[PoseKey] | None = Field(default=None, min_length=1)
    """A moving obstacle (``cstr control``): world poses at increasing times, interpolated
    linearly (translation) and by slerp (rotation); before the first key the first pose, after
    the last the last."""

    @model_validator(mode="after")
    def _keys(self) -> Obstacle:
        issues = _shape_issues(self.shape, self.size, self.radius, self.length, self.file)
        issues += timeline_issues(self.timeline, "timeline")
        if issues:
            fail(issues)
        return self


class Zone(BaseModel):
    """A region of space with its own Cartesian speed limit (thesis Fig. 2.4)."""

    model_config = MODEL_CONFIG

    name: str | None = None
    """Name used in results."""
    shape: Literal["box", "sphere"]
    """Box (``size``) or sphere (``radius``), posed by ``transformation``."""
    size: Vec3 | None = None
    """Box side lengths (m)."""
    radius: float | None = Field(default=None, gt=0)
    """Sphere radius (m)."""
    transformation: Mat4 = IDENTITY
    """Pose of the zone in the world frame."""
    max: float = Field(gt=0)
    """Speed limit (m/s) of every monitored robot point inside the zone."""

    @model_validator(mode="after")
    def _keys(self) -> Zone:
        issues = _shape_issues(self.shape, self.size, self.radius, None, None)
        if issues:
            fail(issues)
        return self


ENVIRONMENT_KEYS: dict[str, tuple[frozenset[str], frozenset[str]]] = {
    "jointLimits": (frozenset(), frozenset({"margin"})),
    "jointVelocity": (frozenset({"period"}), frozenset({"max", "scale"})),
    "cartesianVelocity": (frozenset({"period", "max"}), frozenset({"frame", "maxAngular"})),
    "zones": (frozenset({"period", "zones"}), frozenset({"max", "frames"})),
    "collision": (frozenset({"min"}), frozenset({"obstacles", "links"})),
    "selfCollision": (frozenset({"min"}), frozenset()),
    "manipulability": (frozenset(), frozenset({"frame", "min", "translationOnly"})),
    "closestConfiguration": (frozenset(), frozenset({"weights", "reference"})),
    "smallestMotion": (frozenset(), frozenset({"frame", "rotationWeight"})),
}
"""For each ``environment[].type``: the keys it requires and the keys it may take (besides
``type``, ``robot``, ``name`` and ``priority``)."""

_GOALS = frozenset({"closestConfiguration", "smallestMotion"})


class EnvironmentConstraint(BaseModel):
    """A robot or workcell constraint, or an optimisation goal (thesis Table 2.6, eq. 3.8).

    Types: ``jointLimits`` (always on; ``margin`` keeps away from the limits),
    ``jointVelocity`` (``|q - q_start| <= v_max period``, ``max`` per joint or the
    model's limits times ``scale``), ``cartesianVelocity`` (a frame's speed ``max``
    m/s and ``maxAngular`` rad/s over ``period``), ``zones`` (every monitored
    frame's speed limited by the zone it starts in, ``max`` outside all zones),
    ``collision`` (every robot link at least ``min`` m from the obstacles),
    ``selfCollision`` (non-adjacent links at least ``min`` apart),
    ``manipulability`` (Yoshikawa's measure: at least ``min``, or maximised when
    ``min`` is absent), ``closestConfiguration`` (minimise the weighted distance to
    ``reference``, default the start, eq. 3.8) and ``smallestMotion`` (minimise the
    motion of a frame).
    """

    model_config = MODEL_CONFIG

    type: Literal[tuple(ENVIRONMENT_KEYS)]  # type: ignore[valid-type]
    """The kind of constraint or goal."""
    robot: str | None = None
    """Name of the robot (``robots[].name``); may be left out when there is one robot."""
    name: str | None = None
    """A name used in messages and results."""
    priority: int = Field(default=1, ge=1)
    """1 is the highest priority."""
    period: float | None = Field(default=None, gt=0)
    """Control period (s) over which a velocity limit applies."""
    max: float | list[float] | None = None
    """Velocity limit: per joint (rad/s or m/s, ``jointVelocity``), or a speed (m/s)."""
    scale: float | None = Field(default=None, gt=0)
    """``jointVelocity`` without ``max``: this share of the model's velocity limits."""
    max_angular: float | None = Field(default=None, gt=0, alias="maxAngular")
    """Angular speed limit (rad/s) of the frame (``cartesianVelocity``)."""
    frame: str | None = None
    """A frame of the robot model, or ``tool`` / a tool's ``poseId`` as text (default: the
    robot's first tool, else its first flange)."""
    frames: list[str] | None = None
    """Monitored frames of a ``zones`` entry (default: every link frame)."""
    zones: list[Zone] | None = None
    """The zones of a ``zones`` entry."""
    min: float | None = None
    """Least distance (m) for collisions; least manipulability."""
    margin: float | None = Field(default=None, ge=0)
    """Distance (rad or m) to keep from each joint limit."""
    obstacles: list[str] | None = None
    """Obstacle names a ``collision`` entry covers (default: all)."""
    links: list[str] | None = None
    """Robot links a ``collision`` entry covers (default: all with collision geometry)."""
    translation_only: bool | None = Field(default=None, alias="translationOnly")
    """Manipulability of the linear-velocity rows of the Jacobian only."""
    weights: list[float] | None = None
    """Per-joint weights of ``closestConfiguration`` (default 1)."""
    reference: list[float] | None = None
    """Reference configuration of ``closestConfiguration`` (default: the start)."""
    rotation_weight: float | None = Field(default=None, ge=0, alias="rotationWeight")
    """Metres per radian of the rotation part of ``smallestMotion`` (default 0.1)."""

    @property
    def is_goal(self) -> bool:
        """True for pure minimisation goals (and manipulability without ``min``)."""
        return self.type in _GOALS or (self.type == "manipulability" and self.min is None)

    @model_validator(mode="after")
    def _keys(self) -> EnvironmentConstraint:
        required, optional = ENVIRONMENT_KEYS[self.type]
        given = {
            info.alias or name
            for name, info in type(self).model_fields.items()
            if name not in ("type", "robot", "name", "priority") and getattr(self, name) is not None
        }
        expected = ", ".join(sorted(required | optional)) or "nothing else"
        issues: list[tuple[tuple[str | int, ...], str]] = []
        for key in sorted(required - given):
            issues.append(((key,), f"missing key '{key}' (a {self.type} entry has: {expected})"))
        for key in sorted(given - required - optional):
            issues.append(((key,), f"a {self.type} entry takes no '{key}' (it has: {expected})"))
        if isinstance(self.max, list):
            if self.type != "jointVelocity":
                issues.append((("max",), f"a {self.type} limit is one number, not a list"))
            elif any(not (math.isfinite(v) and v > 0) for v in self.max):
                issues.append((("max",), "joint velocity limits must be positive numbers"))
        elif self.max is not None and not self.max > 0:
            issues.append((("max",), f"expected a positive limit, got {self.max:g}"))
        if self.type == "jointVelocity" and self.max is not None and self.scale is not None:
            issues.append((("scale",), "give either 'max' or 'scale', not both"))
        if self.type in ("collision", "selfCollision") and self.min is not None and self.min < 0:
            issues.append((("min",), f"a least distance must be >= 0, got {self.min:g}"))
        if self.weights is not None and any(w < 0 for w in self.weights):
            issues.append((("weights",), "weights must be >= 0"))
        if issues:
            fail(issues)
        return self
