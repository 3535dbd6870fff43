"""Collision shapes: obstacles and the convex hulls that bound robot link meshes (thesis 2.5).

Distances for the collision constraint d >= d_min (thesis eq. 2.3) are computed
on convex shapes: coal's primitives as they are, and for a mesh its convex hull,
which contains every vertex of the mesh, so a hull distance never exceeds the
mesh distance (the bound is conservative).

Conventions (checked in tests/test_collision.py against closed forms):

- box: ``dimensions = (x, y, z)``, full side lengths in m, centred on its frame;
- sphere: ``dimensions = (radius,)``;
- cylinder and capsule: ``dimensions = (radius, length)``, the axis is the
  frame's z axis and ``length`` is the full length of the axis segment, centred
  on the frame (a capsule's end caps extend ``radius`` beyond it);
- mesh: ``mesh`` is the path to a mesh file trimesh reads (STL, OBJ, ...),
  ``dimensions`` its scale, one factor or one per axis; the obstacle is the
  mesh's convex hull.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import coal
import numpy as np
import trimesh

from cstr.solver.errors import InputError

__all__ = [
    "SHAPES",
    "Obstacle",
    "Hull",
    "obstacle_geometry",
    "mesh_hull",
    "convex_from_hull",
    "bvh_hull",
    "bounding_radius",
]

SHAPES: dict[str, int] = {"box": 3, "sphere": 1, "cylinder": 2, "capsule": 2, "mesh": -1}
"""Obstacle shapes and the number of ``dimensions`` each takes (-1: 1 or 3 scale factors)."""


class Obstacle(NamedTuple):
    """A fixed obstacle of the environment.

    Attributes:
        name: unique name, used in the pair names of distance results.
        shape: one of :data:`SHAPES`.
        dimensions: sizes in m (see the module docstring), or the mesh scale.
        T_world_obstacle: (4, 4) pose of the shape frame in the world.
        mesh: path of the mesh file, for ``shape == "mesh"`` only.
    """

    name: str
    shape: str
    dimensions: tuple[float, ...]
    T_world_obstacle: np.ndarray
    mesh: str | Path | None = None


class Hull(NamedTuple):
    """Convex hull of a mesh (read-only arrays, shared through the cache).

    Attributes:
        vertices: (V, 3) hull vertices in the mesh frame, m (scale applied).
        faces: (F, 3) vertex indices of the hull triangles, outward.
        mesh_volume: volume of the mesh in m^3 (nan if the mesh is not watertight).
        hull_volume: volume of the hull in m^3.
    """

    vertices: np.ndarray
    faces: np.ndarray
    mesh_volume: float
    hull_volume: float

    @property
    def volume_ratio(self) -> float:
        """Hull volume over mesh volume (1 for a convex mesh; nan if not watertight)."""
        return self.hull_volume / self.mesh_volume


_HULLS: dict[tuple[str, tuple[float, float, float]], Hull] = {}
"""Cache of hulls by (resolved mesh path, scale)."""


def _scale3(scale: float | Sequence[float] | np.ndarray) -> tuple[float, float, float]:
    s = np.broadcast_to(np.asarray(scale, dtype=float).ravel(), (3,))
    return float(s[0]), float(s[1]), float(s[2])


def mesh_hull(path: str | Path, scale: float | Sequence[float] = 1.0) -> Hull:
    """Convex hull of the mesh file ``path`` scaled by ``scale``, cached by path and scale.

    Args:
        path: mesh file trimesh can read.
        scale: one factor or (3,) factors per axis.

    Returns:
        The hull; its arrays are read-only and shared by every caller.

    Raises:
        InputError: the file does not exist or holds no triangles.
    """
    resolved = Path(path).expanduser().resolve()
    key = (str(resolved), _scale3(scale))
    hull = _HULLS.get(key)
    if hull is not None:
        return hull
    if not resolved.is_file():
        raise InputError(f"mesh file not found: {path}")
    try:
        mesh = trimesh.load(resolved, force="mesh")
    except Exception as exc:  # trimesh raises various types for unreadable files
        raise InputError(f"cannot read mesh file {path}: {exc}") from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise InputError(f"mesh file {path} holds no triangles")
    mesh.apply_scale(np.array(key[1]))
    hull = _hull_of_points(np.asarray(mesh.vertices), mesh)
    _HULLS[key] = hull
    return hull


def _hull_of_points(points: np.ndarray, mesh: trimesh.Trimesh | None = None) -> Hull:
    """Hull of (N, 3) points; ``mesh`` (if given) supplies the mesh volume."""
    hull_mesh = trimesh.convex.convex_hull(points)
    vertices = np.array(hull_mesh.vertices, dtype=float)
    faces = np.array(hull_mesh.faces, dtype=np.int64)
    vertices.flags.writeable = False
    faces.flags.writeable = False
    mesh_volume = float(mesh.volume) if mesh is not None and mesh.is_watertight else float("nan")
    return Hull(vertices, faces, mesh_volume, float(hull_mesh.volume))


def convex_from_hull(hull: Hull) -> coal.Convex:
    """A coal convex shape with the hull's vertices and triangles (neighbours filled by coal)."""
    points = coal.StdVec_Vec3s()
    points.extend(list(hull.vertices))
    triangles = coal.StdVec_Triangle()
    triangles.extend([coal.Triangle(int(a), int(b), int(c)) for a, b, c in hull.faces])
    return coal.Convex(points, triangles)


def bvh_hull(geometry: coal.BVHModelBase) -> Hull:
    """Hull of the vertices of a coal mesh (for meshes built in memory, without a file)."""
    return _hull_of_points(np.asarray(geometry.vertices(), dtype=float))


def _dimensions(obstacle: Obstacle) -> np.ndarray:
    if obstacle.shape not in SHAPES:
        raise InputError(
            f"obstacle '{obstacle.name}': unknown shape '{obstacle.shape}'; available: "
            + ", ".join(SHAPES)
        )
    dims = np.asarray(obstacle.dimensions, dtype=float).ravel()
    count = SHAPES[obstacle.shape]
    expected = (1, 3) if count < 0 else (count,)
    if dims.size not in expected:
        raise InputError(
            f"obstacle '{obstacle.name}': a {obstacle.shape} takes "
            + " or ".join(str(e) for e in expected)
            + f" dimensions, got {dims.size}"
        )
    if not np.all(np.isfinite(dims)) or np.any(dims <= 0.0):
        raise InputError(f"obstacle '{obstacle.name}': dimensions must be positive, got {dims}")
    return dims


def obstacle_geometry(obstacle: Obstacle) -> coal.CollisionGeometry:
    """The coal shape of an obstacle, in its own frame (place it with ``T_world_obstacle``).

    Args:
        obstacle: the obstacle; see the module docstring for the dimensions.

    Returns:
        ``coal.Box``, ``coal.Sphere``, ``coal.Cylinder``, ``coal.Capsule``, or for a
        mesh the ``coal.Convex`` of its convex hull.

    Raises:
        InputError: unknown shape, wrong number of dimensions, non-positive
            dimensions, missing or unreadable mesh file.
    """
    dims = _dimensions(obstacle)
    if obstacle.shape == "box":
        return coal.Box(*dims)
    if obstacle.shape == "sphere":
        return coal.Sphere(dims[0])
    if obstacle.shape == "cylinder":
        return coal.Cylinder(dims[0], dims[1])
    if obstacle.shape == "capsule":
        return coal.Capsule(dims[0], dims[1])
    if obstacle.mesh is None:
        raise InputError(f"obstacle '{obstacle.name}': a mesh obstacle needs a mesh file")
    return convex_from_hull(mesh_hull(obstacle.mesh, dims))


def bounding_radius(geometry: coal.CollisionGeometry) -> float:
    """Radius in m of a sphere centred on the shape's frame origin that contains the shape."""
    if isinstance(geometry, coal.Sphere):
        return float(geometry.radius)
    if isinstance(geometry, coal.Box):
        return float(np.linalg.norm(geometry.halfSide))
    if isinstance(geometry, (coal.Cylinder, coal.Capsule)):
        r, h = float(geometry.radius), float(geometry.halfLength)
        return h + r if isinstance(geometry, coal.Capsule) else float(np.hypot(r, h))
    if isinstance(geometry, coal.ConvexBase):
        points = np.asarray(geometry.points(), dtype=float).reshape(-1, 3)
        return float(np.max(np.linalg.norm(points, axis=1)))
    if isinstance(geometry, coal.BVHModelBase):
        points = np.asarray(geometry.vertices(), dtype=float).reshape(-1, 3)
        return float(np.max(np.linalg.norm(points, axis=1)))
    geometry.computeLocalAABB()
    return float(np.linalg.norm(geometry.aabb_center) + geometry.aabb_radius)
