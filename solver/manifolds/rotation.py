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

from abc import ABC, abstractmethod
from functools import cached_property

import numpy as np

from cstr.solver.geometry.rotations import (
    any_perpendicular,
    axis_angle_matrix,
    cross,
    minimal_rotation,
    normalize,
    random_rotations,
    rotation_angle,
    rotvec_to_matrix,
)
from cstr.solver.geometry.tolerances import DEGENERATE_NORM
from cstr.solver.solution import ManifoldInfo

__all__ = ["RotationManifold", "SO3", "OneParallel", "FixedRotation", "OneAngle"]


def _mat(R: np.ndarray) -> np.ndarray:
    out = np.array(R, dtype=float)
    out.setflags(write=False)
    return out


def _list(v: np.ndarray) -> list:
    return np.asarray(v, dtype=float).tolist()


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

    def __init__(self, w: np.ndarray, b: np.ndarray) -> None:
        self.w = _mat(normalize(w))
        self.b = _mat(normalize(b))

    @cached_property
    def _base(self) -> np.ndarray:
        return _mat(minimal_rotation(self.b, self.w))

    def project(self, R: np.ndarray) -> np.ndarray:
        """``R_AA(w_R, alpha_R) R``: turn ``R b`` onto ``w`` by the smallest rotation."""
        R = np.asarray(R, dtype=float)
        return minimal_rotation(R @ self.b, self.w) @ R

    def rotation_at(self, phi: np.ndarray) -> np.ndarray:
        """``R_AA(w, phi) R_0`` with ``R_0`` the smallest rotation taking ``b`` to ``w``."""
        phi = np.asarray(phi, dtype=float)[..., 0]
        return axis_angle_matrix(np.broadcast_to(self.w, phi.shape + (3,)), phi) @ self._base

    def params(self) -> dict[str, object]:
        """The free axis (world frame)."""
        return {"axes": [_list(self.w)]}


class FixedRotation(RotationManifold):
    """A single rotation (0 DoF); built from two parallel pairs it is TwoParallel (Table 2.5)."""

    dof = 0

    def __init__(self, R: np.ndarray, name: str = "TwoParallel") -> None:
        self.R = _mat(R)
        self.name = name

    def project(self, R: np.ndarray) -> np.ndarray:
        """The member itself for every input."""
        R = np.asarray(R, dtype=float)
        return np.broadcast_to(self.R, R.shape).copy()

    def rotation_at(self, phi: np.ndarray) -> np.ndarray:
        """The member for every (empty) parameter row."""
        phi = np.asarray(phi, dtype=float)
        return np.broadcast_to(self.R, phi.shape[:-1] + (3, 3)).copy()

    def params(self) -> dict[str, object]:
        """The rotation matrix."""
        return {"rotation": _list(self.R)}


class OneAngle(RotationManifold):
    """Rotations with ``angle(w, R b) = theta`` (2 DoF; Table 2.5 OneAngle).

    ``theta = 0`` is OneParallel and is not built here; ``theta = pi/2`` keeps
    ``R b`` in the plane normal to ``w`` (a line parallel to a plane).
    """

    name = "OneAngle"
    dof = 2

    def __init__(self, w: np.ndarray, b: np.ndarray, theta: float) -> None:
        self.w = _mat(normalize(w))
        self.b = _mat(normalize(b))
        self.theta = float(theta)

    @cached_property
    def _base(self) -> np.ndarray:
        k0 = any_perpendicular(self.w)
        cone = axis_angle_matrix(k0, self.theta) @ self.w  # one direction on the cone
        return _mat(minimal_rotation(self.b, cone))

    def project(self, R: np.ndarray) -> np.ndarray:
        """Turn ``R b`` in the plane of ``(w, R b)`` until its angle to ``w`` is ``theta``."""
        R = np.asarray(R, dtype=float)
        a = R @ self.b
        k = cross(self.w, a)
        s = np.linalg.norm(k, axis=-1)
        alpha = np.arctan2(s, a @ self.w)
        k = np.where(
            (s > DEGENERATE_NORM)[..., None],
            k / np.where(s > 0, s, 1.0)[..., None],
            any_perpendicular(np.broadcast_to(self.w, a.shape)),
        )
        return axis_angle_matrix(k, self.theta - alpha) @ R

    def rotation_at(self, phi: np.ndarray) -> np.ndarray:
        """``R_AA(w, phi1) R_c R_AA(b, phi2)`` with ``R_c b`` on the cone of half-angle theta."""
        phi = np.asarray(phi, dtype=float)
        shape = phi.shape[:-1] + (3,)
        Rw = axis_angle_matrix(np.broadcast_to(self.w, shape), phi[..., 0])
        Rb = axis_angle_matrix(np.broadcast_to(self.b, shape), phi[..., 1])
        return Rw @ self._base @ Rb

    def params(self) -> dict[str, object]:
        """Fixed axis, body axis and the angle between them."""
        return {"axis": _list(self.w), "bodyAxis": _list(self.b), "angle": self.theta}
