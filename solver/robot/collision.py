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
"""

from __future__ import annotations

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
    bounding_radius,
    bvh_hull,
    convex_from_hull,
    mesh_hull,
    obstacle_geometry,
)

__all__ = ["Distances", "RobotCollision", "disabled_pairs", "GJK_TOLERANCE"]

GJK_TOLERANCE = 1e-10
"""Convergence tolerance of coal's GJK and EPA (coal's default 1e-6 leaves m-level noise
of that size in the distances, which spoils finite-difference checks of the gradient)."""


class Distances(NamedTuple):
    """Result of a distance query, one row per pair.

    Attributes:
        names: (a, b) names of the P pairs (geometry names; obstacles by their name).
        pair: (P,) indices of the rows in :attr:`RobotCollision.pairs`.
        distance: (P,) signed distance in m (negative when overlapping). Where
            ``exact`` is False it is only a lower bound (bounding spheres).
        point_a: (P, 3) witness point on a, world frame, m (nan where not exact).
        point_b: (P, 3) witness point on b, world frame, m (nan where not exact).
        normal: (P, 3) unit normal from b to a (nan where not exact).
        exact: (P,) True where coal computed the distance and witness points.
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
        """Pairs, geometry data, cached result handles and bounding spheres."""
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
        self._results = [self._gd.distanceResults[k] for k in range(len(pairs))]
        names = [go.name for go in gm.geometryObjects]
        self._pairs = tuple((names[i], names[j]) for i, j in pairs)
        self._first = np.array([i for i, _ in pairs], dtype=np.int64)
        self._second = np.array([j for _, j in pairs], dtype=np.int64)
        joints = np.array([go.parentJoint for go in gm.geometryObjects], dtype=np.int64)
        self._joint_a = joints[self._first]
        self._joint_b = joints[self._second]
        self._radius = np.array([bounding_radius(go.geometry) for go in gm.geometryObjects])
        self._robot = robot
        self._centre = np.array([go.placement.translation for go in gm.geometryObjects])
        self._centre = self._centre.reshape(-1, 3)
        self._all_active = True
        # support[j, k]: velocity k moves the body of joint j
        support = np.zeros((model.njoints, model.nv), dtype=bool)
        for j in range(1, model.njoints):
            for s in model.supports[j]:
                if s > 0:
                    start = model.idx_vs[s]
                    support[j, start : start + model.nvs[s]] = True
        self._support = support
        self._mask = np.zeros((gm.ngeoms, gm.ngeoms), dtype=bool)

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
        if q.shape != (self._model.nq,) or not np.all(np.isfinite(q)):
            raise InputError(
                f"configuration: expected {self._model.nq} finite joint values, got shape {q.shape}"
            )
        return q

    def _read(self, rows: np.ndarray, exact: np.ndarray, bound: np.ndarray | None) -> Distances:
        """Gather coal's results for ``rows`` (exact ones) into a :class:`Distances`."""
        count = rows.size
        distance = np.empty(count)
        point_a = np.full((count, 3), np.nan)
        point_b = np.full((count, 3), np.nan)
        normal = np.full((count, 3), np.nan)
        results = self._results
        for k in np.flatnonzero(exact):
            r = results[rows[k]]
            distance[k] = r.min_distance
            point_a[k] = r.getNearestPoint1()
            point_b[k] = r.getNearestPoint2()
            normal[k] = r.normal
        if bound is not None:
            distance[~exact] = bound[~exact]
        pairs = self._pairs
        return Distances(
            tuple(pairs[p] for p in rows), rows, distance, point_a, point_b, -normal, exact
        )

    def _bounds(self, rows: np.ndarray) -> np.ndarray:
        """Bounding-sphere lower bounds of the distances of ``rows`` (placements updated)."""
        centre = self._centre.copy()
        oMg = self._gd.oMg
        for i in self._robot:
            centre[i] = oMg[i].translation
        a, b = self._first[rows], self._second[rows]
        gap = np.linalg.norm(centre[a] - centre[b], axis=1)
        return gap - self._radius[a] - self._radius[b]

    def distances(
        self, q: np.ndarray, cutoff: float | None = None, pairs: np.ndarray | None = None
    ) -> Distances:
        """Signed distances, witness points and normals at configuration ``q``.

        Args:
            q: (nq,) joint positions.
            cutoff: if given, pairs whose bounding spheres are farther apart than
                ``cutoff`` m are not computed: their row has ``exact`` False, a
                lower bound of the distance (> cutoff) and nan witness points.
            pairs: indices into :attr:`pairs` to compute (default: all), in order.

        Returns:
            One row per requested pair.

        Raises:
            InputError: ``q`` has the wrong length or is not finite.
        """
        q = self._q(q)
        model, data, gm, gd = self._model, self._data, self._gm, self._gd
        everything = pairs is None
        rows = np.arange(len(self._pairs)) if everything else np.asarray(pairs, dtype=np.int64)
        if cutoff is None and everything:
            if not self._all_active:
                self._set_active(rows)
            pin.computeDistances(model, data, gm, gd, q)
            return self._read(rows, np.ones(rows.size, dtype=bool), None)
        pin.forwardKinematics(model, data, q)
        pin.updateGeometryPlacements(model, data, gm, gd)
        if cutoff is None:
            for k in rows:
                pin.computeDistance(gm, gd, int(k))
            return self._read(rows, np.ones(rows.size, dtype=bool), None)
        bound = self._bounds(rows)
        exact = bound <= cutoff
        self._set_active(rows[exact])
        pin.computeDistances(gm, gd)
        return self._read(rows, exact, bound)

    def _set_active(self, rows: np.ndarray) -> None:
        """Make exactly the pairs ``rows`` active for ``pin.computeDistances``."""
        mask = self._mask
        mask[:] = False
        a, b = self._first[rows], self._second[rows]
        mask[a, b] = True
        mask[b, a] = True
        self._gd.setActiveCollisionPairs(self._gm, mask)
        self._all_active = rows.size == len(self._pairs)

    def min_distance(self, q: np.ndarray) -> float:
        """Smallest signed distance over all pairs at ``q`` in m (inf without pairs)."""
        q = self._q(q)
        if not self._pairs:
            return float("inf")
        if not self._all_active:
            self._set_active(np.arange(len(self._pairs)))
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
        exact = distances.exact[:, None]
        n = np.where(exact, distances.normal, 0.0)
        pa = np.where(exact, distances.point_a, 0.0)
        pb = np.where(exact, distances.point_b, 0.0)
        lin, ang = J[:3], J[3:]
        # velocity of the body point p: v + w x p, so n . (v + w x p) = n . v + (p x n) . w
        rows = distances.pair
        ga = (n @ lin + np.cross(pa, n) @ ang) * self._support[self._joint_a[rows]]
        gb = (n @ lin + np.cross(pb, n) @ ang) * self._support[self._joint_b[rows]]
        return ga - gb
