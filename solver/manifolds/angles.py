"""Rotation sets of several angle constraints with independent axes (thesis Table 2.5).

``AngleSet`` holds parts ``lo_i <= angle(w_i, R b_i) <= hi_i`` (``lo == hi``
for an equality) whose axes are independent, so no single closed form
applies:

- two equalities: ``TwoAngle``, 1 DoF, up to two branches;
- three equalities: ``ThreeAngle``, 0 DoF, up to eight solutions;
- with bands: ``TwoAngleMinMax`` / ``ThreeAngleMinMax`` (3 DoF regions, or
  1 DoF when two of the parts are equalities).

The TwoAngle curve does not depend on the input: :class:`TwoAngleCurve` (module
``angle_curve``) tabulates it once by arc length, and the nearest member to every input
of a batch comes from one matrix product of traces and Newton steps on that table, with
no loop over inputs. ThreeAngle points are the roots of the third angle along the curve
of the first two (cached, found by one vectorised bisection). With bands, the nearest
member is the closest feasible candidate among the closest points of every face set
(parts held at a bound, Table 2.5's "closest to the input"): the OneAngle projection onto
one bound, the nearest point of a TwoAngle curve of two bounds within the other bands,
and the ThreeAngle points of three bounds (the active-set enumeration of a small
constrained problem). A face set cannot bring a member closer than the largest change of
angle it asks for, so each input visits the face sets in that order and stops when none
can beat its best candidate. Inputs already inside are returned unchanged.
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
    minimal_rotation,
    normalize,
    random_rotations,
    rotation_angle,
    rotvec_to_matrix,
)
from cstr.solver.manifolds.angle_curve import TwoAngleCurve, _rows_matmul
from cstr.solver.manifolds.rotation import OneAngle, RotationManifold

__all__ = ["AngleSet", "two_angle_curve"]

_FEASIBLE = 1e-9  # rad: a part holds when its angle is this close to its bounds
_GRID = 720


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
        self._curves: dict = {}  # (i, ti, j, tj) -> TwoAngleCurve (input-independent)
        k = len(self.b)
        self._spread = np.zeros((9, 3 * k))  # R flattened -> (R b_k)_i at column i k + k'
        for i in range(3):
            self._spread[3 * i : 3 * i + 3, i * k : (i + 1) * k] = self.b.T
        self._points: dict = {}  # ((i, j, k), angles) -> ThreeAngle points

    # --- feasibility ----------------------------------------------------------------------

    def _angles(self, R: np.ndarray) -> np.ndarray:
        """``angle(w_k, R b_k)`` (..., k) as ``atan2(|w x R b|, w . R b)`` (accurate near 0, pi)."""
        R = np.asarray(R, dtype=float)
        shape = R.shape[:-2]
        Rb = _rows_matmul(R.reshape(-1, 9), self._spread)  # (m, 3 k): R b_k, one product
        k = len(self.b)
        x, y, z = (Rb[:, i * k : (i + 1) * k].reshape(shape + (k,)) for i in range(3))
        wx, wy, wz = self.w.T
        cx, cy, cz = wy * z - wz * y, wz * x - wx * z, wx * y - wy * x
        return np.arctan2(np.sqrt(cx * cx + cy * cy + cz * cz), wx * x + wy * y + wz * z)

    def _violation(self, R: np.ndarray, angles: np.ndarray | None = None) -> np.ndarray:
        a = self._angles(R) if angles is None else angles
        return np.maximum(np.maximum(self.lo - a, a - self.hi), 0.0).max(axis=-1)

    # --- candidate generators -------------------------------------------------------------

    def _curve(self, i: int, ti: float, j: int, tj: float) -> TwoAngleCurve:
        """The TwoAngle curve of parts i, j at angles ti, tj, within the other parts' bands.

        Input-independent, so built once per face set and cached.
        """
        key = (i, ti, j, tj)
        hit = self._curves.get(key)
        if hit is None:
            others = [m for m in range(len(self.w)) if m not in (i, j)]
            keep = None
            if others:
                lo, hi = self.lo[others], self.hi[others]

                def keep(R: np.ndarray) -> np.ndarray:
                    a = self._angles(R)[..., others]
                    return np.maximum(lo - a, a - hi).max(axis=-1) <= _FEASIBLE

            hit = TwoAngleCurve(self.w[i], self.b[i], ti, self.w[j], self.b[j], tj, keep)
            self._curves[key] = hit
        return hit

    def _triple_points(self, idx: tuple[int, int, int], ts: tuple[float, float, float]) -> list:
        """ThreeAngle points: roots of the third angle along the curve of the first two."""
        i, j, k = idx

        def curve(psi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            return two_angle_curve(self.w[i], self.b[i], ts[0], self.w[j], self.b[j], ts[1], psi)

        def third(R: np.ndarray) -> np.ndarray:
            return angle_between(self.w[k], np.einsum("...ij,j->...i", R, self.b[k])) - ts[2]

        psi = np.linspace(-np.pi, np.pi, _GRID + 1)
        Rs, valid = curve(psi)
        g = third(Rs)  # (2, G + 1)
        br, m = np.nonzero(valid[:, :-1] & valid[:, 1:] & (g[:, :-1] * g[:, 1:] <= 0))
        if len(m) == 0:
            return []
        lo, hi, g_lo = psi[m], psi[m + 1], g[br, m]
        rows = np.arange(len(m))
        for _ in range(60):  # bisection on every sign change at once
            mid = (lo + hi) / 2
            g_mid = third(curve(mid)[0][br, rows])
            left = g_lo * g_mid <= 0
            hi = np.where(left, mid, hi)
            lo, g_lo = np.where(left, lo, mid), np.where(left, g_lo, g_mid)
        R_root, ok = curve((lo + hi) / 2)
        return list(R_root[br, rows][ok[br, rows]])

    def _triples(self, idx: tuple[int, int, int], ts: tuple[float, float, float]) -> np.ndarray:
        """Feasible ThreeAngle points of parts ``idx`` at angles ``ts``: (m, 3, 3), cached."""
        key = (idx, ts)
        hit = self._points.get(key)
        if hit is None:
            pts = np.array(self._triple_points(idx, ts)).reshape(-1, 3, 3)
            hit = pts[self._violation(pts) <= 1e-8] if len(pts) else pts
            self._points[key] = hit
        return hit

    def _face_sets(self) -> list[tuple[tuple[int, ...], tuple[float, ...]]]:
        """Every set of at most three parts held at one of their bounds: (parts, angles).

        Equalities are in every set; a band contributes its finite bounds in (0, pi).
        Sets come by size (single parts first).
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

    def _project_batch(self, Q: np.ndarray, angles: np.ndarray) -> np.ndarray:
        """Nearest members for ``Q`` (n, 3, 3), all outside the set (see the module docstring).

        ``angles`` (n, k) are the parts' angles at ``Q``. Every face set's candidates are
        arrays over the batch; the closest feasible one is kept (largest ``trace(Q^T R)``,
        the first of equal ones). A face set cannot bring a member closer than its largest
        ``|angle_p(Q) - t_p|`` (a turn by ``d`` changes an angle by at most ``d``), so each
        input visits the face sets in the order of that bound and skips those that cannot
        beat its best candidate so far; an input whose best candidate is as far as its
        largest violation (the bound over every member) is done.
        """
        n = len(Q)
        Qf = Q.reshape(n, 9)
        lower = self._violation(Q, angles)  # no member is closer than the largest violation
        faces = self._face_sets()
        if len(faces) == 1 and len(faces[0][0]) == 2:  # TwoAngle: the curve is the set
            (i, j), (ti, tj) = faces[0]
            R, found = self._curve(i, ti, j, tj).nearest(Q)
            if not found.all():
                from cstr.solver.errors import NoSolution

                raise NoSolution("no rotation satisfies the angle constraints together")
            return R
        bound = np.stack(
            [np.abs(angles[:, list(idx)] - np.array(ts)).max(axis=1) for idx, ts in faces], 1
        )  # (n, F)
        order = np.argsort(bound, axis=1, kind="stable")
        best = np.full(n, -np.inf)  # trace(Q^T R) of the best candidate
        best_d = np.full(n, np.inf)  # its distance (rad)
        chosen = np.full(Q.shape, np.nan)
        every = np.arange(n)
        for rank in range(len(faces)):
            face = order[:, rank]
            active = np.flatnonzero((bound[every, face] < best_d) & (best_d > lower + 1e-12))
            if len(active) == 0:  # the bounds only grow with the rank
                break
            by_face = active[np.argsort(face[active], kind="stable")]
            cuts = np.searchsorted(face[by_face], np.arange(len(faces) + 1))
            for f, (idx, ts) in enumerate(faces):
                rows = by_face[cuts[f] : cuts[f + 1]]
                if len(rows) == 0:
                    continue
                if len(idx) == 1:  # the turn moves the other angles by at most itself, so a
                    # turn smaller than another part's violation cannot be feasible
                    rows = rows[bound[rows, f] >= lower[rows] - 1e-12]
                    if len(rows) == 0:
                        continue
                Qr = Q[rows]
                if len(idx) == 1:
                    C = OneAngle(self.w[idx[0]], self.b[idx[0]], ts[0]).project(Qr)
                    ok = self._violation(C) <= 1e-8
                    dist = bound[rows, f]  # the turn of a OneAngle projection
                elif len(idx) == 2:
                    C, ok = self._curve(idx[0], ts[0], idx[1], ts[1]).nearest(Qr)
                    if len(self.w) > 2:  # on the curve: only the other parts can be violated
                        ok[ok] = self._violation(C[ok]) <= 1e-8
                else:
                    P = self._triples(idx, ts)
                    if len(P) == 0:
                        continue
                    T = _rows_matmul(np.ascontiguousarray(Qf[rows]), P.reshape(-1, 9).T)
                    j = np.argmax(T, axis=1)
                    C, val = P[j], T[np.arange(len(j)), j]
                    ok = np.ones(len(rows), bool)
                if len(idx) < 3:
                    val = np.einsum("ni,ni->n", Qr.reshape(-1, 9), C.reshape(-1, 9))
                val = np.where(ok, val, -np.inf)
                if len(idx) > 1:
                    dist = np.arccos(np.clip((val - 1) / 2, -1.0, 1.0))
                better = val > best[rows]
                where = rows[better]
                best[where] = val[better]
                best_d[where] = dist[better]
                chosen[where] = C[better]
        if not np.all(np.isfinite(best)):
            from cstr.solver.errors import NoSolution

            raise NoSolution("no rotation satisfies the angle constraints together")
        return chosen

    # --- manifold API ---------------------------------------------------------------------

    def project(self, R: np.ndarray) -> np.ndarray:
        """Closest members (see the module docstring): (N, 3, 3) -> (N, 3, 3).

        Inputs already inside are returned unchanged; the others are projected
        together (every candidate generator is vectorised over the batch).
        """
        R = np.asarray(R, dtype=float)
        flat = R.reshape(-1, 3, 3)
        out = flat.copy()
        angles = self._angles(flat)
        todo = np.flatnonzero(self._violation(flat, angles) > _FEASIBLE)
        if len(todo):
            out[todo] = self._project_batch(flat[todo], angles[todo])
        return out.reshape(R.shape)

    def contains(self, R: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        """Mask of rotations whose angles are within ``tol`` of their bounds."""
        return self._violation(np.asarray(R, dtype=float)) <= tol

    def distance(self, R: np.ndarray) -> np.ndarray:
        """Geodesic angle to the projection."""
        return rotation_angle(R, self.project(R))

    def rotation_at(self, phi: np.ndarray) -> np.ndarray:
        """Rotation vectors ``phi`` (N, 3) projected onto the set (no global chart)."""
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
