"""Rotation submanifolds of thesis Table 2.5, vectorised over batches of rotations.

A rotation constraint relates a world direction ``w`` (a feature of the fixed
side) and a body direction ``b`` (of the moving object): ``angle(w, R b)``.
Every manifold offers, for ``R`` of shape (N, 3, 3) (or (3, 3)):

- ``project(R)``: the closest member in the geodesic metric (Table 2.5);
- ``distance(R)``: geodesic angle to ``project(R)``, shape (N,);
- ``contains(R, tol)``: boolean mask;
- ``rotation_at(phi)``: the parametric form, ``phi`` of shape (N, dof);
- ``sample(n, rng)``: ``n`` members;
- ``dof`` and ``info()``.

The projections left-multiply the input by the smallest rotation that moves
``R b`` onto the admissible set of directions, which is the geodesically
closest member: any rotation taking ``R b`` into that set turns it by at least
that angle.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from functools import cached_property

import numpy as np

from cstr.solver.geometry import vec3 as v3
from cstr.solver.geometry.rotations import (
    any_perpendicular,
    axis_angle_matrix,
    cross,
    minimal_rotation,
    random_rotations,
    rotation_angle,
    rotvec_to_matrix,
)
from cstr.solver.geometry.tolerances import DEGENERATE_NORM
from cstr.solver.solution import ManifoldInfo

__all__ = [
    "RotationManifold",
    "SO3",
    "OneParallel",
    "FixedRotation",
    "OneAngle",
    "OneAngleMinMax",
    "OneParallelArc",
]


def _mat(R: np.ndarray) -> np.ndarray:
    out = np.array(R, dtype=float)
    out.setflags(write=False)
    return out


def _list(v: np.ndarray) -> list:
    return np.asarray(v, dtype=float).tolist()


def _turn_to_angle(R: np.ndarray, w: np.ndarray, b: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Left-multiply ``R`` by the smallest turn bringing ``angle(w, R b)`` into ``[lo, hi]``.

    The turn is about ``w x R b`` (any axis normal to ``w`` when they are parallel):
    Table 2.5's ``R_AA(w_R, alpha_R - theta) R_i`` for OneAngle, rDiff for the band.
    One (3, 3) rotation takes the float path :func:`_turn_to_angle_one`.
    """
    if R.ndim == 2:
        return _turn_to_angle_one(R, v3.vec(w), v3.vec(b), lo, hi)
    a = R @ b
    k = cross(w, a)
    s = np.linalg.norm(k, axis=-1)
    alpha = np.arctan2(s, a @ w)
    k = np.where(
        (s > DEGENERATE_NORM)[..., None],
        k / np.where(s > 0, s, 1.0)[..., None],
        any_perpendicular(np.broadcast_to(w, a.shape)),
    )
    return axis_angle_matrix(k, np.clip(alpha, lo, hi) - alpha) @ R


def _turn_to_angle_one(R: np.ndarray, w: v3.Vec, b: v3.Vec, lo: float, hi: float) -> np.ndarray:
    """Scalar twin of :func:`_turn_to_angle` for one rotation (floats, one array at the end)."""
    R_list = R.tolist()
    a = v3.matvec(R_list, b)
    k = v3.cross(w, a)
    s = v3.norm(k)
    alpha = math.atan2(s, v3.dot(a, w))
    k = v3.scale(1.0 / s, k) if s > DEGENERATE_NORM else v3.any_perpendicular(w)
    turn = min(max(alpha, lo), hi) - alpha
    if turn == 0.0:
        return np.array(R_list)
    return np.array(v3.matmul(v3.axis_angle(k, turn), R_list))


class RotationManifold(ABC):
    """A set of admissible orientations of one object (thesis Section 2.4.5)."""

    name: str = ""
    dof: int = 0

    @abstractmethod
    def project(self, R: np.ndarray) -> np.ndarray:
        """Closest members: (N, 3, 3) -> (N, 3, 3)."""

    @abstractmethod
    def rotation_at(self, phi: np.ndarray) -> np.ndarray:
        """Parametric form: (N, dof) angles (rad) -> (N, 3, 3)."""

    @abstractmethod
    def params(self) -> dict[str, object]:
        """JSON-ready defining vectors for the result file."""

    def tangent(self, R: np.ndarray) -> np.ndarray:
        """Unit axes (k, 3), world frame, of the free rotations at ``R`` (Table 2.3, N_R)."""
        return np.eye(3)[: self.dof]

    def distance(self, R: np.ndarray) -> np.ndarray:
        """Geodesic angles (rad) to the manifold: (N, 3, 3) -> (N,)."""
        return rotation_angle(R, self.project(R))

    def contains(self, R: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        """Mask of rotations within ``tol`` rad of the manifold."""
        return self.distance(R) <= tol

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` members (uniform parameters of the parametric form): -> (n, 3, 3)."""
        return self.rotation_at(rng.uniform(-np.pi, np.pi, size=(n, self.dof)))

    def info(self) -> ManifoldInfo:
        """Name, DoF and defining vectors as reported in the result file."""
        return ManifoldInfo(self.name, self.dof, self.params())

    def __repr__(self) -> str:
        return f"{self.name}({self.params()})"


class SO3(RotationManifold):
    """Every rotation (3 DoF)."""

    name = "SO3"
    dof = 3

    def tangent(self, R: np.ndarray) -> np.ndarray:
        """Every axis."""
        return np.eye(3)

    def project(self, R: np.ndarray) -> np.ndarray:
        """Every rotation is already a member."""
        return np.array(R, dtype=float)

    def rotation_at(self, phi: np.ndarray) -> np.ndarray:
        """Rotation vectors ``phi`` (N, 3) as matrices."""
        return rotvec_to_matrix(np.asarray(phi, dtype=float))

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` rotations uniform over SO(3)."""
        return random_rotations(n, rng)

    def params(self) -> dict[str, object]:
        """No defining vectors."""
        return {}


class OneParallel(RotationManifold):
    """Rotations with ``R b = w`` (1 DoF, about ``w``; Table 2.5 OneParallel)."""

    name = "OneParallel"
    dof = 1
    w = v3.LazyArray("_w")
    b = v3.LazyArray("_b")

    def __init__(self, w: np.ndarray, b: np.ndarray) -> None:
        self._w = v3.normalized(v3.vec(w))
        self._b = v3.normalized(v3.vec(b))

    @cached_property
    def _base(self) -> np.ndarray:
        return _mat(minimal_rotation(self.b, self.w))

    def tangent(self, R: np.ndarray) -> np.ndarray:
        """The fixed axis ``w``."""
        return np.array(self.w)[None, :]

    def project(self, R: np.ndarray) -> np.ndarray:
        """``R_AA(w_R, alpha_R) R``: turn ``R b`` onto ``w`` by the smallest rotation."""
        R = np.asarray(R, dtype=float)
        if R.ndim == 2:  # one rotation: floats
            R_list = R.tolist()
            a = v3.matvec(R_list, self._b)
            return np.array(v3.matmul(v3.minimal_rotation(a, self._w), R_list))
        return minimal_rotation(R @ self.b, self.w) @ R

    def rotation_at(self, phi: np.ndarray) -> np.ndarray:
        """``R_AA(w, phi) R_0`` with ``R_0`` the smallest rotation taking ``b`` to ``w``."""
        phi = np.asarray(phi, dtype=float)[..., 0]
        return axis_angle_matrix(np.broadcast_to(self.w, phi.shape + (3,)), phi) @ self._base

    def params(self) -> dict[str, object]:
        """The free axis (world frame)."""
        return {"axes": [list(self._w)]}


class FixedRotation(RotationManifold):
    """A single rotation (0 DoF); built from two parallel pairs it is TwoParallel (Table 2.5)."""

    dof = 0

    def __init__(self, R: np.ndarray, name: str = "TwoParallel") -> None:
        self.R = _mat(R)
        self.name = name
        self.rows: list[list[float]] = self.R.tolist()  # the member as nested lists (3 x 3)

    @classmethod
    def of_rows(cls, rows: list[list[float]], name: str = "TwoParallel") -> FixedRotation:
        """The rotation given as nested lists of floats (3 x 3), kept as they are."""
        out = cls.__new__(cls)
        out.R = R = np.array(rows)
        R.setflags(write=False)
        out.name, out.rows = name, rows
        return out

    def tangent(self, R: np.ndarray) -> np.ndarray:
        """No axis."""
        return np.zeros((0, 3))

    def project(self, R: np.ndarray) -> np.ndarray:
        """The member itself for every input."""
        R = np.asarray(R, dtype=float)
        if R.ndim == 2:
            return np.array(self.R)
        return np.broadcast_to(self.R, R.shape).copy()

    def rotation_at(self, phi: np.ndarray) -> np.ndarray:
        """The member for every (empty) parameter row."""
        phi = np.asarray(phi, dtype=float)
        return np.broadcast_to(self.R, phi.shape[:-1] + (3, 3)).copy()

    def params(self) -> dict[str, object]:
        """The rotation matrix."""
        return {"rotation": [row[:] for row in self.rows]}


class OneAngle(RotationManifold):
    """Rotations with ``angle(w, R b) = theta`` (2 DoF; Table 2.5 OneAngle).

    ``theta = 0`` is OneParallel and is not built here; ``theta = pi/2`` keeps
    ``R b`` in the plane normal to ``w`` (a line parallel to a plane).
    """

    name = "OneAngle"
    dof = 2
    w = v3.LazyArray("_w")
    b = v3.LazyArray("_b")

    def __init__(self, w: np.ndarray, b: np.ndarray, theta: float) -> None:
        self._w = v3.normalized(v3.vec(w))
        self._b = v3.normalized(v3.vec(b))
        self.theta = float(theta)

    @cached_property
    def _base(self) -> np.ndarray:
        k0 = any_perpendicular(self.w)
        cone = axis_angle_matrix(k0, self.theta) @ self.w  # one direction on the cone
        return _mat(minimal_rotation(self.b, cone))

    def tangent(self, R: np.ndarray) -> np.ndarray:
        """Turning about ``w`` or about ``R b`` keeps the angle."""
        Rb = self.project(np.asarray(R, dtype=float)) @ self.b
        return np.stack([self.w, Rb])

    def project(self, R: np.ndarray) -> np.ndarray:
        """Turn ``R b`` in the plane of ``(w, R b)`` until its angle to ``w`` is ``theta``."""
        R = np.asarray(R, dtype=float)
        if R.ndim == 2:
            return _turn_to_angle_one(R, self._w, self._b, self.theta, self.theta)
        return _turn_to_angle(R, self.w, self.b, self.theta, self.theta)

    def rotation_at(self, phi: np.ndarray) -> np.ndarray:
        """``R_AA(w, phi1) R_c R_AA(b, phi2)`` with ``R_c b`` on the cone of half-angle theta."""
        phi = np.asarray(phi, dtype=float)
        shape = phi.shape[:-1] + (3,)
        Rw = axis_angle_matrix(np.broadcast_to(self.w, shape), phi[..., 0])
        Rb = axis_angle_matrix(np.broadcast_to(self.b, shape), phi[..., 1])
        return Rw @ self._base @ Rb

    def params(self) -> dict[str, object]:
        """Fixed axis, body axis and the angle between them."""
        return {"axis": list(self._w), "bodyAxis": list(self._b), "angle": self.theta}


class OneAngleMinMax(RotationManifold):
    """Rotations with ``theta_min <= angle(w, R b) <= theta_max`` (Table 2.5 OneAngleMinMax).

    A region of SO(3), so 3 DoF by the result contract (a bounded manifold
    counts its dimension). Projection: inside, unchanged; outside, the
    OneAngle projection onto the nearer bound, ``rDiff`` of Table 2.5.
    """

    name = "OneAngleMinMax"
    dof = 3
    w = v3.LazyArray("_w")
    b = v3.LazyArray("_b")

    def __init__(self, w: np.ndarray, b: np.ndarray, theta_min: float, theta_max: float) -> None:
        self._w = v3.normalized(v3.vec(w))
        self._b = v3.normalized(v3.vec(b))
        self.theta_min, self.theta_max = float(theta_min), float(theta_max)

    def tangent(self, R: np.ndarray) -> np.ndarray:
        """Every axis (a region of SO(3))."""
        return np.eye(3)

    def project(self, R: np.ndarray) -> np.ndarray:
        """Turn ``R b`` towards or away from ``w`` just enough to enter the band."""
        R = np.asarray(R, dtype=float)
        if R.ndim == 2:
            return _turn_to_angle_one(R, self._w, self._b, self.theta_min, self.theta_max)
        return _turn_to_angle(R, self.w, self.b, self.theta_min, self.theta_max)

    def rotation_at(self, phi: np.ndarray) -> np.ndarray:
        """``(phi1, band fraction in [0, 1], phi2)`` -> a member rotation."""
        phi = np.asarray(phi, dtype=float)
        frac = np.clip(phi[..., 1], 0.0, 1.0)
        theta = self.theta_min + frac * (self.theta_max - self.theta_min)
        shape = phi.shape[:-1] + (3,)
        k0 = np.broadcast_to(any_perpendicular(self.w), shape)
        cone = np.einsum("...ij,j->...i", axis_angle_matrix(k0, theta), self.w)
        base = minimal_rotation(np.broadcast_to(self.b, shape), cone)
        Rw = axis_angle_matrix(np.broadcast_to(self.w, shape), phi[..., 0])
        Rb = axis_angle_matrix(np.broadcast_to(self.b, shape), phi[..., 2])
        return Rw @ base @ Rb

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` members (uniform parameters)."""
        phi = np.stack(
            [rng.uniform(-np.pi, np.pi, n), rng.uniform(0, 1, n), rng.uniform(-np.pi, np.pi, n)],
            -1,
        )
        return self.rotation_at(phi)

    def params(self) -> dict[str, object]:
        """Fixed axis, body axis and the band of angles."""
        return {
            "axis": list(self._w),
            "bodyAxis": list(self._b),
            "angleMin": self.theta_min,
            "angleMax": self.theta_max,
        }


class OneParallelArc(RotationManifold):
    """Part of a OneParallel: ``R_AA(w, phi) R_0`` for ``phi`` in a union of intervals (1 DoF).

    Arises when an angle band ``lo <= angle(w2, R b2) <= hi`` cuts a OneParallel
    (Table 3.2 extended to rotations). The geodesic distance from a rotation to
    ``R_AA(w, phi) R_0`` is a sinusoid in ``phi`` with a single peak, so the
    closest member has the admissible ``phi`` nearest the unconstrained optimum.
    """

    name = "OneParallelArc"
    dof = 1

    def __init__(self, base: OneParallel, intervals: list[tuple[float, float]]) -> None:
        self.base = base
        self.intervals = [(float(a), float(b)) for a, b in intervals]  # within [-pi, pi]

    def _phi_of(self, R: np.ndarray) -> np.ndarray:
        """The OneParallel parameter of the projection of ``R`` onto the full circle."""
        P = self.base.project(R)
        R0 = self.base.rotation_at(np.zeros(1))
        Q = P @ np.swapaxes(R0, -1, -2)  # rotation about w
        w = self.base.w
        s = (
            np.einsum(
                "i,...i->...",
                w,
                np.stack(
                    [
                        Q[..., 2, 1] - Q[..., 1, 2],
                        Q[..., 0, 2] - Q[..., 2, 0],
                        Q[..., 1, 0] - Q[..., 0, 1],
                    ],
                    -1,
                ),
            )
            / 2
        )
        c = (np.trace(Q, axis1=-2, axis2=-1) - 1) / 2
        return np.arctan2(s, c)

    def _clamp(self, phi: np.ndarray) -> np.ndarray:
        best = np.full(phi.shape, np.inf)
        out = phi.copy()
        for a, b in self.intervals:
            inside = (phi >= a) & (phi <= b)
            for cand in (a, b):
                d = np.abs(np.angle(np.exp(1j * (phi - cand))))
                d = np.where(inside, 0.0, d)
                take = d < best
                out = np.where(take, np.where(inside, phi, cand), out)
                best = np.minimum(best, d)
        return out

    def tangent(self, R: np.ndarray) -> np.ndarray:
        """The fixed axis."""
        return np.array(self.base.w)[None, :]

    def project(self, R: np.ndarray) -> np.ndarray:
        """Project onto the circle, then move the parameter to the nearest admissible one."""
        phi = self._clamp(self._phi_of(np.asarray(R, dtype=float)))
        return self.base.rotation_at(phi[..., None])

    def rotation_at(self, phi: np.ndarray) -> np.ndarray:
        """Parameters are clamped into the admissible intervals."""
        phi = np.asarray(phi, dtype=float)[..., 0]
        return self.base.rotation_at(self._clamp(np.angle(np.exp(1j * phi)))[..., None])

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` members uniform over the admissible arcs."""
        lengths = np.array([b - a for a, b in self.intervals])
        k = rng.choice(len(lengths), size=n, p=lengths / lengths.sum())
        lo = np.array([a for a, _ in self.intervals])[k]
        phi = lo + rng.uniform(0, 1, n) * lengths[k]
        return self.base.rotation_at(phi[:, None])

    def params(self) -> dict[str, object]:
        """The free axis, the admissible intervals of phi and the rotation at phi = 0."""
        return {
            "axes": [_list(self.base.w)],
            "intervals": [list(i) for i in self.intervals],
            "rotationAtZero": _list(self.base.rotation_at(np.zeros(1))),
        }
