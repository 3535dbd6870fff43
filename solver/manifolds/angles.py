"""Rotation sets of several angle constraints with independent axes (thesis Table 2.5).

``AngleSet`` holds parts ``lo_i <= angle(w_i, R b_i) <= hi_i`` (``lo == hi``
for an equality) whose axes are independent, so no single closed form
applies:

- two equalities: ``TwoAngle``, 1 DoF, up to two branches;
- three equalities: ``ThreeAngle``, 0 DoF, up to eight solutions;
- with bands: ``TwoAngleMinMax`` / ``ThreeAngleMinMax`` (3 DoF regions, or
  1 DoF when two of the parts are equalities).

The TwoAngle curve has an explicit parametrisation: ``R b_1`` runs round the
cone of half-angle ``theta_1`` about ``w_1`` (parameter ``psi``), and for each
``psi`` the turn about ``R b_1`` that gives the second angle has the closed
form of :func:`cstr.solver.combination._parallel_and_angle` (two branches).
Projection onto it (vectorised over the batch) samples the curve once on a
fine grid (cached), finds each input's best basins by one matrix product of
traces, and refines them by secant steps along the curve in SO(3); ThreeAngle
points are the roots of the third angle along that curve (cached). Sets of
three or more parts with bands keep a per-input search that refines every
local minimum of every curve. With bands, the nearest member is the
closest feasible candidate among: the input itself, its OneAngle projections
onto each single bound, the local minima on each TwoAngle curve of two bounds
and the ThreeAngle points of three bounds (the active-set enumeration of a
small constrained problem). Inputs already inside are returned unchanged.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np

from cstr.solver.geometry.rotations import (
    angle_between,
    any_perpendicular,
    axis_angle_matrix,
    cross,
    matrix_to_rotvec,
    minimal_rotation,
    normalize,
    random_rotations,
    rotation_angle,
    rotvec_to_matrix,
)
from cstr.solver.manifolds.rotation import OneAngle, RotationManifold

__all__ = ["AngleSet", "two_angle_curve"]

_FEASIBLE = 1e-9  # rad: a part holds when its angle is this close to its bounds
_GRID = 720
_NEWTON_STEPS = 10  # secant steps along a TwoAngle curve from a grid start
_RESTORE_STEPS = 2  # Gauss-Newton steps back onto the set after them
_STEP_CAP = 0.1  # rad: largest step along the curve in one refinement step
_BASINS = 4  # local minima of the distance along a TwoAngle curve refined per input


def two_angle_curve(
    w1: np.ndarray,
    b1: np.ndarray,
    t1: float,
    w2: np.ndarray,
    b2: np.ndarray,
    t2: float,
    psi: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Members of ``{angle(w1, R b1) = t1, angle(w2, R b2) = t2}`` at parameters ``psi`` (n,).

    Returns:
        ``(R, valid)``: (2, n, 3, 3) rotations for the two branches and a (2, n)
        mask of the parameters where the branch exists.
    """
    k0 = any_perpendicular(w1)
    cone0 = axis_angle_matrix(k0, t1) @ w1
    n = len(psi)
    c = np.einsum("nij,j->ni", axis_angle_matrix(np.broadcast_to(w1, (n, 3)), psi), cone0)
    R0 = minimal_rotation(np.broadcast_to(b1, (n, 3)), c)  # b1 -> c
    v = np.einsum("nij,j->ni", R0, b2)
    cv = np.sum(c * v, axis=1)
    A = (c @ w2) * cv
    vp = v - cv[:, None] * c
    B = vp @ w2
    C = cross(c, vp) @ w2
    rho = np.hypot(B, C)
    x = (np.cos(t2) - A) / np.where(rho > 1e-12, rho, 1.0)
    valid = (rho > 1e-12) & (np.abs(x) <= 1 + 1e-12)
    base = np.arctan2(C, B)
    d = np.arccos(np.clip(x, -1.0, 1.0))
    out = []
    for phi in (base + d, base - d):
        out.append(axis_angle_matrix(c, phi) @ R0)
    return np.stack(out), np.stack([valid, valid])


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
        # vectorised projection for TwoAngle(MinMax) and ThreeAngle; three or more parts
        # with bands keep the per-input search (every local minimum of every curve)
        self._batched = n == 2 or n_eq == n
        self._grids: dict = {}  # (i, ti, j, tj) -> sampled TwoAngle curve (input-independent)
        self._points: dict = {}  # ((i, j, k), angles) -> ThreeAngle points

    # --- feasibility ----------------------------------------------------------------------

    def _angles(self, R: np.ndarray) -> np.ndarray:
        Rb = np.einsum("...ij,kj->...ki", R, self.b)  # (..., k, 3)
        return angle_between(self.w, Rb)

    def _violation(self, R: np.ndarray) -> np.ndarray:
        a = self._angles(R)
        return np.maximum(np.maximum(self.lo - a, a - self.hi), 0.0).max(axis=-1)

    # --- candidate generators -------------------------------------------------------------

    def _curve_grid(self, i: int, ti: float, j: int, tj: float):
        """The TwoAngle curve of parts i, j sampled at ``_GRID`` parameters (cached).

        Returns ``(psi (G,), rotations (2, G, 3, 3), flat (9, 2 G), inside (2 G,))``:
        ``flat`` holds the rotations with NaN where a branch does not exist,
        ``inside`` marks the points within every other part's band.
        """
        key = (i, ti, j, tj)
        hit = self._grids.get(key)
        if hit is None:
            psi = np.linspace(-np.pi, np.pi, _GRID, endpoint=False)
            Rs, valid = two_angle_curve(self.w[i], self.b[i], ti, self.w[j], self.b[j], tj, psi)
            others = [m for m in range(len(self.w)) if m not in (i, j)]
            inside = valid.copy()
            if others:  # grid points outside the other parts' bands cannot be minima
                a = self._angles(Rs)[..., others]
                gap = np.maximum(self.lo[others] - a, a - self.hi[others]).max(axis=-1)
                inside &= gap <= _FEASIBLE
            flat = np.where(valid[..., None], Rs.reshape(2, _GRID, 9), np.nan).reshape(-1, 9)
            hit = (psi, Rs, np.ascontiguousarray(flat.T), inside.reshape(-1))
            self._grids[key] = hit
        return hit

    def _newton(
        self, idx: tuple[int, int], ts: tuple[float, float], R: np.ndarray, R_in: np.ndarray
    ) -> np.ndarray:
        """Refine ``R`` (n, 3, 3) on a TwoAngle curve to the point nearest to ``R_in``.

        Works in SO(3) (left-trivialised tangent), so it is not stopped where the
        curve's parameter folds (branch ends). Each step moves along the curve's
        unit tangent ``t = J_1 x J_2`` (``J`` the Jacobian of the two angles) by a
        secant step on the tangential gradient ``e . t`` (``e = log(R_in R^T)``,
        minus the gradient of half the squared distance), and back onto the
        curve by the Gauss-Newton correction ``-J^T (J J^T)^-1 g``; steps along
        the curve are capped at ``_STEP_CAP`` (the start is a grid point of the
        basin, so the minimum is near). A secant step learns the curvature of the distance
        along the curve, which a plain gradient step misjudges far from ``R_in``.
        Vectorised over the batch.
        """
        W, Bd, T = self.w[list(idx)], self.b[list(idx)], np.array(ts)
        t_prev = None
        g_prev = sig_prev = None
        for step in range(_NEWTON_STEPS + _RESTORE_STEPS):
            Rb = np.swapaxes(R @ Bd.T, 1, 2)  # (n, 2, 3)
            c = np.sum(Rb * W, axis=-1)
            k = cross(Rb, W)
            s = np.sqrt(np.sum(k * k, axis=-1))
            g = np.arctan2(s, c) - T
            J = -k / np.where(s > 1e-12, s, 1e-12)[..., None]  # d angle / d delta
            A = J @ np.swapaxes(J, 1, 2) + 1e-14 * np.eye(2)
            delta = -np.einsum("nmi,nm->ni", J, np.linalg.solve(A, g[..., None])[..., 0])
            if step < _NEWTON_STEPS:
                t = normalize(cross(J[:, 0], J[:, 1]))
                if t_prev is not None:  # keep the tangent's sense from step to step
                    t = np.where((np.sum(t * t_prev, axis=-1) < 0)[:, None], -t, t)
                e = matrix_to_rotvec(R_in @ np.swapaxes(R, 1, 2))
                gt = np.sum(e * t, axis=-1)
                sig = gt
                if g_prev is not None:
                    den = g_prev - gt
                    ok = np.abs(den) > 1e-14
                    sec = sig_prev * gt / np.where(ok, den, 1.0)
                    sig = np.where(ok & (sec * gt > 0), sec, gt)
                sig = np.clip(sig, -_STEP_CAP, _STEP_CAP)
                delta = delta + sig[:, None] * t
                t_prev, g_prev, sig_prev = t, gt, sig
            R = rotvec_to_matrix(delta) @ R
        return R

    def _curve_minima(self, i: int, ti: float, j: int, tj: float, R_in: np.ndarray) -> list:
        """Nearest points to each of ``R_in`` (n, 3, 3) along the TwoAngle curve of parts i, j.

        Vectorised over the batch: the cached grid gives every input's best
        basins (the ``_BASINS`` largest local maxima of ``trace(R_in^T R_k)``
        along each branch) by one matrix product of traces; each start is refined
        by :meth:`_newton`, which moves in SO(3) and so is not stopped where the
        curve's parameter folds (branch ends). Several basins are kept because a
        band may exclude the nearest ones. Returns ``_BASINS`` (n, 3, 3) arrays
        of candidates (NaN where there is none); a refinement that did not
        improve on its grid point falls back to it.
        """
        _, Rs, flat, inside = self._curve_grid(i, ti, j, tj)
        n = len(R_in)
        tr = R_in.reshape(n, 9) @ flat  # (n, 2G): trace(R_in^T R_k) = 1 + 2 cos(angle)
        tr = np.where(np.isnan(tr), -np.inf, tr)
        G = _GRID
        rows = np.arange(n)
        by_branch = tr.reshape(n, 2, G)
        peak = (by_branch >= np.roll(by_branch, 1, axis=2)) & (
            by_branch >= np.roll(by_branch, -1, axis=2)
        )
        peak = (peak & np.isfinite(by_branch)).reshape(n, 2 * G) & inside
        score = np.where(peak, tr, -np.inf)  # interior local minima of the distance
        m = min(_BASINS, 2 * G)
        tops = np.argpartition(-score, m - 1, axis=1)[:, :m]  # (n, m) best local maxima
        out = []
        for k in tops.T:
            found = np.isfinite(score[rows, k])
            start = Rs.reshape(-1, 3, 3)[k]
            best = self._newton((i, j), (ti, tj), start, R_in)
            a = self._angles(best)
            off = np.maximum(np.abs(a[:, i] - ti), np.abs(a[:, j] - tj))
            others = [m for m in range(len(self.w)) if m not in (i, j)]
            if others:  # a refinement that left another part's band is not this basin's
                gap = np.maximum(self.lo[others] - a[:, others], a[:, others] - self.hi[others])
                off = np.maximum(off, gap.max(axis=-1))
            gain = np.einsum("nij,nij->n", R_in, best) >= tr[rows, k] - 1e-15
            keep = (off <= _FEASIBLE) & gain
            best[~keep] = start[~keep]
            best[~found] = np.nan
            out.append(best)
        return out

    def _triple_points(self, idx: tuple[int, int, int], ts: tuple[float, float, float]) -> list:
        """ThreeAngle points: roots of the third angle along the curve of the first two."""
        i, j, k = idx

        def curve(psi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            return two_angle_curve(self.w[i], self.b[i], ts[0], self.w[j], self.b[j], ts[1], psi)

        def third(R: np.ndarray) -> np.ndarray:
            return angle_between(self.w[k], np.einsum("...ij,j->...i", R, self.b[k])) - ts[2]

        psi = np.linspace(-np.pi, np.pi, _GRID + 1)
        Rs, valid = curve(psi)
        out = []
        for br in range(2):
            g = third(Rs[br])
            for m in np.flatnonzero(valid[br][:-1] & valid[br][1:] & (g[:-1] * g[1:] <= 0)):
                lo, hi, g_lo = psi[m], psi[m + 1], g[m]
                for _ in range(60):  # bisection on the sign change
                    mid = (lo + hi) / 2
                    g_mid = float(third(curve(np.array([mid]))[0][br, 0]))
                    if g_lo * g_mid <= 0:
                        hi = mid
                    else:
                        lo, g_lo = mid, g_mid
                R_root, ok = curve(np.array([(lo + hi) / 2]))
                if ok[br, 0]:
                    out.append(R_root[br, 0])
        return out

    def _triples(self, idx: tuple[int, int, int], ts: tuple[float, float, float]) -> np.ndarray:
        """ThreeAngle points of parts ``idx`` at angles ``ts``: (m, 3, 3), cached."""
        key = (idx, ts)
        hit = self._points.get(key)
        if hit is None:
            pts = self._triple_points(idx, ts)
            hit = self._points[key] = np.array(pts).reshape(-1, 3, 3)
        return hit

    def _candidates(self, R_in: np.ndarray) -> list[np.ndarray]:
        """Closest points of every face set that can hold the optimum (equalities always).

        ``R_in`` is (n, 3, 3); every candidate is an (n, 3, 3) array (NaN: none).
        """
        out: list[np.ndarray] = [] if any(self.equal) else [R_in]
        for idx, ts in self._face_sets():
            if len(idx) == 1:
                out.append(OneAngle(self.w[idx[0]], self.b[idx[0]], ts[0]).project(R_in))
            elif len(idx) == 2:
                out += self._curve_minima(idx[0], ts[0], idx[1], ts[1], R_in)
            else:
                out += [np.broadcast_to(P, R_in.shape) for P in self._triples(idx, ts)]
        return out

    def _face_sets(self) -> list[tuple[tuple[int, ...], tuple[float, ...]]]:
        """Every set of at most three parts held at one of their bounds: (parts, angles).

        Equalities are in every set; a band contributes its finite bounds in (0, pi).
        """
        n = len(self.w)
        eq = [i for i in range(n) if self.equal[i]]
        bands = [i for i in range(n) if not self.equal[i]]

        def bounds(i: int) -> list[float]:
            if self.equal[i]:
                return [float(self.lo[i])]
            return [t for t in (self.lo[i], self.hi[i]) if 0.0 < t < np.pi]

        out = []
        for extra in range(0, 4 - len(eq)):
            for S in itertools.combinations(bands, extra):
                idx = tuple(sorted(eq + list(S)))
                if idx:
                    out += [(idx, ts) for ts in itertools.product(*(bounds(i) for i in idx))]
        return out

    def _project_batch(self, Q: np.ndarray) -> np.ndarray:
        """Nearest feasible candidate for each of ``Q`` (n, 3, 3) (all outside the set)."""
        best = np.full(len(Q), np.inf)
        chosen = np.full(Q.shape, np.nan)
        for C in self._candidates(Q):
            finite = np.all(np.isfinite(C), axis=(1, 2))
            Cf = np.where(finite[:, None, None], C, np.eye(3))
            ok = finite & (self._violation(Cf) <= 1e-8)
            d = np.where(ok, rotation_angle(Cf, Q), np.inf)
            better = d < best
            chosen[better] = Cf[better]
            best = np.minimum(best, d)
        if not np.all(np.isfinite(best)):
            from cstr.solver.errors import NoSolution

            raise NoSolution("no rotation satisfies the angle constraints together")
        return chosen

    def _curve_minima_one(self, i: int, ti: float, j: int, tj: float, R_in: np.ndarray) -> list:
        """Local minima of the distance to ``R_in`` along the TwoAngle curve of parts i, j."""
        psi = np.linspace(-np.pi, np.pi, _GRID, endpoint=False)
        Rs, valid = two_angle_curve(self.w[i], self.b[i], ti, self.w[j], self.b[j], tj, psi)
        out = []
        for br in range(2):
            d = np.where(valid[br], rotation_angle(Rs[br], R_in), np.inf)
            left, right = np.roll(d, 1), np.roll(d, -1)
            for k in np.flatnonzero((d <= left) & (d <= right) & np.isfinite(d)):
                out.append(self._refine_one(i, ti, j, tj, br, psi[k], R_in))
        return out

    def _refine_one(self, i, ti, j, tj, br, psi0, R_in) -> np.ndarray:
        """Zoom in on one local minimum of a branch: 6 rounds of a 41-point grid, x20 each."""
        half = 2 * np.pi / _GRID
        psi = psi0
        for _ in range(6):
            grid = psi + np.linspace(-half, half, 41)
            Rs, valid = two_angle_curve(self.w[i], self.b[i], ti, self.w[j], self.b[j], tj, grid)
            d = np.where(valid[br], rotation_angle(Rs[br], R_in), np.inf)
            k = int(np.argmin(d))
            psi, best = grid[k], Rs[br, k]
            half /= 20
        return best if np.isfinite(d[k]) else best * np.nan

    def _candidates_one(self, R_in: np.ndarray) -> list[np.ndarray]:
        """One input's candidates (the per-input path, for three or more parts with bands)."""
        out: list[np.ndarray] = [] if any(self.equal) else [R_in]
        for idx, ts in self._face_sets():
            if len(idx) == 1:
                out.append(OneAngle(self.w[idx[0]], self.b[idx[0]], ts[0]).project(R_in))
            elif len(idx) == 2:
                out += self._curve_minima_one(idx[0], ts[0], idx[1], ts[1], R_in)
            else:
                out += self._triple_points(idx, ts)
        return out

    def _project_one(self, R_in: np.ndarray) -> np.ndarray:
        if self._violation(R_in) <= _FEASIBLE:
            return R_in.copy()
        cands = [R for R in self._candidates_one(R_in) if np.all(np.isfinite(R))]
        best, best_d = None, np.inf
        for R in cands:
            if self._violation(R) > 1e-8:
                continue
            d = float(rotation_angle(R, R_in))
            if d < best_d:
                best, best_d = R, d
        if best is None:
            from cstr.solver.errors import NoSolution

            raise NoSolution("no rotation satisfies the angle constraints together")
        return best

    # --- manifold API ---------------------------------------------------------------------

    def project(self, R: np.ndarray) -> np.ndarray:
        """Closest members (see the module docstring): (N, 3, 3) -> (N, 3, 3).

        Inputs already inside are returned unchanged; the others are projected
        together (every candidate generator is vectorised over the batch).
        """
        R = np.asarray(R, dtype=float)
        flat = R.reshape(-1, 3, 3)
        out = flat.copy()
        todo = np.flatnonzero(self._violation(flat) > _FEASIBLE)
        if len(todo) and self._batched:
            out[todo] = self._project_batch(flat[todo])
        elif len(todo):
            out[todo] = np.stack([self._project_one(flat[k]) for k in todo])
        return out.reshape(R.shape)

    def contains(self, R: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        """Mask of rotations whose angles are within ``tol`` of their bounds."""
        return self._violation(np.asarray(R, dtype=float)) <= tol

    def distance(self, R: np.ndarray) -> np.ndarray:
        """Geodesic angle to the projection."""
        return rotation_angle(R, self.project(R))

    def rotation_at(self, phi: np.ndarray) -> np.ndarray:
        """Rotation vectors ``phi`` (N, 3) projected onto the set (no global chart)."""
        from cstr.solver.geometry.rotations import rotvec_to_matrix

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
        J = cross(Rb, self.w[self.equal])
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
