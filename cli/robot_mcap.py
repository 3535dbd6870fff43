"""Robots, tools and obstacles as Foxglove scene entities, and controller runs as MCAP files.

Robots are drawn from their visual models (``Robot.visual_model``): a mesh
file becomes a ``foxglove.ModelPrimitive`` with the file's bytes embedded
(COLLADA, STL, OBJ, glTF), boxes, spheres, cylinders and capsules become
primitives. Each entity is locked to a frame named ``<prefix><robot>/<link>``
posed by ``foxglove.FrameTransforms`` (:func:`robot_transforms`), so a moving
robot costs one transform per link per message, not a new mesh. Tool frames
are ``<prefix><robot>/tool<poseId>`` with the tool's collision shapes and
three axes; obstacles are frames ``obstacle/<name>``.

A controller run (``cstr control TASK -o run.mcap``, :func:`write_run`) holds:

``/tf`` (``foxglove.FrameTransforms``)
    One message per tick at ``t``: every link frame, tool frame, obstacle
    frame and the ``reference`` frame of ``control.reference``.
``/cstr/robot``, ``/cstr/obstacles`` (``foxglove.SceneUpdate``, at t = 0)
    The robots' link geometry and tools; the obstacles.
``/cstr/reference`` (``foxglove.SceneUpdate``, at t = 0)
    Axes on the ``reference`` frame (only with a reference).
``/cstr/nullspace`` (``foxglove.SceneUpdate``, at t = 0)
    Each tool's geometric nullspace manifold (where the exact solver has one),
    in ``world``, with its anchor point.
``/cstr/control`` (JSON, schema ``cstr.ControlTick``)
    One message per tick: time, solve time, deadline miss, least obstacle
    distance, status, worst violation per priority, configuration, reference error.
``/cstr/status`` (``foxglove.SceneUpdate``, at the last tick)
    The run's report as text.

:func:`solve_messages` draws a solved task's robots for ``cstr solve -o
scene.mcap``: translucent at the start configuration (frames
``start/<robot>/<link>``) and opaque at the solved one.
"""

from __future__ import annotations

import base64
import math
from collections.abc import Mapping, Sequence
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cstr.cli import foxglove as fg
from cstr.cli.scene_mcap import NULLSPACE_TOPIC, WORLD, SceneMessage, write_messages

if TYPE_CHECKING:
    from cstr.schemas.loader import LoadedTask
    from cstr.solver.robot.controller import ControlRun
    from cstr.solver.robot.scene import Scene

__all__ = [
    "TF_TOPIC",
    "ROBOT_TOPIC",
    "OBSTACLES_TOPIC",
    "REFERENCE_TOPIC",
    "CONTROL_TOPIC",
    "STATUS_TOPIC",
    "CONTROL_TICK",
    "CONTROL_TICK_SCHEMA",
    "MEDIA_TYPES",
    "robot_frames",
    "robot_entities",
    "robot_transforms",
    "obstacle_entities",
    "obstacle_transforms",
    "run_messages",
    "solve_messages",
    "write_run",
]

TF_TOPIC = "/tf"
ROBOT_TOPIC = "/cstr/robot"
OBSTACLES_TOPIC = "/cstr/obstacles"
REFERENCE_TOPIC = "/cstr/reference"
CONTROL_TOPIC = "/cstr/control"
STATUS_TOPIC = "/cstr/status"
START_PREFIX = "start/"
"""Frame prefix of the robot drawn at its start configuration (``cstr solve``)."""

CONTROL_TICK = "cstr.ControlTick"
"""Schema name of the per-tick messages of a controller run."""
CONTROL_TICK_SCHEMA: dict[str, Any] = {
    "title": CONTROL_TICK,
    "description": "One tick of cstr control.",
    "type": "object",
    "properties": {
        "tick": {"type": "integer"},
        "t": {"type": "number", "description": "tick time, s"},
        "solve_time_ms": {"type": "number"},
        "deadline_missed": {"type": "boolean"},
        "min_distance": {"type": ["number", "null"], "description": "m; null without obstacles"},
        "status": {"type": "string"},
        "worst_violation": {
            "type": "object",
            "description": "priority -> largest residual (m or rad)",
            "additionalProperties": {"type": "number"},
        },
        "configuration": {"type": "array", "items": {"type": "number"}},
        "reference_error": {
            "type": ["array", "null"],
            "items": {"type": "number"},
            "description": "position (m) and rotation (rad) error of the reference frame",
        },
    },
}
"""JSON Schema of :data:`CONTROL_TICK`."""

MEDIA_TYPES: dict[str, str] = {
    ".dae": "model/vnd.collada+xml",
    ".stl": "model/stl",
    ".obj": "model/obj",
    ".glb": "model/gltf-binary",
    ".gltf": "model/gltf+json",
}
"""Mesh file extension -> media type of a ``foxglove.ModelPrimitive``."""

ROBOT_COLOUR: fg.Rgba = (0.75, 0.77, 0.8, 1.0)
TOOL_COLOUR: fg.Rgba = (0.35, 0.55, 0.85, 1.0)
OBSTACLE_COLOUR: fg.Rgba = (0.9, 0.45, 0.2, 0.8)
START_ALPHA = 0.3
AXIS_LENGTH = 0.08  # m
_AXES: tuple[tuple[np.ndarray, fg.Rgba], ...] = (
    (np.eye(3), (0.9, 0.2, 0.2, 1.0)),
    (np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]]), (0.2, 0.8, 0.2, 1.0)),
    (np.array([[0.0, 0, -1], [0, 1, 0], [1, 0, 0]]), (0.2, 0.4, 0.95, 1.0)),
)  # rotations taking x to x, y, z (an arrow points along its pose's x axis)


def _to_matrix(placement: Any) -> np.ndarray:
    return np.asarray(placement.homogeneous, dtype=float)


@cache
def _mesh_bytes(path: str) -> bytes:
    return Path(path).read_bytes()


def robot_frames(scene: Scene, prefix: str = "") -> list[tuple[int, int, str]]:
    """Frames drawn per robot: ``(robot index, model frame id, frame name)``.

    Every link that carries visual geometry, then every tool frame.
    """
    out: list[tuple[int, int, str]] = []
    for r, entry in enumerate(scene.robots):
        model = entry.robot.model
        seen: set[int] = set()
        for go in entry.robot.visual_model.geometryObjects:
            if go.parentFrame not in seen:
                seen.add(go.parentFrame)
                name = f"{prefix}{entry.name}/{model.frames[go.parentFrame].name}"
                out.append((r, int(go.parentFrame), name))
        for mount in entry.mounts:
            out.append((r, mount.tool_frame_id, f"{prefix}{entry.name}/tool{mount.object_id}"))
    return out


def _primitive(geometry: Any, T: np.ndarray, rgba: fg.Rgba) -> dict[str, list[dict]] | None:
    """Foxglove primitives for a coal shape posed at ``T`` (4, 4), None if not drawable."""
    import coal

    R, p = T[:3, :3], T[:3, 3]
    if isinstance(geometry, coal.Box):
        return {"cubes": [fg.cube(p, R, 2.0 * np.asarray(geometry.halfSide), rgba)]}
    if isinstance(geometry, coal.Sphere):
        return {"spheres": [fg.sphere(p, 2.0 * geometry.radius, rgba)]}
    if isinstance(geometry, coal.Cylinder):
        return {"cylinders": [fg.cylinder(p, R, geometry.radius, 2.0 * geometry.halfLength, rgba)]}
    if isinstance(geometry, coal.Capsule):
        h = geometry.halfLength
        ends = [fg.sphere(p + s * h * R[:, 2], 2.0 * geometry.radius, rgba) for s in (-1.0, 1.0)]
        return {
            "cylinders": [fg.cylinder(p, R, geometry.radius, 2.0 * h, rgba)],
            "spheres": ends,
        }
    return None


def _model(path: str, scale: np.ndarray, T: np.ndarray, rgba: fg.Rgba, override: bool) -> dict:
    """A ``foxglove.ModelPrimitive`` with the mesh file embedded."""
    media = MEDIA_TYPES.get(Path(path).suffix.lower())
    if media is None:
        raise ValueError(f"no media type for mesh '{path}'")
    return {
        "pose": fg.pose(T[:3, 3], T[:3, :3]),
        "scale": fg.vector3(scale),
        "color": fg.color(rgba),
        "override_color": bool(override),
        "url": "",
        "media_type": media,
        "data": base64.b64encode(_mesh_bytes(path)).decode("ascii"),
    }


def robot_entities(
    scene: Scene, prefix: str = "", alpha: float = 1.0, warnings: list[str] | None = None
) -> list[dict[str, Any]]:
    """Scene entities of every robot's visual geometry and tools, locked to their frames.

    Args:
        scene: the robots.
        prefix: frame and entity id prefix (e.g. :data:`START_PREFIX`).
        alpha: opacity; below 1 the meshes' own colours are overridden.
        warnings: receives a line per geometry that could not be drawn.
    """
    out = []
    for entry in scene.robots:
        robot = entry.robot
        model = robot.model
        for go in robot.visual_model.geometryObjects:
            link = model.frames[go.parentFrame]
            frame = f"{prefix}{entry.name}/{link.name}"
            # the geometry's placement is relative to its joint, as is the link frame's
            T = np.linalg.inv(_to_matrix(link.placement)) @ _to_matrix(go.placement)
            if link.parentJoint != go.parentJoint:
                if warnings is not None:
                    warnings.append(f"{entry.name}: geometry '{go.name}' is not on its link")
                continue
            colour = tuple(float(c) for c in go.meshColor)
            rgba: fg.Rgba = (colour[0], colour[1], colour[2], colour[3] * alpha)
            if not any(colour[:3]):
                rgba = (*ROBOT_COLOUR[:3], alpha)
            models: list[dict] = []
            prims: dict[str, list[dict]] | None = {}
            path = str(go.meshPath or "")
            if path and Path(path).suffix.lower() in MEDIA_TYPES and Path(path).is_file():
                models.append(_model(path, np.asarray(go.meshScale), T, rgba, alpha < 1.0))
            else:
                prims = _primitive(go.geometry, T, rgba)
                if prims is None:
                    if warnings is not None:
                        warnings.append(f"{entry.name}: geometry '{go.name}' is not drawn")
                    continue
            e = fg.entity(f"{prefix}{entry.name}/{go.name}", frame, **prims)
            e["models"] = models
            out.append(e)
        for mount in entry.mounts:
            frame = f"{prefix}{entry.name}/tool{mount.object_id}"
            prims = {"arrows": [], "cubes": [], "spheres": [], "cylinders": []}
            for R, c in _AXES:
                prims["arrows"].append(fg.arrow(np.zeros(3), R, AXIS_LENGTH, 0.006, c))
            rgba = (*TOOL_COLOUR[:3], TOOL_COLOUR[3] * alpha)
            for shape in getattr(mount.tool, "collision_shapes", ()) or ():
                T_shape = np.asarray(shape.T_tool_shape, dtype=float)
                drawn = _tool_shape(shape.kind, shape.dims, T_shape, rgba)
                for kind, items in drawn.items():
                    prims[kind].extend(items)
            out.append(fg.entity(f"{frame}/tool", frame, **prims))
    return out


def _tool_shape(kind: str, dims: Sequence[float], T: np.ndarray, rgba: fg.Rgba) -> dict:
    R, p = T[:3, :3], T[:3, 3]
    if kind == "box":
        return {"cubes": [fg.cube(p, R, dims, rgba)]}
    if kind == "sphere":
        return {"spheres": [fg.sphere(p, 2.0 * dims[0], rgba)]}
    return {"cylinders": [fg.cylinder(p, R, dims[0], dims[1], rgba)]}


def robot_transforms(
    scene: Scene, q: np.ndarray, t_ns: int, prefix: str = ""
) -> list[dict[str, Any]]:
    """``foxglove.FrameTransform``s of every drawn robot frame at scene configuration ``q``."""
    import pinocchio as pin

    out = []
    frames = robot_frames(scene, prefix)
    done: dict[int, Any] = {}
    for r, fid, name in frames:
        entry = scene.robots[r]
        if r not in done:
            data = entry.robot.model.createData()
            pin.framesForwardKinematics(entry.robot.model, data, np.asarray(q)[entry.slice])
            done[r] = data
        T = _to_matrix(done[r].oMf[fid])
        out.append(fg.frame_transform(WORLD, name, T, t_ns))
    return out


def obstacle_entities(obstacles: Sequence[Any], task_file: Path | None) -> list[dict[str, Any]]:
    """Scene entities of the task's obstacles (schema entries), in frames ``obstacle/<name>``."""
    out = []
    I4 = np.eye(4)
    for o in obstacles:
        frame = f"obstacle/{o.name}"
        c = OBSTACLE_COLOUR
        prims: dict[str, list[dict]] = {}
        models: list[dict] = []
        if o.shape == "box":
            prims = {"cubes": [fg.cube(np.zeros(3), np.eye(3), o.size, c)]}
        elif o.shape == "sphere":
            prims = {"spheres": [fg.sphere(np.zeros(3), 2.0 * o.radius, c)]}
        elif o.shape == "cylinder":
            prims = {"cylinders": [fg.cylinder(np.zeros(3), np.eye(3), o.radius, o.length, c)]}
        elif o.shape == "capsule":
            h = 0.5 * o.length
            prims = {
                "cylinders": [fg.cylinder(np.zeros(3), np.eye(3), o.radius, o.length, c)],
                "spheres": [fg.sphere((0, 0, s * h), 2.0 * o.radius, c) for s in (-1, 1)],
            }
        else:
            base = task_file.parent if task_file is not None else Path(".")
            path = (base / o.file).resolve()
            if path.suffix.lower() in MEDIA_TYPES and path.is_file():
                models.append(_model(str(path), np.full(3, o.scale), I4, c, True))
        e = fg.entity(f"obstacle/{o.name}", frame, **prims)
        e["models"] = models
        out.append(e)
    return out


def obstacle_transforms(names: Sequence[str], poses: np.ndarray, t_ns: int) -> list[dict[str, Any]]:
    """Transforms of frames ``obstacle/<name>``: ``poses`` (O, 4, 4) in the world."""
    return [
        fg.frame_transform(WORLD, f"obstacle/{n}", T, t_ns)
        for n, T in zip(names, poses, strict=True)
    ]


def _axes_entity(entity_id: str, frame: str) -> dict[str, Any]:
    arrows = [fg.arrow(np.zeros(3), R, 1.5 * AXIS_LENGTH, 0.004, c) for R, c in _AXES]
    return fg.entity(entity_id, frame, arrows=arrows)


def _number(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def run_messages(run: ControlRun, loaded: LoadedTask) -> tuple[list[SceneMessage], list[str]]:
    """The messages of a controller run's MCAP file (module docstring) and warnings."""
    scene = loaded.scene
    warnings: list[str] = []
    period_ns = round(1e9 * run.report.period)
    messages = [
        SceneMessage(ROBOT_TOPIC, fg.SCENE_UPDATE, 0, fg.scene_update(robot_entities(scene))),
        SceneMessage(
            OBSTACLES_TOPIC,
            fg.SCENE_UPDATE,
            0,
            fg.scene_update(obstacle_entities(loaded.task.obstacles, loaded.path)),
        ),
    ]
    if run.reference_poses is not None:
        ref = fg.scene_update([_axes_entity("reference", "reference")])
        messages.append(SceneMessage(REFERENCE_TOPIC, fg.SCENE_UPDATE, 0, ref))
    tools = tool_nullspaces(loaded, run.configurations[0])
    if tools:
        messages.append(SceneMessage(NULLSPACE_TOPIC, fg.SCENE_UPDATE, 0, fg.scene_update(tools)))
    levels = sorted({r.priority for r in run.rows})
    for k, t in enumerate(run.times):
        t_ns = round(float(t) * 1e9)
        tf = robot_transforms(scene, run.configurations[k], t_ns)
        tf += obstacle_transforms(run.obstacle_names, run.obstacle_poses[k], t_ns)
        if run.reference_poses is not None:
            tf.append(fg.frame_transform(WORLD, "reference", run.reference_poses[k], t_ns))
        messages.append(SceneMessage(TF_TOPIC, fg.FRAME_TRANSFORMS, t_ns, fg.frame_transforms(tf)))
        worst = {
            str(p): float(
                max(
                    (run.residuals[k, i] for i, r in enumerate(run.rows) if r.priority == p),
                    default=0.0,
                )
            )
            for p in levels
        }
        tick = {
            "tick": k,
            "t": float(t),
            "solve_time_ms": float(run.solve_times[k] * 1e3),
            "deadline_missed": bool(run.solve_times[k] > run.report.period),
            "min_distance": _number(run.min_distance[k]),
            "status": run.statuses[k],
            "worst_violation": worst,
            "configuration": run.configurations[k].tolist(),
            "reference_error": None
            if run.reference_error is None
            else run.reference_error[k].tolist(),
        }
        messages.append(SceneMessage(CONTROL_TOPIC, CONTROL_TICK, t_ns, tick))
    last_ns = round(float(run.times[-1]) * 1e9) + period_ns
    r = run.report
    words = (
        f"{r.ticks} ticks at {r.rate:g} Hz ({r.solver}): {r.deadline_misses} deadline misses, "
        f"median {1e3 * r.median_solve_time:.2f} ms, min distance {r.min_distance:.4g} m"
    )
    status = fg.entity(
        "status", WORLD, texts=[fg.text((0.0, 0.0, 1.2), words, (0.2, 0.7, 0.3, 1.0))]
    )
    messages.append(SceneMessage(STATUS_TOPIC, fg.SCENE_UPDATE, last_ns, fg.scene_update([status])))
    messages.sort(key=lambda m: m.log_time_ns)
    return messages, warnings


def tool_nullspaces(loaded: LoadedTask, q: np.ndarray) -> list[dict[str, Any]]:
    """Each tool's geometric nullspace (thesis Table 2.3) at configuration ``q``, drawn.

    The geometric constraints are relative to static objects, so the manifold
    stays where it is during a run; it is drawn once, in ``world``.
    """
    from cstr.cli.scene_mcap import Sizes, nullspace_entities
    from cstr.schemas.result import _nullspace
    from cstr.solver.problem import build_problem
    from cstr.solver.robot.configuration import task_nullspaces

    scene = loaded.scene
    problem = build_problem(loaded.task, loaded.path, scene)
    poses = {o: spec.T_world_object for o, spec in problem.objects.items()}
    poses.update(scene.object_poses(np.asarray(q, dtype=float)))
    sizes = Sizes.for_scene(2.0)
    out: list[dict[str, Any]] = []
    for obj, ns in task_nullspaces(problem, scene, poses).items():
        frame = f"tool{obj}/nullspace"
        out += nullspace_entities(_nullspace(ns), poses[obj], frame, TOOL_COLOUR, sizes)
    return out


def solve_messages(result: Mapping[str, Any], loaded: LoadedTask) -> list[SceneMessage]:
    """The robots of a ``cstr solve`` result: at the start (translucent) and solved.

    Topics: ``/cstr/robot`` (entities) and ``/cstr/robot_tf`` (transforms at t = 0).
    """
    scene = loaded.scene
    if scene is None or not scene.robots:
        return []
    solved = {r.get("name"): r.get("configuration") for r in result.get("robots") or []}
    q = scene.start.copy()
    for entry in scene.robots:
        values = solved.get(entry.name)
        if values is not None and len(values) == entry.robot.nq:
            q[entry.slice] = np.asarray(values, dtype=float)
    entities = robot_entities(scene) + robot_entities(scene, START_PREFIX, START_ALPHA)
    tf = robot_transforms(scene, q, 0) + robot_transforms(scene, scene.start, 0, START_PREFIX)
    return [
        SceneMessage("/cstr/robot_tf", fg.FRAME_TRANSFORMS, 0, fg.frame_transforms(tf)),
        SceneMessage(ROBOT_TOPIC, fg.SCENE_UPDATE, 0, fg.scene_update(entities)),
    ]


_SCHEMAS: dict[str, dict[str, Any]] = {
    fg.SCENE_UPDATE: fg.SCENE_UPDATE_SCHEMA,
    fg.FRAME_TRANSFORMS: fg.FRAME_TRANSFORMS_SCHEMA,
    CONTROL_TICK: CONTROL_TICK_SCHEMA,
}


def write_run(path: Path, run: ControlRun, loaded: LoadedTask) -> tuple[str, ...]:
    """Write a controller run to ``path`` as MCAP, atomically; returns warnings.

    Raises:
        OSError: the file could not be written; ``path`` is left as it was.
    """
    from cstr.cli.writers import write_atomic

    messages, warnings = run_messages(run, loaded)
    metadata = {
        "task": str(loaded.path),
        "solver": run.report.solver,
        "rate": f"{run.report.rate:g}",
        "ticks": str(run.report.ticks),
    }
    write_atomic(path, lambda stream: write_messages(messages, _SCHEMAS, metadata, stream))
    return tuple(warnings)
