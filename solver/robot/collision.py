"""Signed distances between robot links, attached shapes and obstacles (thesis eq. 2.3, 2.5).

The collision constraint of the thesis keeps every link at a distance d >= d_min
from the obstacles (eq. 2.3, Table 2.6). Distances are computed by coal on
convex shapes: each link mesh is replaced by its convex hull
(:func:`cstr.solver.robot.shapes.mesh_hull`), primitives are kept. The hull
contains the mesh, so the hull distance is a lower bound of the mesh distance.

Conventions for a pair (a, b): ``a`` is a robot link or attached shape, ``b``
an obstacle, or for self-collision another link. ``distance`` is signed, negative
when the shapes overlap (minus the penetration depth). ``normal`` is the unit
vector from b to a: moving a along it increases the distance, also when the
shapes overlap. Witness points are in the world frame, with
``point_a - point_b = distance * normal``.

The distance gradient with respect to the joint positions is
dd/dq = n . J_a(p_a) - n . J_b(p_b), with J_x(p) the world-aligned linear
Jacobian of the body carrying x at the witness point p (obstacles are fixed).

Speed: a full query is one ``pin.computeDistances`` call (forward kinematics,
placements, every pair in C++) and a read-back of one witness point and the
normal per pair. The read-back costs more than coal's distances on the convex
shapes (a few microseconds for twenty pairs near the previous configuration,
where GJK starts from its cached guess), so with ``cutoff`` every pair is
still computed but only the pairs within the cutoff are read back; the
others are inactive rows with a zero gradient.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import coal
import numpy as np
import pinocchio as pin

from cstr.solver.errors import InputError, UnknownFrame
from cstr.solver.robot.shapes import (
    Obstacle,
    bvh_hull,
    convex_from_hull,
    mesh_hull,
    obstacle_geometry,
)

__all__ = ["Distances", "RobotCollision", "disabled_pairs", "GJK_TOLERANCE"]

GJK_TOLERANCE = 1e-10
"""Convergence tolerance of coal's GJK and EPA, m. Coal's default (1e-6) leaves noise of
about 1e-6 m in the distances, as large as the changes a finite-difference step makes."""


class Distances(NamedTuple):
    """Result of a distance query, one row per pair.

    Attributes:
        names: (a, b) names of the P pairs (geometry names; obstacles by their name).
        pair: (P,) indices of the rows in :attr:`RobotCollision.pairs`.
        distance: (P,) signed distance in m (negative when overlapping). Where
            ``exact`` is False (queries with a cutoff) it is a lower bound of the
            distance that exceeds the cutoff.
        point_a: (P, 3) witness point on a, world frame, m (nan where not exact).
        point_b: (P, 3) witness point on b, world frame, m (nan where not exact).
        normal: (P, 3) unit normal from b to a (nan where not exact).
        exact: (P,) True where the distance is coal's and the witness points are given.
    """

    names: tuple[tuple[str, str], ...]
    pair: np.ndarray
    distance: np.ndarray
    point_a: np.ndarray
    point_b: np.ndarray
    normal: np.ndarray
    exact: np.ndarray


def disabled_pairs(srdf: str | Path) -> frozenset[frozenset[str]]:
    """Link pairs an SRDF file disables for self-collision (``disable_collisions``).

    Args:
        srdf: path of the SRDF file.

    Returns:
        The unordered pairs of link names.

    Raises:
        InputError: the file is missing or is not XML.
    """
    path = Path(srdf)
    if not path.is_file():
        raise InputError(f"SRDF file not found: {srdf}")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise InputError(f"SRDF file {srdf} is not valid XML: {exc}") from exc
    return frozenset(
        frozenset((e.get("link1", ""), e.get("link2", ""))) for e in root.iter("disable_collisions")
    )


def _se3(T: np.ndarray, what: str) -> pin.SE3:
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise InputError(f"{what}: expected a finite (4, 4) pose, got shape {T.shape}")
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise InputError(f"{what}: the rotation block is not a rotation matrix")
    return pin.SE3(R.copy(), T[:3, 3].copy())


class RobotCollision:
    """Distance queries between a robot's links, attached shapes and fixed obstacles.

    Pairs: every robot geometry (link hull or primitive, attached shape) with
    every obstacle; with ``self_collision`` also every pair of robot geometries
    except those on the same body, on adjacent bodies (a joint and its parent
    joint) and the link pairs the SRDF disables.

    The object keeps its own ``pin.Data`` and ``pin.GeometryData`` (not thread-safe).

    Args:
        model: the robot's kinematic model.
        collision_model: its collision geometries (meshes are replaced by their hulls).
        obstacles: fixed obstacles in the world frame.
        srdf: SRDF file whose ``disable_collisions`` are excluded from self pairs.
        self_collision: add the self-collision pairs.

    Raises:
        InputError: duplicate names, bad obstacle, missing SRDF or mesh file.
    """

    def __init__(
        self,
        model: pin.Model,
        collision_model: pin.GeometryModel,
        obstacles: Sequence[Obstacle] = (),
        srdf: str | Path | None = None,
        self_collision: bool = False,
    ) -> None:
        self._model = model
        self._data = model.createData()
        self._self_collision = bool(self_collision)
        self._disabled = disabled_pairs(srdf) if srdf is not None else frozenset()
        self._gm = pin.GeometryModel()
        self._link: list[str] = []  # body (link) name of each geometry
        self._moving: list[bool] = []  # robot geometry (True) or obstacle (False)
        self._ignore: list[frozenset[str]] = []  # extra link names excluded from self pairs
        self._ratio: dict[str, float] = {}
        for go in collision_model.geometryObjects:
            geometry = self._convex(go)
            self._add(
                pin.GeometryObject(go.name, go.parentJoint, go.parentFrame, go.placement, geometry),
                model.frames[go.parentFrame].name,
                True,
            )
        for obstacle in obstacles:
            self.add_obstacle(obstacle)
        self._build()

    def _convex(self, go: pin.GeometryObject) -> coal.CollisionGeometry:
        """The geometry used for distances: hull of a mesh, primitives unchanged."""
        geometry = go.geometry
        if not isinstance(geometry, coal.BVHModelBase):
            return geometry
        if go.meshPath and Path(go.meshPath).is_file():
            hull = mesh_hull(go.meshPath, go.meshScale)
        else:
            hull = bvh_hull(geometry)
        self._ratio[go.name] = hull.volume_ratio
        return convex_from_hull(hull)

    def _add(self, go: pin.GeometryObject, link: str, moving: bool, ignore=frozenset()) -> None:
        if self._gm.existGeometryName(go.name):
            raise InputError(f"collision shape name '{go.name}' is used twice")
        self._gm.addGeometryObject(go)
        self._link.append(link)
        self._moving.append(moving)
        self._ignore.append(frozenset(ignore))

    def add_obstacle(self, obstacle: Obstacle) -> None:
        """Add a fixed obstacle (pairs with every robot geometry).

        Raises:
            InputError: bad shape, dimensions or pose, or a name already used.
        """
        geometry = obstacle_geometry(obstacle)
        T = _se3(obstacle.T_world_obstacle, f"obstacle '{obstacle.name}'")
        self._add(pin.GeometryObject(obstacle.name, 0, 0, T, geometry), obstacle.name, False)
        if hasattr(self, "_gd"):
            self._build()

    def move_obstacle(self, name: str, T_world_obstacle: np.ndarray) -> bool:
        """Move obstacle ``name`` to a new world pose (a moving obstacle, thesis Section 4.7.2).

        The geometry model's placement of the obstacle is replaced; the next
        query places it there (pairs and cached handles stay as they are).

        Args:
            name: the obstacle's name.
            T_world_obstacle: (4, 4) its new pose in the world frame.

        Returns:
            True if this object holds an obstacle ``name`` (it moved), False if
            not (a self-collision query, or a collision entry covering other
            obstacles), so one set of poses can be sent to every query.

        Raises:
            InputError: the pose is not a rigid (4, 4) transformation.
        """
        gm = self._gm
        if not gm.existGeometryName(name):
            return False
        index = int(gm.getGeometryId(name))
        if self._moving[index]:
            return False  # a robot geometry of that name, not an obstacle
        placement = _se3(T_world_obstacle, f"obstacle '{name}'")
        gm.geometryObjects[index].placement = placement
        return True

    def attach(
        self,
        frame_id: int | str,
        geometry: coal.CollisionGeometry,
        T_frame_shape: np.ndarray,
        name: str,
        ignore: Sequence[str] = (),
    ) -> None:
        """Attach a shape to a robot frame (a tool's collision shape, a grasped object).

        The shape moves with the frame's joint and is paired with every obstacle,
        and with self-collision on, with the robot's links except those on its
        own body, on adjacent bodies and the links named in ``ignore``.

        Args:
            frame_id: index or name of a frame of the model.
            geometry: a coal shape in the shape frame (see :mod:`.shapes`).
            T_frame_shape: (4, 4) pose of the shape frame in the robot frame.
            name: unique name of the shape, used in pair names.
            ignore: link names never paired with this shape (e.g. gripper fingers).

        Raises:
            UnknownFrame: the frame is not in the model.
            InputError: the name is used already or the pose is not a pose.
        """
        model = self._model
        names = [f.name for f in model.frames]
        if isinstance(frame_id, str):
            if not model.existFrame(frame_id):
                raise UnknownFrame(frame_id, names, "attach")
            frame_id = model.getFrameId(frame_id)
        if not 0 <= int(frame_id) < model.nframes:
            raise UnknownFrame(str(frame_id), names, "attach")
        frame = model.frames[int(frame_id)]
        T = frame.placement * _se3(T_frame_shape, f"attached shape '{name}'")
        go = pin.GeometryObject(name, frame.parentJoint, int(frame_id), T, geometry)
        self._add(go, name, True, ignore)
        self._build()

    def _self_pair(self, i: int, j: int) -> bool:
        """Whether robot geometries i and j form a self-collision pair."""
        ji = self._gm.geometryObjects[i].parentJoint
        jj = self._gm.geometryObjects[j].parentJoint
        parents = self._model.parents
        if ji == jj or parents[ji] == jj or parents[jj] == ji:
            return False
        li, lj = self._link[i], self._link[j]
        if li == lj or frozenset((li, lj)) in self._disabled:
            return False
        return lj not in self._ignore[i] and li not in self._ignore[j]

    def _build(self) -> None:
        """Pairs, geometry data and cached result handles."""
        gm, model = self._gm, self._model
        gm.removeAllCollisionPairs()
        robot = [i for i, moving in enumerate(self._moving) if moving]
        fixed = [i for i, moving in enumerate(self._moving) if not moving]
        pairs = [(i, o) for i in robot for o in fixed]
        if self._self_collision:
            pairs += [
                (i, j) for k, i in enumerate(robot) for j in robot[k + 1 :] if self._self_pair(i, j)
            ]
        for i, j in pairs:
            gm.addCollisionPair(pin.CollisionPair(i, j))
        self._gd = pin.GeometryData(gm)
        for request in self._gd.distanceRequests:
            request.gjk_tolerance = GJK_TOLERANCE
            request.epa_tolerance = GJK_TOLERANCE
        # handles into the geometry data's storage, updated in place by each query
        self._results = [self._gd.distanceResults[k] for k in range(len(pairs))]
        names = [go.name for go in gm.geometryObjects]
        self._pairs = tuple((names[i], names[j]) for i, j in pairs)
        self._first = np.array([i for i, _ in pairs], dtype=np.int64)
        self._second = np.array([j for _, j in pairs], dtype=np.int64)
        joints = np.array([go.parentJoint for go in gm.geometryObjects], dtype=np.int64)
        self._joint_a = joints[self._first]
        self._joint_b = joints[self._second]
        self._robot = robot
        # support[j, k]: velocity k moves the body of joint j
        support = np.zeros((model.njoints, model.nv), dtype=bool)
        for j in range(1, model.njoints):
            for s in model.supports[j]:
                if s > 0:
                    start = model.idx_vs[s]
                    support[j, start : start + model.nvs[s]] = True
        self._sign = support[self._joint_a].astype(float) - support[self._joint_b]

    @property
    def pairs(self) -> tuple[tuple[str, str], ...]:
        """(a, b) names of all pairs, in the row order of a full query."""
        return self._pairs

    @property
    def geometry_model(self) -> pin.GeometryModel:
        """The convex geometries (hulls, primitives, attached shapes, obstacles)."""
        return self._gm

    @property
    def volume_ratios(self) -> dict[str, float]:
        """Hull volume / mesh volume of every mesh geometry (nan: mesh not watertight)."""
        return dict(self._ratio)

    def _q(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (self._model.nq,) or not math.isfinite(q.sum()):
            raise InputError(
                f"configuration: expected {self._model.nq} finite joint values, got shape {q.shape}"
            )
        return q

    def _read(self, rows: np.ndarray | None) -> tuple[np.ndarray, ...]:
        """Distance, witness points and normal (b to a) of the pairs ``rows`` (None: all).

        Only the first witness point and the normal are read back; the second is
        ``point_a - distance * normal``, which is how coal relates them.
        """
        results = self._results
        chosen = results if rows is None else [results[k] for k in rows]
        if not chosen:
            empty = np.empty((0, 3))
            return np.empty(0), empty, empty.copy(), empty.copy()
        distance = np.array([r.min_distance for r in chosen])
        point_a = np.concatenate([r.getNearestPoint1() for r in chosen]).reshape(-1, 3)
        normal = np.concatenate([r.normal for r in chosen]).reshape(-1, 3)
        np.negative(normal, out=normal)
        return distance, point_a, point_a - distance[:, None] * normal, normal

    def distances(
        self, q: np.ndarray, cutoff: float | None = None, pairs: np.ndarray | None = None
    ) -> Distances:
        """Signed distances, witness points and normals at configuration ``q``.

        Args:
            q: (nq,) joint positions.
            cutoff: if given, only pairs closer than ``cutoff`` m get witness
                points and normals. Every pair's distance is computed (coal, in
                C++: cheap on convex shapes, and faster than reading results
                back into Python); the pairs farther than ``cutoff`` are not read
                back: such rows have ``exact`` False, coal's distance (> ``cutoff``)
                and nan witness points.
            pairs: indices into :attr:`pairs` to compute (default: all), in order.

        Returns:
            One row per requested pair.

        Raises:
            InputError: ``q`` has the wrong length or is not finite, or ``pairs``
                holds an index out of range.
        """
        q = self._q(q)
        model, data, gm, gd = self._model, self._data, self._gm, self._gd
        count = len(self._pairs)
        if pairs is None:
            rows = np.arange(count)
            names = self._pairs
        else:
            rows = np.asarray(pairs, dtype=np.int64).reshape(-1)
            if rows.size and (rows.min() < -count or rows.max() >= count):
                raise InputError(f"pairs: indices must be below {count}, got {rows.tolist()}")
            rows = rows % max(count, 1)
            names = tuple(self._pairs[k] for k in rows)
        if pairs is None:
            pin.computeDistances(model, data, gm, gd, q)
        else:
            pin.forwardKinematics(model, data, q)
            pin.updateGeometryPlacements(model, data, gm, gd)
            for k in rows:
                pin.computeDistance(gm, gd, int(k))
        if cutoff is None:
            distance, point_a, point_b, normal = self._read(None if pairs is None else rows)
            return Distances(
                names, rows, distance, point_a, point_b, normal, np.ones(rows.size, dtype=bool)
            )
        results = self._results
        chosen = results if pairs is None else [results[k] for k in rows]
        distance = np.array([r.min_distance for r in chosen])
        near = np.flatnonzero(distance <= cutoff)
        exact = np.zeros(rows.size, dtype=bool)
        point_a = np.full((rows.size, 3), np.nan)
        point_b = np.full((rows.size, 3), np.nan)
        normal = np.full((rows.size, 3), np.nan)
        if near.size:
            exact[near] = True
            _, point_a[near], point_b[near], normal[near] = self._read(rows[near])
        return Distances(names, rows, distance, point_a, point_b, normal, exact)

    def distance_rows(
        self, q: np.ndarray, cutoff: float | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every pair's distance and gradient at ``q`` in one pass (a solver's rows).

        The same figures as :meth:`distances` followed by :meth:`gradient`, without
        the witness points that a solver does not read: one coal query for every
        pair, and the normals and witness points read back only for the pairs
        within ``cutoff`` (all without it).

        Args:
            q: (nq,) joint positions.
            cutoff: pairs farther than this (m) get a zero gradient row.

        Returns:
            ``(distance, gradient, exact)``: (P,) signed distances (m, coal's for
            every pair), (P, nv) their gradient (m per unit of joint velocity;
            zero rows beyond the cutoff) and the (P,) mask of the rows within it.

        Raises:
            InputError: ``q`` has the wrong length or is not finite.
        """
        q = self._q(q)
        model, data = self._model, self._data
        count = len(self._pairs)
        if not count:
            return np.zeros(0), np.zeros((0, model.nv)), np.zeros(0, dtype=bool)
        pin.computeDistances(model, data, self._gm, self._gd, q)
        results = self._results
        distance = np.array([r.min_distance for r in results])
        if cutoff is None:
            near, chosen = None, results
            exact = np.ones(count, dtype=bool)
        else:
            exact = distance <= cutoff
            near = np.flatnonzero(exact)
            chosen = [results[k] for k in near]
        if not chosen:
            return distance, np.zeros((count, model.nv)), exact
        p = np.concatenate([r.getNearestPoint1() for r in chosen]).reshape(-1, 3)
        n = np.concatenate([r.normal for r in chosen]).reshape(-1, 3)
        np.negative(n, out=n)  # coal's normal points from a to b
        J = pin.computeJointJacobians(model, data, q)
        row = self._rows(J, p, n, self._sign if near is None else self._sign[near])
        if near is None:
            return distance, row, exact
        out = np.zeros((count, model.nv))
        out[near] = row
        return distance, out, exact

    @staticmethod
    def _rows(J: np.ndarray, p: np.ndarray, n: np.ndarray, sign: np.ndarray) -> np.ndarray:
        """Distance gradient rows ``n . J_a(p)`` (k, nv) from witness points and normals (k, 3).

        A body point p moves at v + w x p (J's linear rows are the velocity of the
        body point at the world origin), so n . v_p = n . v + (p x n) . w. The
        same joint moves both witness points of a pair with the same
        (p_b x n = p_a x n as p_a - p_b is along n) and cancels: ``sign`` keeps
        the joints moving only a (+1) or only b (-1).
        """
        arm = np.empty_like(p)
        arm[:, 0] = p[:, 1] * n[:, 2] - p[:, 2] * n[:, 1]
        arm[:, 1] = p[:, 2] * n[:, 0] - p[:, 0] * n[:, 2]
        arm[:, 2] = p[:, 0] * n[:, 1] - p[:, 1] * n[:, 0]
        row = n @ J[:3] + arm @ J[3:]
        row *= sign
        return row

    def min_distance(self, q: np.ndarray) -> float:
        """Smallest signed distance over all pairs at ``q`` in m (inf without pairs)."""
        q = self._q(q)
        if not self._pairs:
            return float("inf")
        pin.computeDistances(self._model, self._data, self._gm, self._gd, q)
        return min(r.min_distance for r in self._results)

    def gradient(self, q: np.ndarray, distances: Distances) -> np.ndarray:
        """Jacobian of the distances with respect to the joint velocities.

        Row i is n . J_a(p_a) - n . J_b(p_b) with the witness points and normal
        of row i of ``distances`` (computed at the same ``q``); rows that are not
        exact are zero.

        Args:
            q: (nq,) joint positions the distances were computed at.
            distances: a result of :meth:`distances` at ``q``.

        Returns:
            (P, nv) gradient in m per unit of joint velocity (m/rad, m/m).
        """
        q = self._q(q)
        J = pin.computeJointJacobians(self._model, self._data, q)  # world frame, (6, nv)
        exact = distances.exact
        n, p, pair = distances.normal, distances.point_a, distances.pair
        rows = None if exact.all() else np.flatnonzero(exact)
        if rows is not None:
            n, p, pair = n[rows], p[rows], pair[rows]
        row = self._rows(J, p, n, self._sign[pair])
        if rows is None:
            return row
        out = np.zeros((exact.size, J.shape[1]))
        out[rows] = row
        return out
