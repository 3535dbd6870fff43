"""Robot models: loading the shipped robots with pinocchio, frame kinematics and Jacobians.

The robots are named in ``robots/robots.json`` (the registry): each entry gives
its URDF (a file of ours under ``robots/``, or a ``package://example-robot-data/...``
URI resolved in the installed example-robot-data data files), the SRDF that
lists the self-collision pairs to ignore, the joints to lock (the Panda's
fingers), the tool mounting frames (flanges) and a home configuration.

Every robot's joints are revolute or prismatic with finite limits, so a
configuration is one number per joint (``nq == nv``): radians or metres.

The base pose ``T_world_base`` is *baked into the model*: the placements of
the root joints, of the frames and of the geometry objects attached to the
universe are premultiplied by it. Everything pinocchio computes on
:attr:`Robot.model` (``data.oMf``, ``data.oMi``, geometry placements, Jacobians)
is therefore in the world frame, and :meth:`Robot.fk` returns
``data.oMf`` directly.

Thesis Section 3.5.2 (the configuration-space solver) works on these
kinematics; Section 2.5 (environment constraints) on the collision models.
"""

from __future__ import annotations

import functools
import importlib.metadata
import json
import sysconfig
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from cstr.robots import ROBOTS_DIR
from cstr.solver.errors import InputError, UnknownFrame, UnknownRobot

if TYPE_CHECKING:  # pragma: no cover
    import pinocchio as pin

__all__ = [
    "frame_index",
    "REGISTRY_FILE",
    "Robot",
    "RobotInfo",
    "RobotSpec",
    "describe_robot",
    "example_robot_data_dir",
    "load_robot",
    "resolve_source",
    "robot_names",
    "robot_spec",
]

REGISTRY_FILE = ROBOTS_DIR / "robots.json"
"""The robot registry (see the module docstring)."""

_ERD_SCHEME = "package://"
_ERD_SUBDIR = Path("share") / "example-robot-data"


class RobotSpec(NamedTuple):
    """One registry entry of ``robots/robots.json``.

    Attributes:
        name: The robot's name (``ur5``, ``panda``, ...).
        description: One line for listings.
        urdf: Path of the URDF file.
        srdf: Path of the SRDF listing self-collision pairs to ignore, or None.
        lock_joints: Joints fixed at ``lock_values`` by ``pin.buildReducedModel``.
        lock_values: (len(lock_joints),) the locked joints' values (rad or m).
        flanges: Tool mounting frames, the first being the default.
        home: (n,) the home configuration (rad or m).
    """

    name: str
    description: str
    urdf: Path
    srdf: Path | None
    lock_joints: tuple[str, ...]
    lock_values: tuple[float, ...]
    flanges: tuple[str, ...]
    home: tuple[float, ...]



def frame_index(model: Any, frame: int | str) -> int:
    """The id of a frame of a pinocchio model given by id or name.

    Raises:
        UnknownFrame: no frame has that name or id (the message lists the names).
    """
    names = [f.name for f in model.frames]
    if isinstance(frame, str):
        if frame not in names:
            raise UnknownFrame(frame, names)
        return model.getFrameId(frame)
    fid = int(frame)
    if not 0 <= fid < len(names):
        raise UnknownFrame(str(frame), names)
    return fid

def example_robot_data_dir() -> Path:
    """The ``share`` folder holding the installed ``example-robot-data/robots/`` tree.

    The example-robot-data wheel installs its files under
    ``<prefix>/cmeel.prefix/share/example-robot-data``; ``package://`` URIs in its
    URDFs (``package://example-robot-data/robots/...``) resolve relative to the
    returned folder, which is also the package directory given to pinocchio.

    Raises:
        InputError: example-robot-data is not installed.
    """
    return _erd_share()


@functools.cache
def _erd_share() -> Path:
    candidates: list[Path] = []
    try:
        dist = importlib.metadata.distribution("example-robot-data")
        candidates.append(Path(str(dist.locate_file("cmeel.prefix"))) / "share")
    except importlib.metadata.PackageNotFoundError:
        pass
    for key in ("purelib", "platlib", "data"):
        base = Path(sysconfig.get_paths()[key])
        candidates += [base / "cmeel.prefix" / "share", base / "share"]
    for share in candidates:
        if (share / "example-robot-data" / "robots").is_dir():
            return share.resolve()
    raise InputError(
        "the example-robot-data package is not installed (pip install example-robot-data); "
        "its robot files are needed for the ur5, panda and dual_ur5 robots"
    )


def resolve_source(source: str) -> Path:
    """The file a registry source names.

    Args:
        source: ``package://example-robot-data/<path>`` for a file of
            example-robot-data, or a path relative to ``robots/``.

    Returns:
        The absolute path (not checked for existence).
    """
    if source.startswith(_ERD_SCHEME):
        return example_robot_data_dir() / source[len(_ERD_SCHEME) :]
    return ROBOTS_DIR / source


@functools.cache
def _registry() -> Mapping[str, RobotSpec]:
    raw = json.loads(REGISTRY_FILE.read_text())
    specs: dict[str, RobotSpec] = {}
    for name, entry in raw["robots"].items():
        lock = entry.get("lock_joints", {})
        specs[name] = RobotSpec(
            name=name,
            description=entry["description"],
            urdf=resolve_source(entry["urdf"]),
            srdf=None if entry.get("srdf") is None else resolve_source(entry["srdf"]),
            lock_joints=tuple(lock),
            lock_values=tuple(float(v) for v in lock.values()),
            flanges=tuple(entry["flanges"]),
            home=tuple(float(v) for v in entry["home"]),
        )
    return MappingProxyType(specs)


def robot_names() -> tuple[str, ...]:
    """Names of the robots cstr ships, in registry order."""
    return tuple(_registry())


def robot_spec(name: str) -> RobotSpec:
    """The registry entry of robot ``name``.

    Raises:
        UnknownRobot: ``name`` is not a shipped robot (the message lists them).
    """
    specs = _registry()
    if name not in specs:
        raise UnknownRobot(name, tuple(specs))
    return specs[name]


class _Parsed(NamedTuple):
    """A robot's parsed models, before the base pose is applied (cached, never mutated)."""

    model: Any
    collision: Any


@functools.cache
def _mesh_loader() -> Any:
    """One coal mesh cache for the process: a mesh file is read once (the UR5's for both robots)."""
    import coal

    return coal.CachedMeshLoader()


def _package_dirs(spec: RobotSpec) -> list[str]:
    return [str(example_robot_data_dir())] if "package://" in spec.urdf.read_text() else []


def _reduce(spec: RobotSpec, model: Any, geometry: list[Any]) -> tuple[Any, list[Any]]:
    """Lock the spec's locked joints (``pin.buildReducedModel``), geometry models included."""
    import pinocchio as pin

    if not spec.lock_joints:
        return model, geometry
    q_ref = pin.neutral(model)
    ids = []
    for joint, value in zip(spec.lock_joints, spec.lock_values, strict=True):
        jid = model.getJointId(joint)
        q_ref[model.idx_qs[jid]] = value
        ids.append(jid)
    if not geometry:
        return pin.buildReducedModel(model, ids, q_ref), []
    reduced, geometry = pin.buildReducedModel(model, geometry, ids, q_ref)
    return reduced, list(geometry)


def _with_geometry(name: str, kind: str) -> tuple[Any, Any]:
    """A robot's reduced model and its reduced ``"COLLISION"`` or ``"VISUAL"`` geometry model."""
    import pinocchio as pin

    spec = robot_spec(name)
    model = pin.buildModelFromUrdf(str(spec.urdf))
    geometry = pin.buildGeomFromUrdf(
        model, str(spec.urdf), getattr(pin, kind), None, _package_dirs(spec), _mesh_loader()
    )
    model, (geometry,) = _reduce(spec, model, [geometry])
    return model, geometry


@functools.cache
def _parsed(name: str) -> _Parsed:
    """Parse a robot's URDF and collision meshes once per process; lock its locked joints."""
    return _Parsed(*_with_geometry(name, "COLLISION"))


@functools.cache
def _parsed_visual(name: str) -> Any:
    """The visual geometry model of a robot (its meshes are slow to read: only on demand)."""
    return _with_geometry(name, "VISUAL")[1]


@functools.cache
def _kinematic_model(name: str) -> Any:
    """The reduced kinematic model alone (no meshes read): cheap, for listings."""
    import pinocchio as pin

    spec = robot_spec(name)
    return _reduce(spec, pin.buildModelFromUrdf(str(spec.urdf)), [])[0]


def _se3(T: np.ndarray) -> pin.SE3:
    import pinocchio as pin

    return pin.SE3(np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3]))


def _with_base(model: Any, T_world_base: np.ndarray) -> Any:
    """An independent copy of ``model`` with ``T_world_base`` baked into its root placements."""
    import pinocchio as pin

    model = pin.Model(model)
    if np.array_equal(T_world_base, np.eye(4)):
        return model
    M = _se3(T_world_base)
    for jid in range(1, model.njoints):
        if model.parents[jid] == 0:
            model.jointPlacements[jid] = M * model.jointPlacements[jid]
    for fid in range(1, model.nframes):
        if model.frames[fid].parentJoint == 0:
            model.frames[fid].placement = M * model.frames[fid].placement
    return model


def _geometry_with_base(geometry_model: Any, T_world_base: np.ndarray) -> Any:
    """A copy of ``geometry_model`` (shapes shared) with the base pose applied to its root."""
    geometry_model = geometry_model.copy()
    if np.array_equal(T_world_base, np.eye(4)):
        return geometry_model
    M = _se3(T_world_base)
    for gid in range(geometry_model.ngeoms):
        obj = geometry_model.geometryObjects[gid]
        if obj.parentJoint == 0:
            obj.placement = M * obj.placement
    return geometry_model


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.flags.writeable = False
    return a


def _check_pose(T: np.ndarray | None) -> np.ndarray:
    if T is None:
        return _readonly(np.eye(4))
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise InputError(f"T_world_base must be a finite 4x4 matrix, got shape {T.shape}")
    R = T[:3, :3]
    if (
        not np.allclose(R.T @ R, np.eye(3), atol=1e-6)
        or np.linalg.det(R) < 0
        or not np.allclose(T[3], [0, 0, 0, 1])
    ):
        raise InputError("T_world_base is not a rigid transformation (rotation + translation)")
    return _readonly(T)


@dataclass(frozen=True, eq=False)
class Robot:
    """A loaded robot: pinocchio models with the base pose applied, limits and frames.

    Build one with :func:`load_robot`. Each loaded robot has its own ``model``,
    ``data`` and geometry models (the parsed meshes are shared); ``data`` is
    the workspace of :meth:`fk` and :meth:`jacobian`, so a robot is not to be
    used from several threads at once.

    Attributes:
        name: Registry name.
        model: The kinematic model, in the world frame (the base pose is
            baked into its root placements, see the module docstring).
        data: Workspace for ``model``.
        collision_model: Collision geometry (meshes or primitives per link).
        visual_model: Visual geometry (read on first access: its meshes take
            most of a cold load).
        flanges: Tool mounting frame names; the first is the default frame of
            :meth:`fk` and :meth:`jacobian`.
        srdf: SRDF whose ``disable_collisions`` pairs self-collision checks skip
            (``pin.removeCollisionPairs(model, collision_model, str(srdf))``), or None.
        nq: Number of joints (``model.nq == model.nv``).
        joint_names: (nq,) joint names in configuration order.
        joint_kinds: (nq,) ``"revolute"`` or ``"prismatic"``.
        lower: (nq,) lower joint limits (rad or m).
        upper: (nq,) upper joint limits (rad or m).
        velocity: (nq,) velocity limits (rad/s or m/s).
        home: (nq,) the home configuration (rad or m).
        T_world_base: (4, 4) pose of the robot's base (the URDF root) in the world.
    """

    name: str
    model: Any
    data: Any
    collision_model: Any
    flanges: tuple[str, ...]
    srdf: Path | None
    nq: int
    joint_names: tuple[str, ...]
    joint_kinds: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    home: np.ndarray
    T_world_base: np.ndarray

    @functools.cached_property
    def visual_model(self) -> Any:  # noqa: D102 - documented in the class docstring
        return _geometry_with_base(_parsed_visual(self.name), self.T_world_base)

    def frame_names(self) -> tuple[str, ...]:
        """Names of every frame of the model (links, joints, fixed joints), in model order."""
        return tuple(dict.fromkeys(f.name for f in self.model.frames))

    def frame_id(self, name: str) -> int:
        """Index of the frame called ``name`` in ``model.frames``.

        Raises:
            UnknownFrame: no frame has that name (the message lists them all).
        """
        if self.model.existFrame(name):
            return int(self.model.getFrameId(name))
        raise UnknownFrame(name, self.frame_names(), where=f"robot {self.name}")

    def _fid(self, frame: str | int | None) -> int:
        if frame is None:
            return self.frame_id(self.flanges[0])
        if isinstance(frame, str):
            return self.frame_id(frame)
        fid = int(frame)
        if not 0 <= fid < self.model.nframes:
            raise UnknownFrame(str(frame), self.frame_names(), where=f"robot {self.name}")
        return fid

    def _q(self, q: np.ndarray | Sequence[float]) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (self.nq,):
            raise InputError(
                f"robot {self.name}: a configuration has {self.nq} joint values, got shape "
                f"{q.shape}"
            )
        return q

    def fk(self, q: np.ndarray | Sequence[float], frame: str | int | None = None) -> np.ndarray:
        """Forward kinematics of one frame.

        Args:
            q: (nq,) joint configuration (rad or m).
            frame: Frame name or index; the default flange when None.

        Returns:
            (4, 4) ``T_world_frame``.

        Raises:
            UnknownFrame: ``frame`` is not a frame of the robot.
            InputError: ``q`` has the wrong length.
        """
        import pinocchio as pin

        fid = self._fid(frame)
        pin.forwardKinematics(self.model, self.data, self._q(q))
        return pin.updateFramePlacement(self.model, self.data, fid).homogeneous

    def jacobian(
        self, q: np.ndarray | Sequence[float], frame: str | int | None = None
    ) -> np.ndarray:
        """Geometric Jacobian of a frame's origin, in world-aligned axes.

        Row ``i`` of ``J @ dq`` is the linear velocity (rows 0-2, m/s) of the
        frame origin and the angular velocity (rows 3-5, rad/s) of the frame,
        both expressed in world axes (``pin.LOCAL_WORLD_ALIGNED``).

        Args:
            q: (nq,) joint configuration.
            frame: Frame name or index; the default flange when None.

        Returns:
            (6, nq) Jacobian.
        """
        import pinocchio as pin

        fid = self._fid(frame)
        return pin.computeFrameJacobian(
            self.model, self.data, self._q(q), fid, pin.LOCAL_WORLD_ALIGNED
        )

    def random_configuration(self, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
        """Configurations drawn uniformly within the joint limits.

        Args:
            rng: Random generator (e.g. ``np.random.default_rng(seed)``).
            n: Number of configurations; None for a single one.

        Returns:
            (nq,) when ``n`` is None, else (n, nq).
        """
        size = (self.nq,) if n is None else (int(n), self.nq)
        return rng.uniform(self.lower, self.upper, size=size)

    def within_limits(self, q: np.ndarray | Sequence[float], tol: float = 0.0) -> bool:
        """Whether ``lower - tol <= q <= upper + tol`` for every joint.

        Args:
            q: (nq,) configuration.
            tol: Allowed excess (rad or m).
        """
        q = self._q(q)
        return bool(np.all(q >= self.lower - tol) and np.all(q <= self.upper + tol))


_REVOLUTE = frozenset({"RX", "RY", "RZ", "RevoluteUnaligned"})
_PRISMATIC = frozenset({"PX", "PY", "PZ", "PrismaticUnaligned"})


def _joint_kind(joint: Any) -> str:
    """``revolute`` or ``prismatic`` for a one-DoF pinocchio joint model."""
    body = joint.shortname().removeprefix("JointModel")
    if body in _REVOLUTE:
        return "revolute"
    if body in _PRISMATIC:
        return "prismatic"
    raise InputError(f"joint type {body} is not supported (revolute or prismatic only)")


def load_robot(name: str, T_world_base: np.ndarray | None = None) -> Robot:
    """Load a shipped robot.

    The URDF and meshes are parsed once per process and cached; later calls
    copy the cached models (about a millisecond) and give each robot its own
    ``data``.

    Args:
        name: A name of :func:`robot_names`.
        T_world_base: (4, 4) pose of the robot base in the world; identity if None.

    Returns:
        The robot.

    Raises:
        UnknownRobot: ``name`` is not a shipped robot.
        InputError: ``T_world_base`` is not a rigid 4x4 transformation.
    """
    spec = robot_spec(name)
    T = _check_pose(T_world_base)
    parsed = _parsed(name)
    model = _with_base(parsed.model, T)
    collision = _geometry_with_base(parsed.collision, T)
    if model.nq != model.nv:  # pragma: no cover - guarded by the registry tests
        raise InputError(f"robot {name}: nq != nv (continuous or free joints are not supported)")
    joints = [model.joints[j] for j in range(1, model.njoints)]
    home = np.asarray(spec.home, dtype=float)
    if home.shape != (model.nq,):  # pragma: no cover - guarded by the registry tests
        raise InputError(f"robot {name}: home has {home.size} values, the model {model.nq} joints")
    for flange in spec.flanges:
        if not model.existFrame(flange):  # pragma: no cover - guarded by the registry tests
            raise InputError(f"robot {name}: flange frame {flange} is not in the URDF")
    return Robot(
        name=name,
        model=model,
        data=model.createData(),
        collision_model=collision,
        flanges=spec.flanges,
        srdf=spec.srdf,
        nq=int(model.nq),
        joint_names=tuple(model.names[j] for j in range(1, model.njoints)),
        joint_kinds=tuple(_joint_kind(j) for j in joints),
        lower=_readonly(model.lowerPositionLimit),
        upper=_readonly(model.upperPositionLimit),
        velocity=_readonly(model.velocityLimit),
        home=_readonly(home),
        T_world_base=T,
    )


class RobotInfo(NamedTuple):
    """What a listing shows of a robot, read without loading its meshes.

    Attributes:
        spec: The registry entry.
        joint_names: (n,) joint names in configuration order.
        joint_kinds: (n,) ``"revolute"`` or ``"prismatic"``.
        lower: (n,) lower limits (rad or m).
        upper: (n,) upper limits (rad or m).
        velocity: (n,) velocity limits (rad/s or m/s).
        frames: Every frame name of the model.
    """

    spec: RobotSpec
    joint_names: tuple[str, ...]
    joint_kinds: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    frames: tuple[str, ...]

    @property
    def dof(self) -> int:
        """Number of joints."""
        return len(self.joint_names)


def describe_robot(name: str) -> RobotInfo:
    """Joints, limits and frames of robot ``name`` from its URDF's kinematics only.

    The same numbers as :func:`load_robot` gives (the geometry is not read, so
    this takes milliseconds).

    Raises:
        UnknownRobot: ``name`` is not a shipped robot.
    """
    spec = robot_spec(name)
    model = _kinematic_model(name)
    return RobotInfo(
        spec=spec,
        joint_names=tuple(model.names[j] for j in range(1, model.njoints)),
        joint_kinds=tuple(_joint_kind(model.joints[j]) for j in range(1, model.njoints)),
        lower=_readonly(model.lowerPositionLimit),
        upper=_readonly(model.upperPositionLimit),
        velocity=_readonly(model.velocityLimit),
        frames=tuple(dict.fromkeys(f.name for f in model.frames)),
    )
