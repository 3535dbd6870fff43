"""Pose manifolds: the public nullspace API for the planner, controller and tracker.

A :class:`PoseManifold` is the nullspace of one object's constraints as the
exact solver builds it (``cstr.solver.exact.object_manifold(...).manifold``).
Every method takes a batch of poses, either ``(N, 4, 4)`` homogeneous
matrices or a pair ``(R (N, 3, 3), t (N, 3))``, and single poses too:

- ``project(T)``: the nearest poses on the manifold (same form as the input);
- ``distance(T, weight)``: pose distance to the projection (rad x weight + m);
- ``contains(T, tol)``: mask of poses on the manifold;
- ``sample(n, rng, extent)``: ``n`` poses on it, ``(n, 4, 4)``;
- ``dof``: its dimension (a bounded manifold counts its dimension);
- ``nullspace_directions(T)``: the free rotation axes and translation
  directions at a pose (thesis Table 2.3, N_R and N_t), world frame.

A pose ``T = (R, t)`` of a moving object is on the manifold when ``R`` is on
the rotation manifold and the anchor point ``u = R r + t`` (``r`` fixed in the
body frame) is on the translation manifold ``M_u``. ``M_u`` may depend on
``R``; :class:`PoseManifold` keeps the function that builds it and caches the
result when it does not (the common case, tested at construction).

Projection (thesis Algorithm 1, "project on R, t manifolds"): ``R* =
project_R(R)``, ``u* = project_u(R r + t)``, ``t* = u* - R* r``. This
minimises ``w * angle(R*, R) + |u* - u|`` for any weight ``w`` whenever
``M_u`` does not depend on the rotation, since both terms are then minimised
independently (:func:`cstr.solver.geometry.rotations.pose_distance` with
``anchor=r``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from cstr.solver.geometry.rotations import make_pose
from cstr.solver.manifolds.rotation import RotationManifold
from cstr.solver.manifolds.translation import TranslationManifold

__all__ = ["PoseManifold", "NullspaceDirections", "as_pose"]


class NullspaceDirections(NamedTuple):
    """Free directions at a pose (Table 2.3): unit rows, world frame.

    ``rotation`` (k, 3): axes of the free rotations (about the anchor);
    ``translation`` (m, 3): directions the anchor may move along.
    """

    rotation: np.ndarray
    translation: np.ndarray


def as_pose(T: np.ndarray | tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray, bool]:
    """``(R (..., 3, 3), t (..., 3), given_as_pair)`` from a pose batch or an (R, t) pair."""
    if isinstance(T, tuple):
        R, t = T
        return np.asarray(R, dtype=float), np.asarray(t, dtype=float), True
    T = np.asarray(T, dtype=float)
    return T[..., :3, :3], T[..., :3, 3], False


class PoseManifold:
    """Rotation manifold x anchor-translation manifold, vectorised over (N, 4, 4) poses.

    Args:
        rotation: the rotation manifold.
        translation_at: ``R (3, 3) -> TranslationManifold`` of the anchor point.
        anchor: (3,) the anchor point ``r`` in the body frame.
        R_ref: (3, 3) a member rotation at which ``translation_at`` is built for reporting.
        rotation_invariant: whether ``translation_at`` gives the same manifold for
            every member rotation; None tests it numerically.
        translation: the manifold ``translation_at(R_ref)`` if already built.
    """

    def __init__(
        self,
        rotation: RotationManifold,
        translation_at: Callable[[np.ndarray], TranslationManifold],
        anchor: np.ndarray,
        R_ref: np.ndarray,
        rotation_invariant: bool | None = None,
        translation: TranslationManifold | None = None,
    ) -> None:
        self.rotation = rotation
        self._translation_at = translation_at
        self.anchor = np.array(anchor, dtype=float)
        self.anchor.setflags(write=False)
        self.translation = translation_at(R_ref) if translation is None else translation
        if rotation_invariant is None:
            rotation_invariant = self.check_invariant()
        self.rotation_invariant = rotation_invariant or rotation.dof == 0

    def check_invariant(self, samples: int = 4, seed: int = 12345) -> bool:
        """Test numerically that the anchor's manifold is the same for member rotations."""
        if self.rotation.dof == 0:
            return True
        rng = np.random.default_rng(seed)
        for R in self.rotation.sample(samples, rng):
            other = self._translation_at(R)
            if type(other) is not type(self.translation):
                return False
            pts = self.translation.sample(6, rng, extent=1.0)
            if not other.contains(pts, 1e-9).all():
                return False
        return True

    @property
    def dof(self) -> int:
        """Free DoF of the pose: rotation DoF plus translation DoF."""
        return self.rotation.dof + self.translation.dof

    def translation_at(self, R: np.ndarray) -> TranslationManifold:
        """The anchor's translation manifold for rotation ``R`` (3, 3)."""
        return self.translation if self.rotation_invariant else self._translation_at(R)

    def project(self, T):
        """Closest poses on the manifold: (N, 4, 4) -> (N, 4, 4), or (R, t) -> (R, t)."""
        R, t, pair = as_pose(T)
        R_new = self.rotation.project(R)
        u = R @ self.anchor + t
        if self.rotation_invariant:
            u_new = self.translation.project(u)
        else:
            flat_R = R_new.reshape(-1, 3, 3)
            flat_u = u.reshape(-1, 3)
            u_new = np.stack(
                [
                    self._translation_at(Ri).project(ui)
                    for Ri, ui in zip(flat_R, flat_u, strict=True)
                ]
            ).reshape(u.shape)
        t_new = u_new - R_new @ self.anchor
        return (R_new, t_new) if pair else make_pose(R_new, t_new)

    def distance(self, T: np.ndarray, weight: float = 1.0) -> np.ndarray:
        """Pose distance (anchor metric, ``weight`` m/rad) to the projection: (N, 4, 4) -> (N,)."""
        from cstr.solver.geometry.rotations import pose_distance

        R, t, _ = as_pose(T)
        T = make_pose(R, t)
        return pose_distance(self.project(T), T, weight, self.anchor)

    def sample(self, n: int, rng: np.random.Generator, extent: float = 1.0) -> np.ndarray:
        """``n`` poses on the manifold: -> (n, 4, 4)."""
        R = self.rotation.sample(n, rng)
        if self.rotation_invariant:
            u = self.translation.sample(n, rng, extent)
        else:
            u = np.stack([self._translation_at(Ri).sample(1, rng, extent)[0] for Ri in R])
        return make_pose(R, u - R @ self.anchor)

    def contains(self, T: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        """Mask of poses whose rotation and anchor are within ``tol`` of the manifold."""
        R, t, _ = as_pose(T)
        ok_r = self.rotation.contains(R, tol)
        u = R @ self.anchor + t
        if self.rotation_invariant:
            ok_t = self.translation.contains(u, tol)
        else:
            ok_t = np.array(
                [
                    self._translation_at(Ri).contains(ui, tol)
                    for Ri, ui in zip(R.reshape(-1, 3, 3), u.reshape(-1, 3), strict=True)
                ]
            ).reshape(ok_r.shape)
        return ok_r & ok_t

    def nullspace_directions(self, T) -> NullspaceDirections:
        """Free rotation axes and anchor translation directions at pose ``T`` (one pose)."""
        R, t, _ = as_pose(T)
        R_on = self.rotation.project(R)
        u = R @ self.anchor + t
        return NullspaceDirections(
            self.rotation.tangent(R_on), self.translation_at(R_on).tangent(u)
        )
