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
constrained problem), plus the exact ends of the curves' admissible arcs. A face set
cannot bring a member closer than the largest change of angle it asks for; a curve, no
closer than the bound from a sparse subset of its table (traces at a few points plus the
curvature margin between them, in float32 with a slack, for all curves in one product).
Each input evaluates a face set only while its bound can beat its best candidate:
ThreeAngle points (all in one product), then the OneAngle turn by the largest violation
(the nearest member when feasible: such inputs are done), the sparse bounds and the exact
ends, then its curves in the order of their bounds, each scanned and refined at once,
until no bound beats the best candidate; the farther turns last. The result is the
nearest candidate as if every face set were evaluated (ties within 1e-14 in the trace
aside). Inputs already inside are returned unchanged.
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
from cstr.solver.geometry.tolerances import DEGENERATE_NORM
from cstr.solver.manifolds.angle_curve import _MNK, TwoAngleCurve, _cols_matmul, _rows_matmul
from cstr.solver.manifolds.rotation import OneAngle, RotationManifold

__all__ = ["AngleSet", "two_angle_curve"]

_FEASIBLE = 1e-9  # rad: a part holds when its angle is this close to its bounds
_GRID = 720
_TIE = 1e-14  # trace(Q^T R): a face set is evaluated only if it can beat the best by more
_F32_SLACK = 1e-5  # trace: added to bounds computed in float32
_CUT = 1e4  # trace: lowers a bound term below any trace (in [-1, 3]) to leave it out
_COS_SAFE = 1e-3  # rad: a band bound this far from 0 and pi is checked by its cosine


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
        # R flattened (row-major) -> w_k x R b_k (three rows) and w_k . R b_k (one row) for
        # every part: rows 4 k .. 4 k + 3 of one (4 K, 9) matrix, linear in R
        rows = []
        for w, b in zip(self.w, self.b, strict=True):
            skew = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
            rows += [np.outer(skew[m], b).ravel() for m in range(3)] + [np.outer(w, b).ravel()]
        self._lin = np.array(rows)
        k = len(self.b)
        self._spread = np.zeros((9, 3 * k))  # R flattened -> (R b_k)_i at column i k + k'
        for i in range(3):
            self._spread[3 * i : 3 * i + 3, i * k : (i + 1) * k] = self.b.T
        self._points: dict = {}  # ((i, j, k), angles) -> ThreeAngle points
        self._sparse_cache: dict = {}  # curves -> their sparse tables, stacked

    # --- feasibility ----------------------------------------------------------------------

    def _angles_t(self, Rf: np.ndarray) -> np.ndarray:
        """``angle(w_k, R b_k)`` (K, n) of flattened rotations ``Rf`` (n, 9).

        As ``atan2(|w x R b|, w . R b)`` (accurate near 0 and pi), from one product by the
        linear map of the constructor; one contiguous row per part.
        """
        return self._angles_cs(Rf)[0]

    def _angles_cs(self, Rf: np.ndarray, cs: bool = False) -> tuple:
        """:meth:`_angles_t`, and with ``cs`` their cosines and sines (K, n) (else None)."""
        X = _cols_matmul(self._lin, Rf.T)  # (4 K, n)
        K, n = len(self.w), len(Rf)
        out = np.empty((K, n))
        cos, sin = (np.empty((K, n)), np.empty((K, n))) if cs else (None, None)
        for k in range(K):
            cx, cy, cz, d = X[4 * k : 4 * k + 4]
            c2 = cx * cx + cy * cy + cz * cz
            c = np.sqrt(c2)
            np.arctan2(c, d, out=out[k])
            if cs:
                r = np.sqrt(c2 + d * d)  # |R b| = 1 to rounding (np.hypot is far slower)
                np.divide(d, r, out=cos[k])
                np.divide(c, r, out=sin[k])
        return out, cos, sin

    def _violation_t(self, a: np.ndarray) -> np.ndarray:
        """Largest violation (n,) of the bands by angles ``a`` (K, n), 0 inside."""
        v = np.zeros(a.shape[1])
        for k in range(len(a)):
            np.maximum(v, self.lo[k] - a[k], out=v)
            np.maximum(v, a[k] - self.hi[k], out=v)
        return v

    def _angles(self, R: np.ndarray) -> np.ndarray:
        """``angle(w_k, R b_k)`` (..., K) of rotations ``R`` (..., 3, 3)."""
        R = np.asarray(R, dtype=float)
        Rf = np.ascontiguousarray(R.reshape(-1, 9))
        return self._angles_t(Rf).T.reshape(R.shape[:-2] + (len(self.w),))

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

                def keep(R: np.ndarray, tol: float = _FEASIBLE) -> np.ndarray:
                    a = self._angles_t(np.ascontiguousarray(R.reshape(-1, 9)))[others]
                    return np.maximum(lo[:, None] - a, a - hi[:, None]).max(axis=0) <= tol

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

    def _project_batch(
        self,
        Qf: np.ndarray,
        angles: np.ndarray,
        lower: np.ndarray,
        cs: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> np.ndarray:
        """Nearest members (n, 3, 3) to flattened rotations ``Qf`` (n, 9), all outside the set.

        ``angles`` (K, n) are the parts' angles at the inputs and ``lower`` (n,) their largest
        violation: no member is closer. ``cs`` holds the cosines and sines of ``angles``
        when known. Candidates are compared by ``trace(Q^T R)`` (``1 + 2 cos`` of the
        distance, larger is nearer). Every face set has an upper bound on the trace of its
        candidate: a face set cannot bring a member closer than the largest
        ``|angle_p(Q) - t_p|`` it asks for, nor than ``lower`` (a turn by ``d`` changes an
        angle by at most ``d``); a curve has the sharper bounds of
        :meth:`_curve_candidates`. A face set is evaluated only for the inputs where its
        bound beats the best candidate so far: first every ThreeAngle point, then the
        OneAngle turns by the largest violation, then the curves (only for the inputs not
        yet as near as ``lower``), then the farther turns.
        """
        n = len(Qf)
        faces = self._face_sets()
        if len(faces) == 1 and len(faces[0][0]) == 2:  # TwoAngle: the curve is the set
            (i, j), (ti, tj) = faces[0]
            curve = self._curve(i, ti, j, tj)
            if curve.empty:
                from cstr.solver.errors import NoSolution

                raise NoSolution("no rotation satisfies the angle constraints together")
            return curve.closest(Qf)[0]
        best = np.full(n, -np.inf)  # trace(Q^T R) of the best candidate
        chosen = None  # (n, 9): the best candidates, set by the first ones

        def offer(rows: np.ndarray, C: np.ndarray, val: np.ndarray) -> None:
            nonlocal chosen
            if chosen is None:
                chosen = np.full((n, 9), np.nan)
            better = np.flatnonzero(val > best[rows])
            where = rows[better]
            best[where] = val[better]
            chosen[where] = np.take(C, better, axis=0)

        def bound(idx: tuple[int, ...], ts: tuple[float, ...]) -> np.ndarray:
            gap = np.abs(angles[idx[0]] - ts[0])
            for p, t in zip(idx[1:], ts[1:], strict=True):
                np.maximum(gap, np.abs(angles[p] - t), out=gap)
            return gap

        # cos(max(gap, lower)) = min(cos |a_p - t_p|, cos lower) (all in [0, pi]), with
        # cos(a - t) = cos a cos t + sin a sin t: no cosine per face set
        if any(len(idx) < 3 for idx, _ in faces):  # (ThreeAngle points need none of them)
            cos_a, sin_a = (np.cos(angles), np.sin(angles)) if cs is None else cs
            cos_lower = np.cos(lower)

        def trace_bound(idx: tuple[int, ...], ts: tuple[float, ...]) -> np.ndarray:
            ub = cos_lower.copy()
            for p, t in zip(idx, ts, strict=True):
                np.minimum(ub, cos_a[p] * np.cos(t) + sin_a[p] * np.sin(t), out=ub)
            ub *= 2.0
            ub += 1.0
            return ub

        curves, turns, points = [], [], []
        for idx, ts in faces:
            if len(idx) == 3:  # every input against every ThreeAngle point: one product
                points.append(self._triples(idx, ts).reshape(-1, 9))
                continue
            curve = self._curve(idx[0], ts[0], idx[1], ts[1]) if len(idx) == 2 else None
            if curve is not None and curve.empty:
                continue
            # in full precision: a turn by the largest violation has this trace (to
            # rounding), and it prunes the other face sets where they ask for no more
            ub = trace_bound(idx, ts)
            if curve is not None:
                curves.append((curve, ub))
            else:
                turns.append((idx, ts, bound(idx, ts), ub))
        P = np.vstack(points) if points else np.zeros((0, 9))
        if len(P):
            T = _rows_matmul(Qf, np.ascontiguousarray(P.T))
            j = np.argmax(T, axis=1)
            best[:] = T[np.arange(n), j]  # the first candidates
            chosen = np.take(P, j, axis=0)

        def turn(near: bool) -> None:
            """OneAngle turns: by the largest violation (``near``) or farther.

            The turn moves the other angles by at most itself, so a turn smaller than
            another part's violation cannot be feasible.
            """
            for idx, ts, gap, ub in turns:
                far = gap > lower + 1e-12
                rows = np.flatnonzero(
                    (gap >= lower - 1e-12) & (~far if near else far) & (ub > best + _TIE)
                )
                if len(rows):
                    p, t = idx[0], ts[0]
                    # cos(t - a), sin(t - a) of the turns by angle addition
                    c = np.cos(t) * cos_a[p, rows] + np.sin(t) * sin_a[p, rows]
                    sn = np.sin(t) * cos_a[p, rows] - np.cos(t) * sin_a[p, rows]
                    offer(*self._turns(Qf, rows, p, t, angles[p, rows], (c, sn)))

        turn(near=True)  # a feasible turn by the largest violation is the nearest member
        # no member is nearer than the largest violation: inputs whose best candidate is
        # that near (a feasible turn by it) are done
        open_ = np.flatnonzero(1.0 + 2.0 * cos_lower > best + _TIE) if curves else []
        if len(open_) == n:
            self._curve_candidates(Qf, curves, best, offer)
        elif len(open_):
            sub_best = best[open_]

            def sub_offer(rows: np.ndarray, C: np.ndarray, val: np.ndarray) -> None:
                offer(open_[rows], C, val)
                sub_best[rows] = best[open_[rows]]

            sub = [(curve, ub[open_]) for curve, ub in curves]
            self._curve_candidates(np.take(Qf, open_, axis=0), sub, sub_best, sub_offer)
        turn(near=False)
        if not np.all(np.isfinite(best)):
            from cstr.solver.errors import NoSolution

            raise NoSolution("no rotation satisfies the angle constraints together")
        return chosen.reshape(n, 3, 3)

    def _turns(
        self,
        Qf: np.ndarray,
        rows: np.ndarray,
        p: int,
        t: float,
        a: np.ndarray,
        cs: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Feasible OneAngle projections of ``Qf[rows]`` onto ``angle(w_p, R b_p) = t``.

        The turn by ``t - a`` (``a`` (m,): the angles at the inputs) about ``w_p x Q b_p``
        (Table 2.5), applied to the body axes ``Q b_q`` by Rodrigues' formula to check the
        other bands before any matrix is formed; ``trace(Q^T R_turn Q) = 1 + 2 cos`` of the
        turn (``cs``: its cosine and sine (m,) when known). Inputs with ``Q b_p`` parallel
        to ``w_p`` take :class:`OneAngle`. Returns the feasible rows, their members
        (flattened) and traces.
        """
        K = len(self.w)
        Q = np.take(Qf, rows, axis=0)  # (np.take gathers rows faster than indexing)
        V = _rows_matmul(Q, self._spread)  # (m, 3 K): Q b_q, coordinate i of part q at i K + q
        x, y, z = V[:, p], V[:, K + p], V[:, 2 * K + p]
        w = self.w[p]
        kx, ky, kz = w[1] * z - w[2] * y, w[2] * x - w[0] * z, w[0] * y - w[1] * x
        norm = np.sqrt(kx * kx + ky * ky + kz * kz)
        flat = norm <= DEGENERATE_NORM
        inv = 1.0 / np.where(flat, 1.0, norm)
        kx, ky, kz = kx * inv, ky * inv, kz * inv
        theta = t - a
        c, sn = (np.cos(theta), np.sin(theta)) if cs is None else cs
        ok = ~flat
        for q in range(K):
            if q == p:
                continue
            vx, vy, vz = V[:, q], V[:, K + q], V[:, 2 * K + q]
            kv = (kx * vx + ky * vy + kz * vz) * (1.0 - c)
            rx = vx * c + (ky * vz - kz * vy) * sn + kx * kv
            ry = vy * c + (kz * vx - kx * vz) * sn + ky * kv
            rz = vz * c + (kx * vy - ky * vx) * sn + kz * kv
            wx, wy, wz = self.w[q]
            d = wx * rx + wy * ry + wz * rz
            lo, hi = self.lo[q] - 1e-8, self.hi[q] + 1e-8
            # the band as cosines (r is a unit vector) where the cosine resolves the angle
            # well; near 0 and pi by the angle itself
            if _COS_SAFE <= lo <= np.pi - _COS_SAFE:
                ok &= d <= np.cos(lo)
                lo = -1.0
            if _COS_SAFE <= hi <= np.pi - _COS_SAFE:
                ok &= d >= np.cos(hi)
                hi = 4.0
            if lo > 0.0 or hi < np.pi:
                cx, cy, cz = wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx
                ang = np.arctan2(np.sqrt(cx * cx + cy * cy + cz * cz), d)
                ok &= (ang >= lo) & (ang <= hi)
        sel = np.flatnonzero(ok)
        kx, ky, kz, c1, sn = kx[sel], ky[sel], kz[sel], c[sel], sn[sel]
        u = 1.0 - c1
        M = [  # R_AA(k, theta), row-major
            [c1 + kx * kx * u, kx * ky * u - kz * sn, kx * kz * u + ky * sn],
            [ky * kx * u + kz * sn, c1 + ky * ky * u, ky * kz * u - kx * sn],
            [kz * kx * u - ky * sn, kz * ky * u + kx * sn, c1 + kz * kz * u],
        ]
        Qs = np.take(Q, sel, axis=0)
        C = np.empty((len(sel), 9))
        for i in range(3):
            for j in range(3):
                C[:, 3 * i + j] = (
                    M[i][0] * Qs[:, j] + M[i][1] * Qs[:, 3 + j] + M[i][2] * Qs[:, 6 + j]
                )
        out_rows, out_C, out_val = [rows[sel]], [C], [1.0 + 2.0 * c1]
        if flat.any():  # Q b_p along w_p: any turn axis normal to w_p
            r = rows[flat]
            Cf = OneAngle(w, self.b[p], t).project(Qf[r].reshape(-1, 3, 3)).reshape(-1, 9)
            good = self._violation_t(self._angles_t(Cf)) <= 1e-8
            out_rows.append(r[good])
            out_C.append(Cf[good])
            out_val.append(np.einsum("ni,ni->n", Qf[r[good]], Cf[good]))
        return tuple(np.concatenate(x) for x in (out_rows, out_C, out_val))

    def _sparse_layout(self, curves: list) -> dict:
        """The sparse tables of ``curves`` stacked for :meth:`_sparse_bounds` (cached).

        Rows of one float32 matrix (., 9): every curve's points one after the other, then
        per open end (by curve) the slope inwards, then the exact ends; the end points and
        the next points are indices into the points (``end_rows``, ``next_rows``). Keyed
        by the curves' ids (they live in :attr:`_curves` as long as the set).
        """
        key = tuple(id(c) for c in curves)
        hit = self._sparse_cache.get(key)
        if hit is not None:
            return hit
        sp = [c.sparse for c in curves]
        sizes = np.array([len(x["R"]) for x in sp])
        n_ends = np.array([len(x["end"]) for x in sp])
        starts = np.r_[0, np.cumsum(sizes)[:-1]]
        ends = [x["slope"] for x in sp] + [x["E"] for x in sp]

        def column(name: str) -> np.ndarray:
            return np.concatenate([x[name] for x in sp]).astype(np.float32)[:, None]

        hit = {
            # float32 rows: the points, then per open end the slope inwards and the exact
            # end (its point and the next one are points: ``end_rows``, ``next_rows``)
            "rows32": np.vstack([x["R"] for x in sp] + ends).astype(np.float32),
            "pm32": np.maximum(column("pm"), np.float32(-_CUT)),
            "starts": starts,
            "end_rows": np.concatenate([x["end"] + o for x, o in zip(sp, starts, strict=True)]),
            "next_rows": np.concatenate([x["next"] + o for x, o in zip(sp, starts, strict=True)]),
            "L": int(sizes.sum()),
            "E": int(n_ends.sum()),
            "m_E": column("m_E"),
            "inv_4m_E": 1.0 / np.maximum(4.0 * column("m_E"), np.float32(1e-30)),
            "past_E": 4.0 * column("m_E") + np.float32(_F32_SLACK),
            "m_next": column("m_next"),
            "length": column("length"),
            "taylor": np.concatenate([x["K_next"] * x["length"] ** 2 / 2 for x in sp]).astype(
                np.float32
            )[:, None],
            "with_ends": np.flatnonzero(n_ends),
            "end_starts": np.r_[0, np.cumsum(n_ends)[:-1]][n_ends > 0],
            "E_rows": np.vstack([x["E"] for x in sp]),
        }
        self._sparse_cache[key] = hit
        return hit

    def _sparse_bounds(self, Qf: np.ndarray, curves: list, best: np.ndarray, U: np.ndarray) -> list:
        """Upper bounds (n, C) on ``trace(Q^T R)`` over each curve from their sparse tables.

        One product with the sparse points of every curve (:attr:`TwoAngleCurve.sparse`,
        stacked by :meth:`_sparse_layout`), by blocks of inputs: the largest trace plus
        margin over each curve's points, and past the end of an open arc the parabola top
        up to its exact end (where the trace rises to it, left to the exact end itself,
        which the caller offers). The bounds lower ``U`` (C, n) in place. Returns the exact
        ends that beat ``best`` (n,) by more than the tie, in full precision, as a list of
        ``(rows, e, traces)`` with ``e`` the rows of ``E_rows``.
        """
        lay = self._sparse_layout(curves)
        rows, pm, L, E = lay["rows32"], lay["pm32"], lay["L"], lay["E"]
        n = len(Qf)
        offers: list = []
        step = 2048
        spans = list(itertools.pairwise([*lay["starts"], L]))
        end_spans = list(
            zip(lay["with_ends"], itertools.pairwise([*lay["end_starts"], E]), strict=True)
        )
        B = np.empty((len(curves), step), np.float32)
        T_buf = np.empty((len(rows), step), np.float32)
        cols = max(8, (2 * _MNK - 1) // rows.size)  # products of fewer than 2^18 multiply-adds
        for s in range(0, n, step):
            m = min(step, n - s)
            Qt = Qf[s : s + m].T  # (9, m), a view
            Qt32 = Qt.astype(np.float32)
            T = T_buf[:, :m]  # (L + 2 E, m) float32
            for k in range(0, m, cols):  # below OpenBLAS' threading threshold
                np.matmul(rows, Qt32[:, k : k + cols], out=T[:, k : k + cols])
            G = T[:L]
            if E:
                fa = np.take(G, lay["end_rows"], axis=0)
                fb = np.take(G, lay["next_rows"], axis=0)
            G += pm
            for c, (a, b) in enumerate(spans):
                np.maximum.reduce(G[a:b], axis=0, out=B[c, :m])
            if E:
                g, fe = T[L : L + E], T[L + E :]
                # the interval inwards from the end: the smaller of its parabola bound
                # and the Taylor bound f0 + g s + K s^2 / 2 (convex: largest at an end)
                np.maximum(fb, fa, out=fb)
                fb += lay["m_next"]
                g *= lay["length"]
                g += lay["taylor"]
                np.maximum(g, 0.0, out=g)
                g += fa
                np.minimum(fb, g, out=fb)
                # past the end: the parabola top up to the exact end; where that is the
                # exact end itself (the trace rises to it by more than 4 m), no more than
                # the nearest exact end, which is offered: left out (lowered by _CUT)
                rise = fe - fa
                top = np.abs(rise)
                top *= lay["inv_4m_E"]
                np.subtract(1.0, top, out=top)
                np.maximum(top, 0.0, out=top)
                top *= top
                top *= lay["m_E"]
                top += np.maximum(fe, fa)  # the parabola top (:meth:`TwoAngleCurve._top`)
                top -= np.greater_equal(rise, lay["past_E"]) * np.float32(_CUT)
                np.maximum(fb, top, out=fb)
                for c, (a, b) in end_spans:
                    np.maximum(B[c, :m], fb[a:b].max(axis=0), out=B[c, :m])
                # the exact ends in full precision, where they beat the best candidate
                fe = _cols_matmul(lay["E_rows"], Qt)  # (E, m)
                win = np.flatnonzero(fe.max(axis=0) > best[s : s + m] + _TIE)
                if len(win):
                    e = np.argmax(fe[:, win], axis=0)
                    offers.append((s + win, e, fe[e, win]))
            Bm = B[:, :m]
            Bm += np.float32(_F32_SLACK)  # the float32 rounding of traces and margins (< 1e-6)
            np.minimum(U[:, s : s + m], Bm, out=U[:, s : s + m])
        return offers

    def _curve_candidates(self, Qf: np.ndarray, curves: list, best: np.ndarray, offer) -> None:
        """Offer the members of the curves that can beat ``best`` (n,) (a trace).

        ``curves`` holds ``(curve, ub)`` with ``ub`` (n,) a bound on the trace of its
        members, sharpened here by the sparse tables (:meth:`_sparse_bounds`; the exact
        ends of open arcs it leaves out are offered). Each input takes its curves in the
        order of their bounds (the first of equal ones first), as long as one can win by
        more than the tie: the coarse search (:meth:`TwoAngleCurve.scan`) and the
        refinement from its basins (:meth:`TwoAngleCurve.closest`) offer the curve's
        nearest member, or its best coarse point where the refinement does no better.
        """
        n = len(Qf)
        left = np.stack([u for _, u in curves])  # (C, n): bounds of the curves not taken yet
        ends = self._sparse_bounds(Qf, [c for c, _ in curves], best, left)
        E_rows = self._sparse_layout([c for c, _ in curves])["E_rows"]
        for rows, e, val in ends:  # the exact ends of open arcs are members
            offer(rows, E_rows[e], val)
        active = np.arange(n)
        for _ in range(len(curves)):
            sub = np.take(left, active, axis=1)
            face = np.zeros(len(active), np.intp)  # each input's next curve: the first best
            bound = sub[0].copy()
            for c in range(1, len(curves)):
                more = sub[c] > bound
                face[more] = c
                np.maximum(bound, sub[c], out=bound)
            keep = bound > best[active] + _TIE
            active, face = active[keep], face[keep]  # the others cannot win any more
            if len(active) == 0:
                break
            left[face, active] = -np.inf
            order = np.argsort(face, kind="stable")
            by_face = active[order]
            cuts = np.searchsorted(face[order], np.arange(len(curves) + 1))
            for c, (curve, _) in enumerate(curves):
                rows = by_face[cuts[c] : cuts[c + 1]]
                if len(rows) == 0:
                    continue
                Qr = np.take(Qf, rows, axis=0)
                j1, v1, j2, _ = curve.scan(Qr)
                C, val = curve.closest(Qr, (j1, j2))
                Cf = C.reshape(-1, 9)
                if len(self.w) > 2:  # on the curve: only the other parts can be violated
                    val[self._violation_t(self._angles_t(Cf)) > 1e-8] = -np.inf
                # the best coarse point is a member too (where the refinement does no better)
                coarse = np.flatnonzero(~(val > v1))
                Cf[coarse] = curve._R[curve._coarse[j1[coarse]]]
                val[coarse] = v1[coarse]
                offer(rows, Cf, val)

    # --- manifold API ---------------------------------------------------------------------

    def project(self, R: np.ndarray) -> np.ndarray:
        """Closest members (see the module docstring): (N, 3, 3) -> (N, 3, 3).

        Inputs already inside are returned unchanged; the others are projected
        together (every candidate generator is vectorised over the batch).
        """
        R = np.asarray(R, dtype=float)
        flat = np.ascontiguousarray(R.reshape(-1, 9))
        angles, cos, sin = self._angles_cs(flat, cs=not self.equal.all())
        lower = self._violation_t(angles)
        todo = np.flatnonzero(lower > _FEASIBLE)
        if len(todo) == len(flat):
            cs = None if cos is None else (cos, sin)
            return self._project_batch(flat, angles, lower, cs).reshape(R.shape)
        out = flat.reshape(-1, 3, 3).copy()
        if len(todo):
            cs = None if cos is None else (cos[:, todo], sin[:, todo])
            out[todo] = self._project_batch(flat[todo], angles[:, todo], lower[todo], cs)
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
