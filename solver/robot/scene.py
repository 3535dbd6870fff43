"""The robots, tools, grasped objects and obstacles of a task, loaded and cross-checked.

:func:`build_scene` reads the task-file extension (README, "Robots") into
numpy data: each robot's model (:mod:`cstr.solver.robot.model`), its start
configuration and the tools on its flanges; which objects are tool frames
(their pose is ``T_world_flange(q) T_flange_tool``) and which are grasped by
a tool (they keep their start pose relative to it). Every name the task uses
(robot model, flange, tool, tool parameter and feature, frames of environment
entries) is checked here, and every problem is reported with its JSON path,
so ``cstr validate`` catches them before a solve.

The joint vector of a scene is the robots' configurations concatenated in
``robots`` order (:attr:`Scene.slices`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from cstr.solver.errors import InputError, InvalidTask, UnknownName, ValidationIssue
from cstr.solver.geometry.features import Feature

if TYPE_CHECKING:
    from cstr.schemas.task import Task
    from cstr.solver.robot.model import Robot
    from cstr.solver.robot.tool import Tool

__all__ = ["Mount", "SceneRobot", "Scene", "build_scene", "FrameRef"]

_LIMIT_TOL = 1e-9  # a start configuration this far outside a joint limit is still accepted


class Mount(NamedTuple):
    """A tool on a robot flange, bound to an object: ``T_world_object = FK(q) T_flange_tool``."""

    robot: int
    object_id: int
    frame_id: int
    flange: str
    T_flange_tool: np.ndarray
    tool: Tool | None
    tool_frame_id: int = -1


class SceneRobot(NamedTuple):
    """One robot of the scene and where its joints sit in the scene's joint vector."""

    name: str
    model_name: str
    robot: Robot
    start: np.ndarray
    offset: int
    mounts: tuple[Mount, ...]

    @property
    def slice(self) -> slice:
        """Its joints in the scene's joint vector."""
        return slice(self.offset, self.offset + self.robot.nq)


class FrameRef(NamedTuple):
    """A robot frame plus a fixed offset: ``T_world = FK(q, frame_id) T_frame_point``."""

    robot: int
    frame_id: int
    T_frame_point: np.ndarray
    label: str


class Scene(NamedTuple):
    """Robots, bound and grasped objects, obstacles: what the configuration-space solver needs.

    Attributes:
        robots: in task order.
        bound: object id -> its :class:`Mount`.
        attached: object id -> (holding object id, ``T_holder_object`` (4, 4)).
        tool_features: object id -> the named features of its tool (tool frame).
        n: length of the scene's joint vector.
    """

    robots: tuple[SceneRobot, ...]
    bound: Mapping[int, Mount]
    attached: Mapping[int, tuple[int, np.ndarray]]
    tool_features: Mapping[int, Mapping[str, Feature]]
    n: int

    @property
    def start(self) -> np.ndarray:
        """(n,) the start configurations, concatenated."""
        if not self.robots:
            return np.zeros(0)
        return np.concatenate([r.start for r in self.robots])

    @property
    def lower(self) -> np.ndarray:
        """(n,) lower joint limits."""
        return np.concatenate([r.robot.lower for r in self.robots])

    @property
    def upper(self) -> np.ndarray:
        """(n,) upper joint limits."""
        return np.concatenate([r.robot.upper for r in self.robots])

    def robot_index(self, name: str | None) -> int:
        """Index of robot ``name`` (the only robot when None)."""
        if name is None:
            return 0
        return next(i for i, r in enumerate(self.robots) if r.name == name)

    def tool_pose(self, mount: Mount, q: np.ndarray) -> np.ndarray:
        """(4, 4) world pose of a bound object at scene configuration ``q``."""
        entry = self.robots[mount.robot]
        return entry.robot.fk(q[entry.slice], mount.frame_id) @ mount.T_flange_tool

    def object_poses(self, q: np.ndarray) -> dict[int, np.ndarray]:
        """World poses (4, 4) of every bound and grasped object at ``q``."""
        out = {obj: self.tool_pose(m, q) for obj, m in self.bound.items()}
        for obj, (holder, T_holder_obj) in self.attached.items():
            out[obj] = out[holder] @ T_holder_obj
        return out


def build_scene(task: Task, file: str | Path = "<task>") -> Scene:
    """Load the robots and tools a task names and check every name and configuration.

    Args:
        task: A task that passed schema validation.
        file: The task file, for messages.

    Returns:
        The scene (empty when the task has no robots).

    Raises:
        InvalidTask: Unknown robot models, flanges, tools, tool parameters or
            features; start configurations of the wrong length or outside the
            joint limits; tool features whose kind does not fit the constraint.
    """
    issues: list[ValidationIssue] = []
    if not task.robots:
        return Scene((), {}, {}, {}, 0)
    from cstr.solver.robot.model import load_robot
    from cstr.solver.robot.tool import load_tool

    robots: list[SceneRobot] = []
    bound: dict[int, Mount] = {}
    features: dict[int, Mapping[str, Feature]] = {}
    offset = 0
    for r, entry in enumerate(task.robots):
        try:
            robot = load_robot(entry.model, np.asarray(entry.base, dtype=float))
        except UnknownName as err:
            issues.append(ValidationIssue(f"robots[{r}].model", _unknown(err)))
            continue
        start = _start(robot, entry.start, f"robots[{r}].start", issues)
        mounts = []
        for t, mount in enumerate(entry.tools):
            where = f"robots[{r}].tools[{t}]"
            flange = mount.flange or robot.flanges[0]
            try:
                frame_id = robot.frame_id(flange)
            except UnknownName as err:
                issues.append(ValidationIssue(f"{where}.flange", _unknown(err)))
                continue
            tool = None
            T_flange_tool = np.eye(4)
            if mount.tool is not None:
                try:
                    tool = load_tool(mount.tool, dict(mount.parameters))
                except UnknownName as err:
                    issues.append(ValidationIssue(f"{where}.tool", _unknown(err)))
                    continue
                except InvalidTask as err:
                    issues.extend(
                        ValidationIssue(f"{where}.parameters", str(i)) for i in err.issues
                    )
                    continue
                except (InputError, ValueError) as err:
                    issues.append(ValidationIssue(f"{where}.parameters", str(err)))
                    continue
                T_flange_tool = np.asarray(tool.T_flange_tool, dtype=float)
                features[mount.pose_id] = tool.features
            elif mount.parameters:
                issues.append(
                    ValidationIssue(f"{where}.parameters", "parameters need a 'tool' to apply to")
                )
            tool_frame = _add_tool_frame(robot, frame_id, T_flange_tool, f"tool_{mount.pose_id}")
            m = Mount(r, mount.pose_id, frame_id, flange, T_flange_tool, tool, tool_frame)
            mounts.append(m)
            bound[mount.pose_id] = m
        robots.append(SceneRobot(entry.name, entry.model, robot, start, offset, tuple(mounts)))
        offset += robot.nq
    if issues:
        raise InvalidTask(str(file), issues)
    scene = Scene(tuple(robots), bound, {}, features, offset)
    attached = _attached(task, scene)
    scene = scene._replace(attached=attached)
    _check_features(task, scene, issues)
    _check_frames(task, scene, issues)
    if issues:
        raise InvalidTask(str(file), issues)
    return scene


def _add_tool_frame(robot: Robot, parent: int, T_parent_tool: np.ndarray, name: str) -> int:
    """Add the tool frame to the robot's model (so FK, Jacobians and terms can name it).

    The robot's ``data`` is made anew to match the model's frames.
    """
    import pinocchio as pin

    model = robot.model
    if model.existFrame(name):
        return int(model.getFrameId(name))
    f = model.frames[parent]
    T = np.asarray(T_parent_tool, dtype=float)
    placement = f.placement * pin.SE3(T[:3, :3].copy(), T[:3, 3].copy())
    fid = model.addFrame(pin.Frame(name, f.parentJoint, parent, placement, pin.FrameType.OP_FRAME))
    object.__setattr__(robot, "data", model.createData())  # Robot is a frozen dataclass
    return int(fid)


def _unknown(err: UnknownName) -> str:
    return f"unknown {err.kind} '{err.name}' (available: {', '.join(err.available)})"


def _start(
    robot: Robot, given: Sequence[float] | None, where: str, issues: list[ValidationIssue]
) -> np.ndarray:
    """The start configuration: checked for length and limits, or the model's home."""
    if given is None:
        return np.array(robot.home, dtype=float)
    q = np.asarray(given, dtype=float)
    if q.shape != (robot.nq,):
        issues.append(
            ValidationIssue(
                where, f"expected {robot.nq} joint values for a {robot.name}, got {len(given)}"
            )
        )
        return np.array(robot.home, dtype=float)
    if not np.all(np.isfinite(q)):
        issues.append(ValidationIssue(where, "joint values must be finite numbers"))
        return np.array(robot.home, dtype=float)
    names = joint_names(robot)
    for i in np.flatnonzero((q < robot.lower - _LIMIT_TOL) | (q > robot.upper + _LIMIT_TOL)):
        issues.append(
            ValidationIssue(
                f"{where}[{i}]",
                f"joint '{names[i]}' value {q[i]:g} is outside its limits "
                f"[{robot.lower[i]:g}, {robot.upper[i]:g}]",
            )
        )
    return np.clip(q, robot.lower, robot.upper)


def joint_names(robot: Robot) -> tuple[str, ...]:
    """Names of the robot's joints in configuration order."""
    return tuple(str(name) for name in list(robot.model.names)[1:])


def _attached(task: Task, scene: Scene) -> dict[int, tuple[int, np.ndarray]]:
    """Grasped objects keep their start pose relative to the tool that holds them."""
    q0 = scene.start
    poses = {obj: scene.tool_pose(m, q0) for obj, m in scene.bound.items()}
    out = {}
    for obj in task.object_poses:
        if obj.attached_to is None:
            continue
        T_world_obj = np.asarray(obj.transformation, dtype=float)
        out[obj.id] = (obj.attached_to, np.linalg.inv(poses[obj.attached_to]) @ T_world_obj)
    return out


def _check_features(task: Task, scene: Scene, issues: list[ValidationIssue]) -> None:
    """Named tool features exist and are of the kind the constraint's ``geometries`` needs."""
    from cstr.solver.catalogue import split_geometries

    for c, entry in enumerate(task.constraints):
        kinds = split_geometries(entry.geometries)
        assert kinds is not None  # validated by the schema
        for side, kind, feat in (
            ("fixed", kinds[0], entry.fixed),
            ("constrained", kinds[1], entry.constrained),
        ):
            if feat.feature is None:
                continue
            where = f"constraints[{c}].{side}.feature"
            named = scene.tool_features.get(feat.pose_index)
            if named is None:
                issues.append(
                    ValidationIssue(
                        where,
                        f"object {feat.pose_index} carries a bare flange, "
                        "which has no named features",
                    )
                )
                continue
            if feat.feature not in named:
                issues.append(
                    ValidationIssue(
                        where,
                        f"no feature '{feat.feature}' on this tool (features: "
                        f"{', '.join(sorted(named))})",
                    )
                )
            elif named[feat.feature].kind != kind:
                issues.append(
                    ValidationIssue(
                        where,
                        f"'{feat.feature}' is a {named[feat.feature].kind}, but "
                        f"'{entry.geometries}' needs a {kind} here",
                    )
                )


def _check_frames(task: Task, scene: Scene, issues: list[ValidationIssue]) -> None:
    """The frames named by environment entries exist on their robots."""
    for e, env in enumerate(task.environment):
        r = scene.robot_index(env.robot)
        names = [env.frame] if env.frame is not None else []
        names += list(env.frames or ())
        for k, name in enumerate(names):
            where = (
                f"environment[{e}].frame"
                if k == 0 and env.frame
                else (f"environment[{e}].frames[{k - (1 if env.frame else 0)}]")
            )
            try:
                frame_ref(scene, r, name)
            except UnknownName as err:
                issues.append(ValidationIssue(where, _unknown(err)))
        if env.type == "closestConfiguration":
            n = scene.robots[r].robot.nq
            for key, values in (("weights", env.weights), ("reference", env.reference)):
                if values is not None and len(values) != n:
                    issues.append(
                        ValidationIssue(
                            f"environment[{e}].{key}", f"expected {n} values, got {len(values)}"
                        )
                    )
        if env.type == "jointVelocity" and isinstance(env.max, list):
            n = scene.robots[r].robot.nq
            if len(env.max) != n:
                issues.append(
                    ValidationIssue(
                        f"environment[{e}].max", f"expected {n} values, got {len(env.max)}"
                    )
                )


def frame_ref(scene: Scene, robot: int, name: str | None) -> FrameRef:
    """Resolve a frame name of an environment entry.

    ``None`` or ``"tool"`` is the robot's first tool frame (its flange when no
    tool is mounted); the id of a bound object (as text) is that object's tool
    frame; anything else is a frame of the robot model.
    """
    entry = scene.robots[robot]
    if name is None or name == "tool" or (name.isdigit() and int(name) in scene.bound):
        if name is None or name == "tool":
            mount = entry.mounts[0] if entry.mounts else None
        else:
            mount = scene.bound[int(name)]
        if mount is not None:
            return FrameRef(robot, mount.tool_frame_id, np.eye(4), f"tool {mount.object_id}")
        name = entry.robot.flanges[0]
    return FrameRef(robot, entry.robot.frame_id(name), np.eye(4), name)
