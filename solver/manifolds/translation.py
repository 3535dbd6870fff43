"""Translation submanifolds of thesis Table 2.4, vectorised over batches of points.

Every manifold offers, for ``u`` of shape (N, 3) (or (3,)):

- ``project(u)``: the closest point of the manifold (Table 2.4, geomProject);
- ``distance(u)``: ``|u - project(u)|``, shape (N,);
- ``contains(u, tol)``: boolean mask, shape (N,);
- ``point_at(s)``: the parametric form, ``s`` of shape (N, dof);
- ``sample(n, rng, extent)``: ``n`` points on the manifold, unbounded
  directions drawn within ``[-extent, extent]`` of its reference point;
- ``mapped(M, offset)`` / ``shifted(v)``: the image under ``x -> M x + offset``;
- ``dof`` and ``info()`` (name, DoF, defining vectors for the result file).

Where the projection is not unique (a point on a circle's axis, the centre of
a sphere) a deterministic member is returned: the batch never fails on
degenerate input.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from functools import cached_property

import numpy as np

from cstr.solver.geometry.rotations import normalize, perpendicular_basis
from cstr.solver.geometry.tolerances import DEGENERATE_NORM
from cstr.solver.geometry.vec3 import LazyArray as _LazyArray
from cstr.solver.geometry.vec3 import Vec
from cstr.solver.solution import ManifoldInfo

__all__ = [
    "TranslationManifold",
    "R3",
    "Point",
    "Line",
    "Plane",
    "Circle",
    "Sphere",
    "Cylinder",
    "PointSet",
    "Union",
]


def _vec(v: np.ndarray) -> np.ndarray:
    out = np.array(v, dtype=float)
    out.setflags(write=False)
    return out


def _list(v: np.ndarray) -> list[float]:
    return v.tolist() if isinstance(v, np.ndarray) else [float(x) for x in v]


def _floats(v: np.ndarray | Vec) -> Vec:
    """A (3,) array or sequence as a float tuple."""
    x, y, z = v.tolist() if isinstance(v, np.ndarray) else v
    return (float(x), float(y), float(z))


def _unit(v: Vec) -> Vec:
    """``v / |v|``; the zero vector below ``DEGENERATE_NORM`` (as :func:`normalize`)."""
    n = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if n <= DEGENERATE_NORM:
        return (0.0, 0.0, 0.0)
    return (v[0] / n, v[1] / n, v[2] / n)


def _radial_unit(r: Vec, fallback: np.ndarray) -> Vec:
    """Unit vector along ``r``, or ``fallback`` (3,) where ``r`` is shorter than DEGENERATE_NORM."""
    n = math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
    if n > DEGENERATE_NORM:
        return (r[0] / n, r[1] / n, r[2] / n)
    return _floats(fallback)


def _dot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.sum(u * v, axis=-1)


_EYE = np.eye(3)
_EYE.setflags(write=False)
_EX = _EYE[0]  # the member returned for the centre of a sphere


class TranslationManifold(ABC):
    """A set of admissible positions of one point (thesis Section 2.4.4)."""

    name: str = ""
    dof: int = 0

    @abstractmethod
    def project(self, u: np.ndarray) -> np.ndarray:
        """Closest points of the manifold: (N, 3) -> (N, 3)."""

    @abstractmethod
    def point_at(self, s: np.ndarray) -> np.ndarray:
        """Parametric form: (N, dof) parameters -> (N, 3) points."""

    @abstractmethod
    def mapped(self, M: np.ndarray, offset: np.ndarray) -> TranslationManifold:
        """Image of the manifold under ``x -> M x + offset``, ``M`` (3, 3) orthogonal."""

    def shifted(self, v: np.ndarray) -> TranslationManifold:
        """The manifold translated by ``v`` (3,)."""
        return self.mapped(_EYE, np.asarray(v, dtype=float))

    @abstractmethod
    def params(self) -> dict[str, object]:
        """JSON-ready defining vectors for the result file."""

    @cached_property
    def basis(self) -> np.ndarray:
        """(2, 3) unit vectors perpendicular to the manifold's axis (``axis``), right-handed."""
        return _vec(np.stack(perpendicular_basis(self.axis)))

    @property
    def axis(self) -> np.ndarray:
        """The manifold's normal or axis direction (3,), for those that have one."""
        raise AttributeError(f"{self.name} has no axis")

    def tangent(self, u: np.ndarray) -> np.ndarray:
        """Unit free directions (k, 3) at the projection of ``u`` (3,) (thesis Table 2.3, N_t)."""
        return np.eye(3)[: self.dof]

    def _unit_radial(self, radial: np.ndarray) -> np.ndarray:
        """Unit vectors along ``radial`` (..., 3); a fixed perpendicular where it is zero."""
        nr = np.sqrt(np.sum(radial * radial, axis=-1, keepdims=True))
        ok = nr > DEGENERATE_NORM
        if ok.all():
            return radial / nr
        return np.where(ok, radial / np.where(ok, nr, 1.0), self.basis[0])

    def distance(self, u: np.ndarray) -> np.ndarray:
        """Distances to the manifold: (N, 3) -> (N,)."""
        u = np.asarray(u, dtype=float)
        return np.linalg.norm(u - self.project(u), axis=-1)

    def project_point(self, u: Vec) -> Vec:
        """Scalar twin of :meth:`project` for one point as a float tuple (no numpy overhead).

        The common manifolds write it out in floats; the default goes through
        :meth:`project`. Tested against the batched projection.
        """
        return _floats(self.project(np.array(u, dtype=float)))

    def distance_point(self, u: Vec) -> float:
        """Scalar twin of :meth:`distance` for one point given as a float tuple."""
        q = self.project_point(u)
        dx, dy, dz = u[0] - q[0], u[1] - q[1], u[2] - q[2]
        return math.sqrt(dx * dx + dy * dy + dz * dz)

    def contains(self, u: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        """Mask of points within ``tol`` of the manifold: (N, 3) -> (N,) bool."""
        return self.distance(u) <= tol

    def sample(self, n: int, rng: np.random.Generator, extent: float = 1.0) -> np.ndarray:
        """``n`` points on the manifold (parametric form with uniform parameters): -> (n, 3)."""
        return self.point_at(self._sample_params(n, rng, extent))

    def _sample_params(self, n: int, rng: np.random.Generator, extent: float) -> np.ndarray:
        return rng.uniform(-extent, extent, size=(n, self.dof))

    def info(self) -> ManifoldInfo:
        """Name, DoF and defining vectors as reported in the result file."""
        return ManifoldInfo(self.name, self.dof, self.params())

    def __repr__(self) -> str:
        inner = ", ".join(f"{k}={v}" for k, v in self.params().items())
        return f"{self.name}({inner})"


class R3(TranslationManifold):
    """All of R^3: the point is free (3 DoF)."""

    name = "R3"
    dof = 3

    origin = _LazyArray("_origin")

    def __init__(self, origin: np.ndarray | None = None) -> None:
        self._origin = (0.0, 0.0, 0.0) if origin is None else _floats(origin)

    def tangent(self, u: np.ndarray) -> np.ndarray:
        """Every direction."""
        return np.eye(3)

    def project(self, u: np.ndarray) -> np.ndarray:
        """Every point is already on R^3."""
        return np.array(u, dtype=float)

    def project_point(self, u: Vec) -> Vec:
        """The point itself."""
        return u

    def point_at(self, s: np.ndarray) -> np.ndarray:
        """``origin + s``."""
        return self.origin + np.asarray(s, dtype=float)

    def mapped(self, M: np.ndarray, offset: np.ndarray) -> R3:
        """R^3 again (its sampling origin moves)."""
        return R3(M @ self.origin + offset)

    def params(self) -> dict[str, object]:
        """No defining vectors."""
        return {}


class Point(TranslationManifold):
    """A single point ``p`` (0 DoF)."""

    name = "Point"
    dof = 0

    p = _LazyArray("_p")

    def __init__(self, p: np.ndarray) -> None:
        self._p = _floats(p)

    def tangent(self, u: np.ndarray) -> np.ndarray:
        """No direction."""
        return np.zeros((0, 3))

    def project(self, u: np.ndarray) -> np.ndarray:
        """``p`` for every input."""
        u = np.asarray(u, dtype=float)
        return np.broadcast_to(self.p, u.shape).copy()

    def project_point(self, u: Vec) -> Vec:
        """``p``."""
        return self._p

    def shifted(self, v: np.ndarray) -> Point:
        """The point moved by ``v``."""
        p, w = self._p, _floats(v)
        return Point((p[0] + w[0], p[1] + w[1], p[2] + w[2]))

    def point_at(self, s: np.ndarray) -> np.ndarray:
        """``p`` for every (empty) parameter row."""
        s = np.asarray(s, dtype=float)
        return np.broadcast_to(self.p, s.shape[:-1] + (3,)).copy()

    def mapped(self, M: np.ndarray, offset: np.ndarray) -> Point:
        """The image point."""
        return Point(M @ self.p + offset)

    def params(self) -> dict[str, object]:
        """The point."""
        return {"point": list(self._p)}


class Line(TranslationManifold):
    """The line ``q(s) = p + s a`` (1 DoF)."""

    name = "Line"
    dof = 1
    a = _LazyArray("_a")
    p = _LazyArray("_p")

    def __init__(self, p: np.ndarray, a: np.ndarray) -> None:
        a = _unit(_floats(a))
        p = _floats(p)
        s = p[0] * a[0] + p[1] * a[1] + p[2] * a[2]
        self._a = a
        self._p = (p[0] - s * a[0], p[1] - s * a[1], p[2] - s * a[2])  # closest to the origin

    def tangent(self, u: np.ndarray) -> np.ndarray:
        """The line's direction."""
        return self.a[None, :].copy()

    def project(self, u: np.ndarray) -> np.ndarray:
        """``p + ((u - p) . a) a`` (Table 2.4)."""
        u = np.asarray(u, dtype=float)
        return self.p + _dot(u - self.p, self.a)[..., None] * self.a

    def project_point(self, u: Vec) -> Vec:
        """``p + ((u - p) . a) a`` in floats."""
        p, a = self._p, self._a
        s = (u[0] - p[0]) * a[0] + (u[1] - p[1]) * a[1] + (u[2] - p[2]) * a[2]
        return (p[0] + s * a[0], p[1] + s * a[1], p[2] + s * a[2])

    def shifted(self, v: np.ndarray) -> Line:
        """The line moved by ``v``."""
        p, w = self._p, _floats(v)
        return Line((p[0] + w[0], p[1] + w[1], p[2] + w[2]), self._a)

    def point_at(self, s: np.ndarray) -> np.ndarray:
        """``p + s a``."""
        return self.p + np.asarray(s, dtype=float)[..., :1] * self.a

    def mapped(self, M: np.ndarray, offset: np.ndarray) -> Line:
        """The image line."""
        return Line(M @ self.p + offset, M @ self.a)

    def params(self) -> dict[str, object]:
        """Point and direction."""
        return {"point": list(self._p), "direction": list(self._a)}


class Plane(TranslationManifold):
    """The plane through ``p`` with unit normal ``n`` (2 DoF)."""

    name = "Plane"
    dof = 2
    n = _LazyArray("_n")
    p = _LazyArray("_p")

    def __init__(self, p: np.ndarray, n: np.ndarray) -> None:
        n = _unit(_floats(n))
        p = _floats(p)
        d = p[0] * n[0] + p[1] * n[1] + p[2] * n[2]
        self._n, self._d = n, d
        self._p = (d * n[0], d * n[1], d * n[2])  # the point closest to the origin

    @property
    def axis(self) -> np.ndarray:
        """The normal."""
        return self.n

    def tangent(self, u: np.ndarray) -> np.ndarray:
        """Two in-plane directions."""
        return np.array(self.basis)

    def project(self, u: np.ndarray) -> np.ndarray:
        """``u + ((p - u) . n) n`` (Table 2.4)."""
        u = np.asarray(u, dtype=float)
        return u + _dot(self.p - u, self.n)[..., None] * self.n

    def project_point(self, u: Vec) -> Vec:
        """``u + ((p - u) . n) n`` in floats."""
        n = self._n
        g = self._d - (u[0] * n[0] + u[1] * n[1] + u[2] * n[2])
        return (u[0] + g * n[0], u[1] + g * n[1], u[2] + g * n[2])

    def distance_point(self, u: Vec) -> float:
        """``|(u - p) . n|``."""
        n = self._n
        return abs(u[0] * n[0] + u[1] * n[1] + u[2] * n[2] - self._d)

    def shifted(self, v: np.ndarray) -> Plane:
        """The plane moved by ``v``."""
        n, w = self._n, _floats(v)
        d = self._d + w[0] * n[0] + w[1] * n[1] + w[2] * n[2]
        return Plane((d * n[0], d * n[1], d * n[2]), n)

    def point_at(self, s: np.ndarray) -> np.ndarray:
        """``p + s1 n_perp1 + s2 n_perp2``."""
        return self.p + np.asarray(s, dtype=float)[..., :2] @ self.basis

    def mapped(self, M: np.ndarray, offset: np.ndarray) -> Plane:
        """The image plane."""
        return Plane(M @ self.p + offset, M @ self.n)

    def params(self) -> dict[str, object]:
        """Point and normal."""
        return {"point": list(self._p), "normal": list(self._n)}


class Circle(TranslationManifold):
    """The circle of centre ``p``, unit normal ``n`` and radius ``r`` (1 DoF)."""

    name = "Circle"
    dof = 1
    p = _LazyArray("_p")
    n = _LazyArray("_n")

    def __init__(self, p: np.ndarray, n: np.ndarray, r: float) -> None:
        self._p, self._n = _floats(p), _unit(_floats(n))
        self.r = float(r)

    @property
    def axis(self) -> np.ndarray:
        """The normal."""
        return self.n

    def tangent(self, u: np.ndarray) -> np.ndarray:
        """The circle's tangent at the projection of ``u``."""
        q = self.project(np.asarray(u, dtype=float))
        return normalize(np.cross(self.n, q - self.p))[None, :]

    def project(self, u: np.ndarray) -> np.ndarray:
        """``p + r [proj_plane(u) - p]`` (Table 2.4); on the axis: a fixed member."""
        u = np.asarray(u, dtype=float)
        d = u - self.p
        radial = d - _dot(d, self.n)[..., None] * self.n
        radial = self._unit_radial(radial)
        return self.p + self.r * radial

    def project_point(self, u: Vec) -> Vec:
        """Scalar twin of :meth:`project`."""
        p, n, r = self._p, self._n, self.r
        d = (u[0] - p[0], u[1] - p[1], u[2] - p[2])
        s = d[0] * n[0] + d[1] * n[1] + d[2] * n[2]
        e = _radial_unit((d[0] - s * n[0], d[1] - s * n[1], d[2] - s * n[2]), self.basis[0])
        return (p[0] + r * e[0], p[1] + r * e[1], p[2] + r * e[2])

    def shifted(self, v: np.ndarray) -> Circle:
        """The circle moved by ``v``."""
        p, w = self._p, _floats(v)
        return Circle((p[0] + w[0], p[1] + w[1], p[2] + w[2]), self._n, self.r)

    def point_at(self, s: np.ndarray) -> np.ndarray:
        """``p + r (cos s n_perp1 + sin s n_perp2)``."""
        a = np.asarray(s, dtype=float)[..., 0]
        return self.p + self.r * (
            np.cos(a)[..., None] * self.basis[0] + np.sin(a)[..., None] * self.basis[1]
        )

    def _sample_params(self, n: int, rng: np.random.Generator, extent: float) -> np.ndarray:
        return rng.uniform(-np.pi, np.pi, size=(n, 1))

    def mapped(self, M: np.ndarray, offset: np.ndarray) -> Circle:
        """The image circle."""
        return Circle(M @ self.p + offset, M @ self.n, self.r)

    def params(self) -> dict[str, object]:
        """Centre, normal and radius."""
        return {"point": list(self._p), "normal": list(self._n), "radius": self.r}


class Sphere(TranslationManifold):
    """The sphere of centre ``p`` and radius ``r`` (2 DoF)."""

    name = "Sphere"
    dof = 2
    p = _LazyArray("_p")

    def __init__(self, p: np.ndarray, r: float) -> None:
        self._p = _floats(p)
        self.r = float(r)

    def project_point(self, u: Vec) -> Vec:
        """Scalar twin of :meth:`project`."""
        p, r = self._p, self.r
        e = _radial_unit((u[0] - p[0], u[1] - p[1], u[2] - p[2]), _EX)
        return (p[0] + r * e[0], p[1] + r * e[1], p[2] + r * e[2])

    def shifted(self, v: np.ndarray) -> Sphere:
        """The sphere moved by ``v``."""
        p, w = self._p, _floats(v)
        return Sphere((p[0] + w[0], p[1] + w[1], p[2] + w[2]), self.r)

    def tangent(self, u: np.ndarray) -> np.ndarray:
        """Two directions tangent to the sphere at the projection of ``u``."""
        q = self.project(np.asarray(u, dtype=float))
        return np.stack(perpendicular_basis(q - self.p))

    def project(self, u: np.ndarray) -> np.ndarray:
        """``p + r [u - p]`` (Table 2.4); at the centre: a fixed member."""
        u = np.asarray(u, dtype=float)
        d = u - self.p
        nd = np.linalg.norm(d, axis=-1, keepdims=True)
        d = np.where(nd > DEGENERATE_NORM, d / np.where(nd > 0, nd, 1.0), [1.0, 0.0, 0.0])
        return self.p + self.r * d

    def point_at(self, s: np.ndarray) -> np.ndarray:
        """``p + r (cos a sin b, sin a sin b, cos b)`` with ``s = (a, b)``."""
        s = np.asarray(s, dtype=float)
        a, b = s[..., 0], s[..., 1]
        d = np.stack([np.cos(a) * np.sin(b), np.sin(a) * np.sin(b), np.cos(b)], -1)
        return self.p + self.r * d

    def sample(self, n: int, rng: np.random.Generator, extent: float = 1.0) -> np.ndarray:
        """``n`` points uniform on the sphere's surface."""
        return self.p + self.r * normalize(rng.normal(size=(n, 3)))

    def mapped(self, M: np.ndarray, offset: np.ndarray) -> Sphere:
        """The image sphere."""
        return Sphere(M @ self.p + offset, self.r)

    def params(self) -> dict[str, object]:
        """Centre and radius."""
        return {"point": list(self._p), "radius": self.r}


class Cylinder(TranslationManifold):
    """The lateral surface of a cylinder (2 DoF): axis ``(p, a)``, radius ``r``.

    ``h`` (optional) bounds it to ``|(q - p) . a| <= h / 2``.
    """

    name = "Cylinder"
    dof = 2
    p = _LazyArray("_p")
    a = _LazyArray("_a")

    def __init__(self, p: np.ndarray, a: np.ndarray, r: float, h: float | None = None) -> None:
        self._p, self._a = _floats(p), _unit(_floats(a))
        self.r = float(r)
        self.h = None if h is None else float(h)

    @property
    def axis(self) -> np.ndarray:
        """The axis direction."""
        return self.a

    def tangent(self, u: np.ndarray) -> np.ndarray:
        """The axis and the circumferential direction at the projection of ``u``."""
        q = self.project(np.asarray(u, dtype=float))
        return np.stack([self.a, normalize(np.cross(self.a, q - self.p))])

    def project(self, u: np.ndarray) -> np.ndarray:
        """Axial part kept (clamped to the height), radial part scaled to ``r`` (Table 2.4)."""
        u = np.asarray(u, dtype=float)
        d = u - self.p
        s = _dot(d, self.a)
        radial = d - s[..., None] * self.a
        if self.h is not None:
            s = np.clip(s, -self.h / 2, self.h / 2)
        radial = self._unit_radial(radial)
        return self.p + s[..., None] * self.a + self.r * radial

    def project_point(self, u: Vec) -> Vec:
        """Scalar twin of :meth:`project`."""
        p, a, r = self._p, self._a, self.r
        d = (u[0] - p[0], u[1] - p[1], u[2] - p[2])
        s = d[0] * a[0] + d[1] * a[1] + d[2] * a[2]
        e = _radial_unit((d[0] - s * a[0], d[1] - s * a[1], d[2] - s * a[2]), self.basis[0])
        if self.h is not None:
            s = min(max(s, -self.h / 2), self.h / 2)
        return (
            p[0] + s * a[0] + r * e[0],
            p[1] + s * a[1] + r * e[1],
            p[2] + s * a[2] + r * e[2],
        )

    def shifted(self, v: np.ndarray) -> Cylinder:
        """The cylinder moved by ``v``."""
        p, w = self._p, _floats(v)
        return Cylinder((p[0] + w[0], p[1] + w[1], p[2] + w[2]), self._a, self.r, self.h)

    def point_at(self, s: np.ndarray) -> np.ndarray:
        """``p + s a + r (cos alpha a_perp1 + sin alpha a_perp2)`` with ``s = (s, alpha)``."""
        s = np.asarray(s, dtype=float)
        ax, al = s[..., 0], s[..., 1]
        return (
            self.p
            + ax[..., None] * self.a
            + self.r
            * (np.cos(al)[..., None] * self.basis[0] + np.sin(al)[..., None] * self.basis[1])
        )

    def _sample_params(self, n: int, rng: np.random.Generator, extent: float) -> np.ndarray:
        half = extent if self.h is None else self.h / 2
        return np.stack([rng.uniform(-half, half, size=n), rng.uniform(-np.pi, np.pi, size=n)], -1)

    def mapped(self, M: np.ndarray, offset: np.ndarray) -> Cylinder:
        """The image cylinder."""
        return Cylinder(M @ self.p + offset, M @ self.a, self.r, self.h)

    def params(self) -> dict[str, object]:
        """Axis point, direction, radius (and height)."""
        out: dict[str, object] = {
            "point": list(self._p),
            "direction": list(self._a),
            "radius": self.r,
        }
        if self.h is not None:
            out["height"] = self.h
        return out


class PointSet(TranslationManifold):
    """A finite set of points (0 DoF), e.g. a line crossing a sphere twice.

    The projection picks the closest member (thesis Section 2.4.5: of several
    candidate projections, the closest to the input is chosen).
    """

    name = "Points"
    dof = 0

    def __init__(self, points: np.ndarray) -> None:
        self.points = _vec(np.atleast_2d(points))

    def tangent(self, u: np.ndarray) -> np.ndarray:
        """No direction."""
        return np.zeros((0, 3))

    def project(self, u: np.ndarray) -> np.ndarray:
        """The member closest to each input."""
        u = np.asarray(u, dtype=float)
        d = np.linalg.norm(u[..., None, :] - self.points, axis=-1)
        return self.points[np.argmin(d, axis=-1)]

    def point_at(self, s: np.ndarray) -> np.ndarray:
        """The first member (the set has no continuous parameter)."""
        s = np.asarray(s, dtype=float)
        return np.broadcast_to(self.points[0], s.shape[:-1] + (3,)).copy()

    def sample(self, n: int, rng: np.random.Generator, extent: float = 1.0) -> np.ndarray:
        """Members drawn uniformly."""
        return self.points[rng.integers(len(self.points), size=n)]

    def mapped(self, M: np.ndarray, offset: np.ndarray) -> PointSet:
        """Every member mapped."""
        return PointSet(self.points @ M.T + offset)

    def params(self) -> dict[str, object]:
        """The members."""
        return {"points": [_list(p) for p in self.points]}


class Union(TranslationManifold):
    """A point on any one of several manifolds, e.g. the two planes a tangent line may touch.

    The projection takes the member whose projection is closest; the DoF is
    the largest member's.
    """

    name = "Union"

    def __init__(self, members: list[TranslationManifold]) -> None:
        self.members = list(members)
        self.dof = max(m.dof for m in self.members)

    def project(self, u: np.ndarray) -> np.ndarray:
        """The closest of the members' projections."""
        u = np.asarray(u, dtype=float)
        cands = np.stack([m.project(u) for m in self.members])  # (k, ..., 3)
        d = np.sum((cands - u) ** 2, axis=-1)
        k = np.argmin(d, axis=0)
        return np.take_along_axis(cands, k[None, ..., None], axis=0)[0]

    def point_at(self, s: np.ndarray) -> np.ndarray:
        """The first member's parametric form."""
        return self.members[0].point_at(s)

    def sample(self, n: int, rng: np.random.Generator, extent: float = 1.0) -> np.ndarray:
        """Points of randomly chosen members."""
        k = rng.integers(len(self.members), size=n)
        pts = np.stack([m.sample(n, rng, extent) for m in self.members])
        return pts[k, np.arange(n)]

    def tangent(self, u: np.ndarray) -> np.ndarray:
        """The free directions of the member nearest to ``u``."""
        u = np.asarray(u, dtype=float)
        d = [float(m.distance(u)) for m in self.members]
        return self.members[int(np.argmin(d))].tangent(u)

    def mapped(self, M: np.ndarray, offset: np.ndarray) -> Union:
        """Every member mapped."""
        return Union([m.mapped(M, offset) for m in self.members])

    def params(self) -> dict[str, object]:
        """The members, each as ``{manifold, dof, ...}``."""
        return {"members": [{"manifold": m.name, "dof": m.dof, **m.params()} for m in self.members]}
