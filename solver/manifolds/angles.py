"""Rotation sets of several angle constraints with independent axes (thesis Table 2.5).

``AngleSet`` holds parts ``lo_i <= angle(w_i, R b_i) <= hi_i`` (``lo == hi``
for an equality) whose axes are independent, so no closed form applies:

- two equalities: ``TwoAngle``, 1 DoF, up to two branches;
- three equalities: ``ThreeAngle``, 0 DoF, up to eight solutions;
- with bands: ``TwoAngleMinMax`` / ``ThreeAngleMinMax`` (3 DoF regions, or
  1 DoF when two of the parts are equalities).

Projection minimises the geodesic angle to the input, ``|delta|`` with
``R = exp(delta) R_in``, subject to the parts (SLSQP with analytic
gradients, written in ``cos`` of the angles), from several starts (the
input and the input turned by pi about each world axis and about each
``w_i``), keeping the closest feasible result: Table 2.5's "several
solutions, pick the closest". Inputs already inside are returned unchanged.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from cstr.solver.geometry.rotations import (
    axis_angle_matrix,
    normalize,
    random_rotations,
    rotation_angle,
    rotvec_to_matrix,
    skew,
)
from cstr.solver.manifolds.rotation import RotationManifold

__all__ = ["AngleSet"]

_FEASIBLE = 1e-9  # rad: a part holds when its angle is this close to its bounds


def _left_jacobian(delta: np.ndarray) -> np.ndarray:
    """J_l(delta): d exp(delta) = [J_l(delta) d delta]_x exp(delta)."""
    th = float(np.linalg.norm(delta))
    K = skew(delta)
    if th < 1e-8:
        return np.eye(3) + 0.5 * K
    return np.eye(3) + (1 - math.cos(th)) / th**2 * K + (th - math.sin(th)) / th**3 * (K @ K)


class AngleSet(RotationManifold):
    """Rotations satisfying several angle parts with independent axes (Table 2.5).

    Args:
        parts: ``(w, b, lo, hi)`` with unit world ``w`` and body ``b``, radians.
    """

    def __init__(self, parts: Sequence[tuple[np.ndarray, np.ndarray, float, float]]) -> None:
        self.w = np.array([normalize(np.asarray(p[0], float)) for p in parts])
        self.b = np.array([normalize(np.asarray(p[1], float)) for p in parts])
        self.lo = np.array([float(p[2]) for p in parts])
        self.hi = np.array([float(p[3]) for p in parts])
        self.equal = self.hi - self.lo <= 1e-12
        n_eq = int(self.equal.sum())
        n = len(parts)
        self.dof = max(3 - n_eq, 0)
        prefix = {2: "TwoAngle", 3: "ThreeAngle"}.get(n, f"{n}Angle")
        self.name = prefix if n_eq == n else prefix + "MinMax"

    def _angles(self, R: np.ndarray) -> np.ndarray:
        Rb = np.einsum("...ij,kj->...ki", R, self.b)  # (..., k, 3)
        c = np.einsum("...ki,ki->...k", Rb, self.w)
        s = np.linalg.norm(np.cross(self.w, Rb), axis=-1)
        return np.arctan2(s, c)

    def _violation(self, R: np.ndarray) -> np.ndarray:
        a = self._angles(R)
        return np.maximum(np.maximum(self.lo - a, a - self.hi), 0.0).max(axis=-1)

    def _project_one(self, R_in: np.ndarray) -> np.ndarray:
        if self._violation(R_in) <= _FEASIBLE:
            return R_in.copy()
        best, best_d = None, np.inf
        starts = (
            [np.eye(3)]
            + [axis_angle_matrix(a, np.pi) for a in np.eye(3)]
            + [axis_angle_matrix(w, np.pi) for w in self.w]
            + list(random_rotations(4, np.random.default_rng(0)))
        )
        for S in starts:
            R = self._descend(S @ R_in, R_in)
            if R is None:
                continue
            d = float(rotation_angle(R, R_in))
            if d < best_d - 1e-12:
                best, best_d = R, d
        if best is None:
            from cstr.solver.errors import NoSolution

            raise NoSolution("no rotation satisfies the angle constraints together")
        return best

    def _descend(self, R_start: np.ndarray, R_in: np.ndarray) -> np.ndarray | None:
        """SLSQP from ``R_start`` towards the member closest to ``R_in``; None if infeasible."""
        from scipy.optimize import minimize

        cos_lo, cos_hi = np.cos(self.lo), np.cos(self.hi)

        def cos_and_grad(delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            R = rotvec_to_matrix(delta) @ R_start
            Rb = self.b @ R.T  # (k, 3)
            # d(w . R b) = (R b x w) . (J_l(delta) d delta)
            return np.sum(Rb * self.w, axis=1), np.cross(Rb, self.w) @ _left_jacobian(delta)

        eq, band = np.flatnonzero(self.equal), np.flatnonzero(~self.equal)
        cons = []
        if len(eq):
            cons.append(
                {
                    "type": "eq",
                    "fun": lambda d: cos_and_grad(d)[0][eq] - cos_lo[eq],
                    "jac": lambda d: cos_and_grad(d)[1][eq],
                }
            )
        if len(band):  # cos(hi) <= c <= cos(lo)
            cons.append(
                {
                    "type": "ineq",
                    "fun": lambda d: np.concatenate(
                        [
                            cos_lo[band] - cos_and_grad(d)[0][band],
                            cos_and_grad(d)[0][band] - cos_hi[band],
                        ]
                    ),
                    "jac": lambda d: np.vstack(
                        [-cos_and_grad(d)[1][band], cos_and_grad(d)[1][band]]
                    ),
                }
            )
        res = minimize(
            lambda d: float(rotation_angle(rotvec_to_matrix(d) @ R_start, R_in) ** 2),
            np.zeros(3),
            method="SLSQP",
            constraints=cons,
            options={"ftol": 1e-14, "maxiter": 200},
        )
        if not np.all(np.isfinite(res.x)):
            return None
        R = rotvec_to_matrix(res.x) @ R_start
        if not self._violation(R) <= 1e-7:
            return None
        R = self._polish(R)
        return R if self._violation(R) <= _FEASIBLE else None

    def _polish(self, R: np.ndarray) -> np.ndarray:
        """A few Gauss-Newton steps on the violated parts (feasibility to rounding)."""
        for _ in range(5):
            a = self._angles(R)
            target = np.clip(a, self.lo, self.hi)
            err = a - target
            if np.abs(err).max() <= 1e-13:
                break
            Rb = self.b @ R.T
            # d angle = -(d cos)/sin; d cos = (Rb x w) . omega
            s = np.maximum(np.sin(a), 1e-12)
            J = -np.cross(Rb, self.w) / s[:, None]
            omega = np.linalg.lstsq(J, -err, rcond=None)[0]
            R = rotvec_to_matrix(omega) @ R
        return R

    def project(self, R: np.ndarray) -> np.ndarray:
        """Closest members (numerical, see the module docstring): (N, 3, 3) -> (N, 3, 3)."""
        R = np.asarray(R, dtype=float)
        flat = R.reshape(-1, 3, 3)
        return np.stack([self._project_one(r) for r in flat]).reshape(R.shape)

    def contains(self, R: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        """Mask of rotations whose angles are within ``tol`` of their bounds."""
        return self._violation(np.asarray(R, dtype=float)) <= tol

    def distance(self, R: np.ndarray) -> np.ndarray:
        """Geodesic angle to the projection."""
        return rotation_angle(R, self.project(R))

    def rotation_at(self, phi: np.ndarray) -> np.ndarray:
        """Rotation vectors ``phi`` (N, 3) projected onto the set (no closed form)."""
        phi = np.asarray(phi, dtype=float)
        return self.project(rotvec_to_matrix(phi[..., :3]))

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` members: uniform random rotations projected onto the set."""
        return self.project(random_rotations(n, rng))

    def tangent(self, R: np.ndarray) -> np.ndarray:
        """Axes that keep the equalities to first order: null space of their Jacobian."""
        R = np.asarray(R, dtype=float)
        if not self.equal.any():
            return np.eye(3)
        Rb = self.b[self.equal] @ R.T
        J = np.cross(Rb, self.w[self.equal])
        _, S, Vt = np.linalg.svd(J)
        rank = int(np.sum(S > 1e-9))
        return Vt[rank:]

    def params(self) -> dict[str, object]:
        """The parts: fixed axes, body axes and angle bounds."""
        return {
            "axes": self.w.tolist(),
            "bodyAxes": self.b.tolist(),
            "angleMin": self.lo.tolist(),
            "angleMax": self.hi.tolist(),
        }
