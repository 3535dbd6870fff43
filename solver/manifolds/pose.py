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

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from cstr.solver.geometry.rotations import make_pose
from cstr.solver.geometry.tolerances import MIXED_ROTATION_WEIGHT
from cstr.solver.manifolds.mixed import CoaxialBands, CylinderBandFamily, minimise_on_circle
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
        weight: metres per radian in the mixed projection's cost
            (:data:`~cstr.solver.geometry.tolerances.MIXED_ROTATION_WEIGHT`).
        anchors_at: optional ``(R (B, 3, 3), u0 (3,)) -> (B, 3)``, the nearest anchors of
            ``translation_at(R)`` for a batch of rotations at once (NaN: empty), e.g.
            :meth:`~cstr.solver.manifolds.mixed.CylinderBandFamily.project`; it makes the
            mixed projection over a one-parameter rotation manifold vectorised.
    """

    def __init__(
        self,
        rotation: RotationManifold,
        translation_at: Callable[[np.ndarray], TranslationManifold],
        anchor: np.ndarray,
        R_ref: np.ndarray,
        rotation_invariant: bool | None = None,
        translation: TranslationManifold | None = None,
        weight: float = MIXED_ROTATION_WEIGHT,
        anchors_at: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    ) -> None:
        self.rotation = rotation
        self.weight = weight
        self._anchors_at = anchors_at
        self._translation_at = translation_at
        if type(anchor) is np.ndarray and anchor.dtype == float and not anchor.flags.writeable:
            self.anchor = anchor  # read-only already (the exact solver's): shared, not copied
        else:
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
        """Closest poses on the manifold: (N, 4, 4) -> (N, 4, 4), or (R, t) -> (R, t).

        Separable (rotation-invariant) manifolds project rotation and anchor
        independently. Mixed ones search the rotation manifold for the member
        whose translation set comes closest (:meth:`_project_mixed`).
        """
        R, t, pair = as_pose(T)
        u = R @ self.anchor + t
        coaxial = None if self.rotation_invariant else self._coaxial()
        if self.rotation_invariant:
            R_new = self.rotation.project(R)
            u_new = self.translation.project(u)
        elif coaxial is not None:  # every pose at once (CoaxialBands)
            R_flat, u_flat, ok = coaxial.project(R.reshape(-1, 3, 3), u.reshape(-1, 3))
            if not ok.all():
                raise _empty()
            R_new, u_new = R_flat.reshape(R.shape), u_flat.reshape(u.shape)
        else:
            flat = [
                self._project_mixed(Ri, ui)
                for Ri, ui in zip(R.reshape(-1, 3, 3), u.reshape(-1, 3), strict=True)
            ]
            R_new = np.stack([f[0] for f in flat]).reshape(R.shape)
            u_new = np.stack([f[1] for f in flat]).reshape(u.shape)
        t_new = u_new - R_new @ self.anchor
        return (R_new, t_new) if pair else make_pose(R_new, t_new)

    def _coaxial(self) -> CoaxialBands | None:
        """The coaxial shortcut of the mixed projection, if ``anchors_at`` allows it.

        Applies when ``anchors_at`` is :meth:`CylinderBandFamily.project` and the
        rotation manifold turns about the bands' common axis
        (:meth:`CoaxialBands.detect`); built once per family and rotation manifold.
        """
        family = getattr(self._anchors_at, "__self__", None)
        if self.rotation.dof != 1 or not isinstance(family, CylinderBandFamily):
            return None
        return family.coaxial(self.rotation, self.weight)

    def _cost(self, R: np.ndarray, R0: np.ndarray, u0: np.ndarray) -> tuple[float, np.ndarray]:
        """Weighted distance from (R0, u0) to the best pose with rotation R, and its anchor."""
        from cstr.solver.errors import NoSolution
        from cstr.solver.geometry.rotations import rotation_angle

        try:
            u = self._translation_at(R).project(u0)
        except NoSolution:
            return math.inf, u0
        if not np.all(np.isfinite(u)):
            return math.inf, u0
        cost = self.weight * float(rotation_angle(R, R0)) + float(np.linalg.norm(u - u0))
        return cost, u

    def _project_mixed(self, R0: np.ndarray, u0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nearest pose on a mixed manifold: search over the rotation manifold's members.

        The cost ``weight * angle(R, R0) + dist(u0, M_u(R))`` is evaluated in closed
        form for each member rotation ``R``. One-parameter rotation manifolds are
        scanned on a grid of 72 angles and refined: by vectorised zoom rounds
        (:func:`~cstr.solver.manifolds.mixed.minimise_on_circle`) when ``anchors_at``
        is given, otherwise by bounded scalar minimisation;
        discrete ones are enumerated; larger ones use Nelder-Mead from the
        projected input and several perturbations (``R = project(exp(d) R*)``).
        """
        from scipy.optimize import minimize, minimize_scalar

        from cstr.solver.geometry.rotations import rotvec_to_matrix

        rot = self.rotation
        coaxial = self._coaxial()
        if coaxial is not None:
            R, u, ok = coaxial.project(R0[None], u0[None])
            if not ok[0]:
                raise _empty()
            return R[0], u[0]
        if rot.dof == 1 and self._anchors_at is not None:
            found = minimise_on_circle(
                lambda phi: rot.rotation_at(phi[:, None]),
                lambda R: self._anchors_at(R, u0),
                R0,
                u0,
                self.weight,
            )
            if found is None:
                raise _empty()
            return found
        if rot.dof == 0:
            cands = getattr(rot, "rotations", None)
            cands = rot.project(R0)[None] if cands is None else cands
            costs = [self._cost(Rc, R0, u0) for Rc in cands]
            k = int(np.argmin([c for c, _ in costs]))
            if not math.isfinite(costs[k][0]):
                raise _empty()
            return cands[k], costs[k][1]
        if rot.dof == 1:

            def f(phi: float) -> float:
                return self._cost(rot.rotation_at(np.array([phi])), R0, u0)[0]

            grid = np.linspace(-np.pi, np.pi, 73)
            vals = np.array([f(p) for p in grid])
            if not np.isfinite(vals).any():
                raise _empty()
            k = int(np.argmin(vals))
            lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
            res = minimize_scalar(f, bounds=(lo, hi), method="bounded", options={"xatol": 1e-10})
            phi = res.x if res.fun <= vals[k] else grid[k]
            R = rot.rotation_at(np.array([phi]))
            return R, self._cost(R, R0, u0)[1]
        R_star = rot.project(R0)

        def g(d: np.ndarray) -> float:
            return self._cost(rot.project(rotvec_to_matrix(d) @ R_star), R0, u0)[0]

        rng = np.random.default_rng(0)
        best_d, best_v = np.zeros(3), g(np.zeros(3))
        for start in [np.zeros(3)] + list(rng.normal(scale=0.5, size=(2, 3))):
            res = minimize(
                g,
                start,
                method="Nelder-Mead",
                options={"xatol": 1e-9, "fatol": 1e-12, "maxiter": 600},
            )
            if res.fun < best_v:
                best_d, best_v = res.x, res.fun
        if not math.isfinite(best_v):
            raise _empty()
        R = rot.project(rotvec_to_matrix(best_d) @ R_star)
        return R, self._cost(R, R0, u0)[1]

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


def _empty() -> Exception:
    from cstr.solver.errors import NoSolution

    return NoSolution("no member rotation leaves room for the translation constraints")
