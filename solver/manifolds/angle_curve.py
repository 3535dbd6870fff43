"""The TwoAngle curve of thesis Table 2.5 sampled by arc length, and batched nearest points on it.

Members of ``{angle(w1, R b1) = t1}`` are ``R(phi1, phi2) = R_AA(w1, phi1) R_0 R_AA(b1, phi2)``
with ``R_0 b1`` on the cone of half-angle ``t1`` about ``w1`` (the OneAngle parametric
form). Writing ``R_AA(u, phi) = cos(phi) (I - u u^T) + sin(phi) [u]_x + u u^T`` gives
``R = sum_ij a_i b_j C_ij`` with ``a = (cos phi1, sin phi1, 1)``, ``b = (cos phi2, sin phi2,
1)`` and nine constant matrices ``C_ij``. So on this torus of parameters:

- the second part is the level set ``a^T M b = cos t2`` of a fixed bilinear form
  (``M_ij = w2 . C_ij b2``): the TwoAngle curve does not depend on the input;
- ``trace(Q^T R)`` (``= 1 + 2 cos`` of the geodesic distance to ``Q``) is linear in the
  point ``R`` of the curve, so its values on a table of curve points are one matrix
  product;
- the angular velocity is ``dphi1 w1 + dphi2 R b1``, so geodesic arc length has the
  constant metric ``[[1, cos t1], [cos t1, 1]]``.

:class:`TwoAngleCurve` traces the curve once (closed loops through the branch folds),
resamples it at uniform arc length with the rotations and their first two derivatives
along the curve, and finds the nearest member to every input of a batch without a loop
over inputs: the best point of a coarse subset of the table (one matrix product, argmax),
discrete Newton steps on the table using the stored derivatives, one continuous Newton
step and a Gauss-Newton return onto the curve in the torus parameters. Optionally only the
part of the curve inside other angle bands is kept (arcs with ends), for the MinMax sets;
a sparse subset of the table (:attr:`TwoAngleCurve.sparse`) with curvature margins then
bounds the trace over the whole curve cheaply, so that the sets skip curves that cannot
hold the nearest member.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable

import numpy as np

from cstr.solver.geometry.rotations import (
    any_perpendicular,
    axis_angle_matrix,
    minimal_rotation,
    normalize,
)

__all__ = ["TwoAngleCurve"]

_TRACE_SAMPLES = 2048  # phi1 samples when tracing the loops
_SPACING = 2 * np.pi / 1024  # rad: arc length between two table points
_MIN_POINTS = 64  # table points of the shortest loop
_COARSE = 32  # table points between two coarse points (the first, global search)
_TABLE_STEPS = 5  # discrete Newton steps on the table
_RETURN_STEPS = 2  # Gauss-Newton steps back onto the curve after a continuous step
_CAP = 16  # table points: largest discrete Newton step
_MNK = 1 << 17  # multiply-adds per block of a blocked product (one BLAS thread)
_BLOCK = 1 << 16  # entries per block of the coarse search (stays in cache)
_END_STEPS = (1, 2, 4, 8, 16)  # extra coarse points this far from the ends of open arcs
_REFINE_ROWS = 8192  # rows per block of the refinement (its arrays stay in cache)
_SMALL_TURN = 0.05  # rad: turns up to this use the series of cos and sin
_SPARSE_LOOP = 64  # table points between two points of the sparse table (:attr:`sparse`)
_SPARSE_ARC = 16  # the same on open arcs (short, and their ends are often nearest)


def _rotation_parts(u: np.ndarray) -> np.ndarray:
    """``(I - u u^T, [u]_x, u u^T)`` as (3, 3, 3): ``R_AA(u, phi) = [cos, sin, 1] . parts``."""
    x, y, z = u
    skew = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    W = np.outer(u, u)
    return np.stack([np.eye(3) - W, skew, W])


def _rows_matmul(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A @ B`` by blocks of rows.

    Small products (below OpenBLAS' threading threshold of 2^18 multiply-adds) stay on one
    BLAS thread, which on a shared 2-core machine is several
    times faster than the threaded large product.
    """
    out = np.empty((len(A), B.shape[1]))
    step = max(64, _MNK // B.size)
    for s in range(0, len(A), step):
        np.matmul(A[s : s + step], B, out=out[s : s + step])
    return out


def _wrap(x: np.ndarray) -> np.ndarray:
    return (x + np.pi) % (2 * np.pi) - np.pi


def _cols_matmul(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A @ B`` for a short ``A`` (p, q) and a wide ``B`` (q, n), by blocks of columns."""
    out = np.empty((A.shape[0], B.shape[1]), np.result_type(A, B))
    step = max(64, _MNK // A.size)
    for s in range(0, B.shape[1], step):
        np.matmul(A, B[:, s : s + step], out=out[:, s : s + step])
    return out


def _turn(c: np.ndarray, s: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``cos(phi + e), sin(phi + e)`` from ``c = cos phi``, ``s = sin phi`` (same shapes).

    Angle addition with the series of ``cos e`` and ``sin e``: up to ``e^3`` when every
    ``|e| <= 1e-5`` rad, up to ``e^9`` when every ``|e| <= 0.05`` rad (errors below 1e-19);
    larger turns call the trigonometric functions.
    """
    if len(e) == 0:
        return c, s
    e_max = float(np.max(np.abs(e)))
    e2 = e * e
    if e_max <= 1e-5:
        ce = 1.0 - 0.5 * e2
        se = e - e * e2 * (1 / 6)
    else:
        ce = 1.0 + e2 * (-1 / 2 + e2 * (1 / 24 + e2 * (-1 / 720 + e2 * (1 / 40320))))
        se = e * (1.0 + e2 * (-1 / 6 + e2 * (1 / 120 + e2 * (-1 / 5040 + e2 * (1 / 362880)))))
        if e_max > _SMALL_TURN:
            big = np.abs(e) > _SMALL_TURN
            ce[big], se[big] = np.cos(e[big]), np.sin(e[big])
    return c * ce - s * se, s * ce + c * se


class TwoAngleCurve:
    """``{R : angle(w1, R b1) = t1, angle(w2, R b2) = t2}`` as a table of points (see module).

    Args:
        w1, b1, t1: the first part (unit world and body directions, angle in rad).
        w2, b2, t2: the second part.
        keep: optional mask function ``(m, 3, 3), tol -> (m,)`` of admissible members (the
            other parts' bands, violated by at most ``tol`` rad; a default tolerance when
            omitted); the table then holds only the admissible arcs.
    """

    def __init__(
        self,
        w1: np.ndarray,
        b1: np.ndarray,
        t1: float,
        w2: np.ndarray,
        b2: np.ndarray,
        t2: float,
        keep: Callable[..., np.ndarray] | None = None,
    ) -> None:
        self.w1, self.b1 = normalize(np.asarray(w1, float)), normalize(np.asarray(b1, float))
        w2, b2 = normalize(np.asarray(w2, float)), normalize(np.asarray(b2, float))
        self.c1, self.c2 = float(np.cos(t1)), float(np.cos(t2))
        cone0 = axis_angle_matrix(any_perpendicular(self.w1), t1) @ self.w1
        R0 = minimal_rotation(self.b1, cone0)
        C = np.einsum("iab,bc,jcd->ijad", _rotation_parts(self.w1), R0, _rotation_parts(self.b1))
        self._C = np.ascontiguousarray(C.reshape(9, 9))  # row 3 i + j: C_ij flattened
        self._M = np.einsum("a,ijab,b->ij", w2, C, b2)
        # the residual a^T M b and its torus gradient are linear in a (x) b too: with
        # ab_3i+j = a_i b_j, d ab / d phi1 and d ab / d phi2 permute and negate its entries
        m = self._M.reshape(9)
        K = np.zeros((9, 3))
        K[:, 0] = m
        K[[0, 1, 2, 3, 4, 5], 1] = [m[3], m[4], m[5], -m[0], -m[1], -m[2]]
        K[[0, 1, 3, 4, 6, 7], 2] = [m[1], -m[0], m[4], -m[3], m[7], -m[6]]
        self._K_res_T = np.ascontiguousarray(K.T)  # (3, 9)
        s2 = max(1.0 - self.c1**2, 1e-12)
        self._G_inv = np.array([[1.0, -self.c1], [-self.c1, 1.0]]) / s2  # inverse metric
        self._keep = keep
        self._build(keep)

    # --- the torus parametrisation --------------------------------------------------------

    def rotations(self, phi: np.ndarray) -> np.ndarray:
        """Members at torus parameters ``phi`` (n, 2): (n, 3, 3)."""
        a = np.stack([np.cos(phi[:, 0]), np.sin(phi[:, 0]), np.ones(len(phi))], 1)
        b = np.stack([np.cos(phi[:, 1]), np.sin(phi[:, 1]), np.ones(len(phi))], 1)
        ab = (a[:, :, None] * b[:, None, :]).reshape(-1, 9)
        return _rows_matmul(ab, self._C).reshape(-1, 3, 3)

    def _residual(self, phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``a^T M b - cos t2`` (n,) and its gradient (n, 2) in the torus parameters."""
        c1, s1 = np.cos(phi[:, 0]), np.sin(phi[:, 0])
        c2, s2 = np.cos(phi[:, 1]), np.sin(phi[:, 1])
        M = self._M
        aM = c1[:, None] * M[0] + s1[:, None] * M[1] + M[2]  # (n, 3)
        daM = -s1[:, None] * M[0] + c1[:, None] * M[1]
        g = aM[:, 0] * c2 + aM[:, 1] * s2 + aM[:, 2] - self.c2
        g1 = daM[:, 0] * c2 + daM[:, 1] * s2 + daM[:, 2]
        g2 = -aM[:, 0] * s2 + aM[:, 1] * c2
        return g, np.stack([g1, g2], 1)

    def _speed(self, d: np.ndarray) -> np.ndarray:
        """Arc length (rad) of torus displacements ``d`` (n, 2) in the constant metric."""
        q = d[:, 0] ** 2 + d[:, 1] ** 2 + 2 * self.c1 * d[:, 0] * d[:, 1]
        return np.sqrt(np.maximum(q, 0.0))

    def _onto(self, phi: np.ndarray, steps: int) -> np.ndarray:
        """Gauss-Newton steps onto the level set, normal to it in the arc-length metric."""
        for _ in range(steps):
            g, grad = self._residual(phi)
            v = grad @ self._G_inv
            den = np.sum(grad * v, axis=1)
            phi = phi - (g / np.where(den > 1e-300, den, 1.0))[:, None] * v
        return phi

    # --- tracing and tabulation -----------------------------------------------------------

    def _branches(self, psi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The two ``phi2`` solutions at ``phi1 = psi``: ``(base, d, x)``, solutions ``base +- d``.

        ``x`` is the cosine argument (a solution exists where ``|x| <= 1``).
        """
        M = self._M
        a = np.stack([np.cos(psi), np.sin(psi), np.ones_like(psi)], -1)
        aM = a @ M
        rho = np.hypot(aM[..., 0], aM[..., 1])
        x = (self.c2 - aM[..., 2]) / np.where(rho > 1e-12, rho, 1e-12)
        x = np.where(rho > 1e-12, x, np.inf)
        base = np.arctan2(aM[..., 1], aM[..., 0])
        return base, np.arccos(np.clip(x, -1.0, 1.0)), x

    def _fold(self, inside: np.ndarray, outside: np.ndarray) -> np.ndarray:
        """Bisection for the branch folds ``|x| = 1`` between parameters inside/outside."""
        lo, hi = inside.copy(), outside.copy()
        for _ in range(50):
            mid = (lo + hi) / 2
            ok = np.abs(self._branches(mid)[2]) <= 1.0
            lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
        return lo

    def _loops(self) -> list[np.ndarray]:
        """Closed loops of the curve as ordered torus points (L, 2), ``phi1`` unwrapped."""
        P = _TRACE_SAMPLES
        psi = np.linspace(-np.pi, np.pi, P, endpoint=False)
        base, d, x = self._branches(psi)
        valid = np.abs(x) <= 1.0
        if valid.all():
            return [np.stack([psi, base + d], 1), np.stack([psi, base - d], 1)]
        if not valid.any():
            return []
        shift = int(np.argmin(valid))  # a parameter outside: runs do not wrap past it
        order = (np.arange(P) + shift) % P
        v = valid[order]
        starts = np.flatnonzero(v & ~np.roll(v, 1))
        ends = np.flatnonzero(v & ~np.roll(v, -1))
        h = 2 * np.pi / P
        psi_u = psi[order] + 2 * np.pi * (order < shift)  # increasing along ``order``
        fa = self._fold(psi_u[starts], psi_u[starts] - h)
        fb = self._fold(psi_u[ends], psi_u[ends] + h)
        ba = np.add(*self._branches(fa)[:2])  # at a fold both branches meet (d = 0 or pi)
        bb = np.add(*self._branches(fb)[:2])
        loops = []
        for s, e, pa, pb, qa, qb in zip(starts, ends, fa, fb, ba, bb, strict=True):
            run = order[s : e + 1]
            up = np.stack([psi_u[s : e + 1], base[run] + d[run]], 1)
            down = np.stack([psi_u[s : e + 1], base[run] - d[run]], 1)[::-1]
            loops.append(np.vstack([[[pa, qa]], up, [[pb, qb]], down]))
        return loops

    def _resample(self, pts: np.ndarray) -> tuple[np.ndarray, float]:
        """Points (m, 2) at uniform arc length along a closed loop, and the spacing."""
        pts = pts.copy()
        pts[:, 1] = np.unwrap(pts[:, 1])
        close = _wrap(pts[0] - pts[-1])
        ext = np.vstack([pts, pts[-1] + close])
        seg = np.diff(ext, axis=0)
        ds = self._speed(seg)
        s = np.concatenate([[0.0], np.cumsum(ds)])
        length = float(s[-1])
        m = max(_MIN_POINTS, int(np.ceil(length / _SPACING)))
        sk = np.arange(m) * (length / m)
        phi = np.stack([np.interp(sk, s, ext[:, 0]), np.interp(sk, s, ext[:, 1])], 1)
        return self._onto(phi, 5), length / m

    def _build(self, keep: Callable[..., np.ndarray] | None) -> None:
        arcs = []  # (phi, tangent, R and its first three derivatives, spacing, periodic)
        for loop in self._loops():
            phi, h = self._resample(self._resample(loop)[0])  # twice: even spacing after the
            # return onto the curve, where the traced points were sparse (near folds)
            if not np.isfinite(h) or h <= 0:
                continue
            _, grad = self._residual(phi)
            t = np.stack([-grad[:, 1], grad[:, 0]], 1)
            t /= np.maximum(self._speed(t), 1e-300)[:, None]
            fwd = _wrap(np.roll(phi, -1, axis=0) - np.roll(phi, 1, axis=0))
            t *= np.where(np.sum(t * fwd, axis=1) < 0, -1.0, 1.0)[:, None]
            R = self.rotations(phi)
            omega = t[:, :1] * self.w1 + t[:, 1:] * (R @ self.b1)  # unit angular velocity
            x, y, z = omega.T
            zero = np.zeros_like(x)
            skew = np.stack([zero, -z, y, z, zero, -x, -y, x, zero], 1).reshape(-1, 3, 3)
            R1 = (skew @ R).reshape(-1, 9)
            R2 = (np.roll(R1, -1, axis=0) - np.roll(R1, 1, axis=0)) / (2 * h)
            R3 = (np.roll(R2, -1, axis=0) - np.roll(R2, 1, axis=0)) / (2 * h)
            mask = np.ones(len(phi), bool) if keep is None else np.asarray(keep(R), bool)
            if mask.all():
                arcs.append((phi, t, R.reshape(-1, 9), R1, R2, R3, h, True))
                continue
            if not mask.any():
                continue
            shift = int(np.argmin(mask))
            order = (np.arange(len(mask)) + shift) % len(mask)
            v = mask[order]
            for s, e in zip(
                np.flatnonzero(v & ~np.roll(v, 1)), np.flatnonzero(v & ~np.roll(v, -1)), strict=True
            ):
                k = order[s : e + 1]
                arcs.append((phi[k], t[k], R.reshape(-1, 9)[k], R1[k], R2[k], R3[k], h, False))
        self.empty = not arcs
        if self.empty:
            return
        lens = np.array([len(a[0]) for a in arcs])
        offs = np.concatenate([[0], np.cumsum(lens)[:-1]])
        self._phi = np.vstack([a[0] for a in arcs])
        self._tan = np.vstack([a[1] for a in arcs])
        self._R = np.vstack([a[2] for a in arcs])
        self._R1 = np.vstack([a[3] for a in arcs])
        self._R2 = np.vstack([a[4] for a in arcs])
        self._R3 = np.vstack([a[5] for a in arcs])
        self._D = np.ascontiguousarray(np.hstack([self._R, self._R1, self._R2, self._R3]))
        self._D12 = np.ascontiguousarray(np.hstack([self._R1, self._R2]))  # (G, 18)
        # torus cosines, sines and unit tangents of the table points, one array each
        self._c1, self._c2 = (np.ascontiguousarray(x) for x in np.cos(self._phi).T)
        self._s1, self._s2 = (np.ascontiguousarray(x) for x in np.sin(self._phi).T)
        self._t1, self._t2 = (np.ascontiguousarray(x) for x in self._tan.T)
        self._h = np.concatenate([np.full(n, a[6]) for n, a in zip(lens, arcs, strict=True)])
        self._off = np.repeat(offs, lens)
        self._len = np.repeat(lens, lens)
        self._periodic = np.repeat([a[7] for a in arcs], lens)
        self._pos = np.arange(len(self._h)) - self._off
        coarse = (self._pos % _COARSE == 0) | (self._pos == self._len - 1)
        # near the ends of open arcs, coarse points at 1, 2, 4, ... table points from the
        # end: short intervals there give a sharp bound where a member is often nearest
        near_end = np.zeros_like(coarse)
        for d in _END_STEPS:
            near_end |= (self._pos == d) | (self._pos == self._len - 1 - d)
        coarse |= near_end & ~self._periodic
        self._coarse = np.flatnonzero(coarse)
        # each coarse point's neighbours along its arc (itself at the ends of an open arc)
        c = self._coarse
        same_prev = np.r_[False, self._off[c][1:] == self._off[c][:-1]]
        same_next = np.r_[self._off[c][1:] == self._off[c][:-1], False]
        col = np.arange(len(c))
        first = np.flatnonzero(~same_prev)
        last = np.flatnonzero(~same_next)
        arc_first = np.repeat(first, np.diff(np.r_[first, len(c)]))
        arc_last = np.repeat(last, np.diff(np.r_[first, len(c)]))
        wrap = self._periodic[c]
        self._coarse_prev = np.where(same_prev, col - 1, np.where(wrap, arc_last, col))
        self._coarse_next = np.where(same_next, col + 1, np.where(wrap, arc_first, col))
        self._coarse_ends = np.unique(np.r_[first, last])
        # the largest loss of a basin's best coarse point against the basin's maximum:
        # |d2 trace / ds2| <= |R''|_F |Q|_F over half a coarse spacing
        H = _COARSE * float(self._h.max())
        self.margin = float(np.sqrt(3.0) * np.linalg.norm(self._R2, axis=1).max() * H**2 / 8)
        self._coarse_R = np.ascontiguousarray(self._R[self._coarse].T)  # (9, Gc)
        # the same bound per coarse interval (to the next coarse point, empty at the end of
        # an open arc), for the bound on the whole curve in :meth:`scan`
        steps = (self._pos[c[self._coarse_next]] - self._pos[c]) % self._len[c]
        K = np.sqrt(3.0) * np.linalg.norm(self._R2, axis=1).max()
        self._interval_margin = K * (steps * self._h[c]) ** 2 / 8
        # the larger margin of the two intervals at each coarse point
        self._point_margin = np.maximum(
            self._interval_margin, self._interval_margin[self._coarse_prev]
        )
        # an open arc goes on for less than a table spacing past its end points (the next
        # table point is outside): its exact ends, by bisection along the curve, bound
        # the trace there like the coarse intervals (parabola through both points)
        ends = np.r_[first[~wrap[first]], last[~wrap[last]]]
        sign = np.r_[-np.ones(int(np.sum(~wrap[first]))), np.ones(int(np.sum(~wrap[last])))]
        self._end_cols = ends
        E, length = self._exact_ends(c[ends], sign, keep)
        self._end_E = np.ascontiguousarray(E.reshape(-1, 9).T)  # (9, E)
        self._end_margin = K * length**2 / 8
        self._K = K
        self.sparse = self._sparse_columns(c[ends], E.reshape(-1, 9), self._end_margin)

    def _sparse_columns(self, end_k: np.ndarray, end_E: np.ndarray, end_m: np.ndarray) -> dict:
        """A sparse table for a cheap upper bound on the trace over the whole curve.

        Points every :data:`_SPARSE_LOOP` table points on closed loops and every
        :data:`_SPARSE_ARC` on open arcs, and at the ends of every arc. Between two of them
        at distance ``H`` the trace stays below the larger of the two plus ``K H^2 / 8``,
        with ``K`` the bound on its second derivative over the interval (``sqrt(3)
        |R''|``, largest over the interval's table points and one more on each side; the
        global bound of :meth:`scan` is the largest of all): each point carries the larger
        margin of its two intervals (``pm``; ``-inf`` where it has none). The first and
        last intervals of an open arc are bounded from its ends instead: the smaller of
        that parabola bound and the Taylor bound ``f0 + g s + K s^2 / 2`` (``g`` the slope
        inwards; convex, so largest at one end of the interval); past the end, up to the
        exact end ``E`` (``end_k``: the end table points, ``end_E`` (E, 9) their exact
        ends, ``end_m`` the margins), the parabola top of :meth:`_top`.

        Returns:
            A dict: ``R`` (L, 9) the points, ``pm`` (L,) and per open end ``end`` / ``next``
            (indices into ``R``), ``slope`` (rows of ``dR/ds`` inwards, (e, 9)),
            ``length`` (rad), ``m_next`` / ``K_next`` (the interval's margin and curvature
            bound), ``E`` (e, 9) and ``m_E``.
        """
        # the curvature bound per interval: sqrt(3) |R''| largest over its table points and
        # one more on each side (the global bound of :meth:`scan` is the largest of all)
        r2 = np.sqrt(3.0) * np.linalg.norm(self._R2, axis=1)
        rows, pm = [], []
        keys = ("end", "next", "slope", "length", "m_next", "K_next", "E", "m_E")
        ends: dict = {key: [] for key in keys}
        # exact ends by (table point, direction): first points go back (-1), last on (+1)
        n_first = len(end_k) // 2
        exact = {(int(k), -1.0 if e < n_first else 1.0): e for e, k in enumerate(end_k)}
        for off in np.unique(self._off):
            n, h, periodic = int(self._len[off]), float(self._h[off]), bool(self._periodic[off])
            stride = _SPARSE_LOOP if periodic else _SPARSE_ARC
            pos = np.unique(np.r_[np.arange(0, n, stride), n - 1])
            base = len(rows)
            rows += list(off + pos)
            gaps = np.diff(pos).astype(float)  # intervals i: pos[i] .. pos[i + 1]
            seg = r2[off : off + n]
            K = np.array(
                [seg[max(a - 1, 0) : min(b + 2, n)].max() for a, b in itertools.pairwise(pos)]
            )
            m = K * (gaps * h) ** 2 / 8
            generic = np.ones(len(m), bool)
            if periodic:  # the wrap: pos[-1] = n - 1 .. pos[0] = 0
                k_wrap = max(seg[-2:].max(), seg[:2].max())
                K = np.r_[K, k_wrap]
                m = np.r_[m, k_wrap * h**2 / 8]
                generic = np.r_[generic, True]
            elif len(m):  # the first and last intervals: bounded from the ends
                generic[0] = generic[-1] = False
            p = np.full(len(pos), -np.inf)
            for i in np.flatnonzero(generic):
                a, b = i, (i + 1) % len(pos)
                p[a], p[b] = max(p[a], m[i]), max(p[b], m[i])
            pm += list(p)
            if periodic:
                continue
            last = len(pos) - 1
            for e, nx, sign in ((0, min(1, last), 1.0), (last, max(last - 1, 0), -1.0)):
                k = off + int(pos[e])
                ends["end"].append(base + e)
                ends["next"].append(base + nx)
                ends["slope"].append(sign * self._R1[k])
                gap = abs(float(pos[nx] - pos[e])) * h
                k_next = float(K[min(e, nx)]) if len(K) else float(seg.max())
                ends["length"].append(gap)
                ends["m_next"].append(k_next * gap**2 / 8)
                ends["K_next"].append(k_next)
                j = exact.get((k, -sign))
                ends["E"].append(self._R[k] if j is None else end_E[j])
                ends["m_E"].append(0.0 if j is None else float(end_m[j]))
        out = {key: np.array(v, dtype=float) for key, v in ends.items()}
        out["end"], out["next"] = out["end"].astype(np.intp), out["next"].astype(np.intp)
        out["slope"] = out["slope"].reshape(-1, 9)
        out["E"] = out["E"].reshape(-1, 9)
        out["R"] = self._R[np.array(rows, dtype=np.intp)]
        out["pm"] = np.array(pm)
        return out

    def _exact_ends(
        self,
        k: np.ndarray,
        sign: np.ndarray,
        keep: Callable[..., np.ndarray] | None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Last admissible members past the table points ``k`` in the directions ``sign``.

        Bisection (60 halvings) of the step along the curve from each end point of an open
        arc, within one table spacing, for the last step that ``keep`` admits with no
        tolerance (``keep(R, 0.0)``). Returns the members (E, 3, 3) and the arc lengths of
        the steps (E,).
        """
        if len(k) == 0 or keep is None:
            return np.zeros((0, 3, 3)), np.zeros(0)

        def at(step: np.ndarray) -> np.ndarray:
            phi = self._phi[k] + (sign * step)[:, None] * self._tan[k]
            return self.rotations(self._onto(phi, 3))

        lo, hi = np.zeros(len(k)), self._h[k].copy()
        for _ in range(60):
            mid = (lo + hi) / 2
            ok = np.asarray(keep(at(mid), 0.0), bool)
            lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
        return at(lo), lo

    # --- queries --------------------------------------------------------------------------

    def _move(self, k: np.ndarray, dk: np.ndarray) -> np.ndarray:
        pos = self._pos[k] + dk
        n = self._len[k]
        pos = np.where(self._periodic[k], pos % n, np.clip(pos, 0, n - 1))
        return self._off[k] + pos

    def _ab(self, c1: np.ndarray, s1: np.ndarray, c2: np.ndarray, s2: np.ndarray) -> np.ndarray:
        """``a (x) b`` (9, n) at torus points given by their cosines and sines (n,) each.

        ``a = (cos phi1, sin phi1, 1)``, ``b = (cos phi2, sin phi2, 1)``, row ``3 i + j`` is
        ``a_i b_j``: ``ab.T @ C`` are the members, ``K_res @ ab`` the level-set residual and
        its gradient (see ``__init__``).
        """
        ab = np.empty((9, len(c1)))
        np.multiply(c1, c2, out=ab[0])
        np.multiply(c1, s2, out=ab[1])
        ab[2] = c1
        np.multiply(s1, c2, out=ab[3])
        np.multiply(s1, s2, out=ab[4])
        ab[5] = s1
        ab[6] = c2
        ab[7] = s2
        ab[8] = 1.0
        return ab

    def _refine(self, Qf: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """From table points ``k`` (n,): Newton steps on the table, one along the curve.

        Discrete Newton steps move between table points (a row whose step rounds to zero
        stays where it is, so it leaves the loop); then one continuous step along the curve
        and the return onto it.

        The continuous step solves the cubic model ``f1 + f2 d + f3 d^2 / 2 = 0`` of the
        slope (``f = trace(Q^T R)``, ``f1, f2, f3`` its derivatives in arc length from the
        table) by one fixed-point update of the Newton step; from within half a table
        spacing ``h`` that leaves an error of order ``h^3`` in the arc length. The torus
        parameters move by angle addition from the tabulated cosines and sines
        (:func:`_turn`). Returns the members (n, 3, 3) and their ``trace(Q^T R)`` (n,); a
        step that does not beat its table point is not taken.
        """
        n = len(k)
        if n > _REFINE_ROWS:  # by blocks of rows that stay in cache
            parts = [
                self._refine(Qf[s : s + _REFINE_ROWS], k[s : s + _REFINE_ROWS])
                for s in range(0, n, _REFINE_ROWS)
            ]
            return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])
        k = np.array(k, dtype=np.intp)
        act = np.arange(n)
        ka, Qa = k, Qf
        for _ in range(_TABLE_STEPS):
            h = self._h[ka]
            f1, f2 = np.einsum("ni,nki->kn", Qa, np.take(self._D12, ka, axis=0).reshape(-1, 2, 9))
            cap = _CAP * h
            concave = f2 < -1e-12
            step = np.where(concave, -f1 / np.where(concave, f2, -1.0), np.sign(f1) * cap)
            dk = np.rint(np.clip(step, -cap, cap) / h).astype(np.intp)
            moved = np.flatnonzero(dk)
            if len(moved) == 0:
                break
            act, ka = act[moved], self._move(ka[moved], dk[moved])
            Qa = np.take(Qa, moved, axis=0)  # (np.take gathers rows faster than indexing)
            k[act] = ka
        h = self._h[k]
        D = np.take(self._D, k, axis=0).reshape(n, 4, 9)
        table, f1, f2, f3 = np.einsum("ni,nki->kn", Qf, D)
        concave = f2 < -1e-12
        f2s = np.where(concave, f2, -1.0)
        delta = np.where(concave, -f1 / f2s, 0.0)
        curv = f2s + 0.5 * f3 * delta
        bent = concave & (curv < -1e-12)
        delta = np.where(bent, -f1 / np.where(bent, curv, -1.0), 0.0)
        delta = np.clip(delta, -h, h)
        c1, s1 = _turn(self._c1[k], self._s1[k], delta * self._t1[k])
        c2, s2 = _turn(self._c2[k], self._s2[k], delta * self._t2[k])
        (i00, i01), (i10, i11) = self._G_inv.tolist()
        for _ in range(_RETURN_STEPS):  # Gauss-Newton onto the level set (as in _onto)
            g, g1, g2 = _cols_matmul(self._K_res_T, self._ab(c1, s1, c2, s2))
            g -= self.c2
            v1 = i00 * g1 + i01 * g2
            v2 = i10 * g1 + i11 * g2
            den = g1 * v1 + g2 * v2
            r = g / np.where(den > 1e-300, den, 1.0)
            c1, s1 = _turn(c1, s1, -r * v1)
            c2, s2 = _turn(c2, s2, -r * v2)
        Rf = _rows_matmul(self._ab(c1, s1, c2, s2).T, self._C)
        val = np.einsum("ni,ni->n", Qf, Rf)
        worse = val < table
        if self._keep is not None:  # a step past the end of an arc leaves the other bands
            pos = self._pos[k]
            ends = np.flatnonzero(~self._periodic[k] & ((pos == 0) | (pos == self._len[k] - 1)))
            worse[ends[~self._keep(Rf[ends].reshape(-1, 3, 3))]] = True
        Rf[worse] = self._R[k[worse]]
        return Rf.reshape(n, 3, 3), np.where(worse, table, val)

    def scan(
        self, Qf: np.ndarray, bound: bool = False
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
        """The coarse search: best coarse point and a second basin, by blocks of rows.

        For rotations ``Qf`` (n, 9) (flattened), ``trace(Q^T R)`` at every coarse point is
        one matrix product per block of rows small enough to stay in cache. Returns the
        best coarse column ``j1`` (n,), its trace ``v1`` (n,), ``j2`` (n,): the best other
        local maximum over the coarse points where it comes within :attr:`margin` of
        ``v1`` (a second basin of nearly the same depth), -1 elsewhere, and with
        ``bound`` an upper bound (n,) on the trace over the whole curve (else None).

        The bound: between two coarse points at distance ``H`` with traces ``fa >= fb``
        and ``|f''| <= K``, ``f`` stays below the parabola of curvature ``-K`` through
        both, whose top is ``fa + m (1 - (fa - fb) / 4 m)^2`` with ``m = K H^2 / 8`` when
        ``fa - fb <= 4 m``, else ``fa``; that is taken on the two intervals of the best
        coarse point, and ``fa + m`` on the others (:meth:`_bound`), and between the end
        point of an open arc and its exact end (:meth:`_exact_ends`, less than a table
        spacing further).
        """
        n = len(Qf)
        gc = len(self._coarse)
        j1 = np.empty(n, np.intp)
        v1 = np.empty(n)
        j2 = np.full(n, -1, np.intp)
        ub = np.empty(n) if bound else None
        block = max(64, _BLOCK // gc)
        prev, nxt, ends = self._coarse_prev, self._coarse_next, self._coarse_ends
        for start in range(0, n, block):
            tr = _rows_matmul(Qf[start : start + block], self._coarse_R)  # (m, Gc)
            m = len(tr)
            rows = np.arange(m)
            j = np.argmax(tr, axis=1)
            # single entries through the flat view (faster than tr[rows, j]); the largest
            # of a row by argmax (faster than max along short rows)
            flat = tr.reshape(-1)
            at = rows * gc
            v = flat[at + j]
            j1[start : start + m] = j
            v1[start : start + m] = v
            if gc < 3:
                if bound:
                    ub[start : start + m] = np.inf
                continue
            # a second basin matters only where another coarse point comes within the
            # margin (other than the best one's neighbours, which are on its own slopes)
            jp, jn = prev[j], nxt[j]
            vp, vn = flat[at + jp], flat[at + jn]
            if bound and len(self._end_cols):
                tr_ends = tr[:, self._end_cols]
            flat[at + j] = -np.inf
            flat[at + jp] = -np.inf
            flat[at + jn] = -np.inf
            second = flat[at + np.argmax(tr, axis=1)]
            if bound:  # elsewhere, the largest trace plus the margin of its intervals
                tr += self._point_margin
                self._bound(v, vp, vn, np.max(tr, axis=1), j, jp, ub[start : start + m])
                tr -= self._point_margin
                if len(self._end_cols):
                    fe = _rows_matmul(Qf[start : start + block], self._end_E)  # (m, E)
                    fa, fb = np.maximum(fe, tr_ends), np.minimum(fe, tr_ends)
                    top = self._top(fa, fb, self._end_margin).max(axis=1)
                    np.maximum(ub[start : start + m], top, out=ub[start : start + m])
            sub = np.flatnonzero(second >= v - self.margin)
            if len(sub) == 0:
                continue
            ts = tr[sub]
            r = np.arange(len(sub))
            ts[r, j[sub]] = v[sub]
            ts[r, jp[sub]] = vp[sub]
            ts[r, jn[sub]] = vn[sub]
            # the other local maxima: neighbours along an arc are the next columns, except
            # at the ends of arcs (their neighbours are read through the stored indices)
            up = ts[:, 1:] > ts[:, :-1]
            peak = np.empty(ts.shape, bool)
            peak[:, 1:-1] = up[:, :-1] & ~up[:, 1:]  # up before, not up after
            peak[:, ends] = (ts[:, ends] >= ts[:, prev[ends]]) & (ts[:, ends] >= ts[:, nxt[ends]])
            score = np.where(peak, ts, -np.inf)
            score[r, j[sub]] = -np.inf
            jj = np.argmax(score, axis=1)
            ok = score[r, jj] >= v[sub] - self.margin
            j2[start + sub[ok]] = jj[ok]
        return j1, v1, j2, ub

    @staticmethod
    def _top(fa: np.ndarray, fb: np.ndarray, m: np.ndarray) -> np.ndarray:
        """Top of the parabola of curvature ``-8 m / H^2`` through traces ``fa >= fb``."""
        x = 1.0 - (fa - fb) / np.maximum(4.0 * m, 1e-300)
        return fa + m * np.maximum(x, 0.0) ** 2

    def _bound(
        self,
        v: np.ndarray,
        vp: np.ndarray,
        vn: np.ndarray,
        second: np.ndarray,
        j: np.ndarray,
        jp: np.ndarray,
        out: np.ndarray,
    ) -> None:
        """Bound (see :meth:`scan`) from the best coarse trace ``v`` at columns ``j``.

        ``vp, vn`` are the traces at the previous and next coarse points ``jp`` and
        ``j``'s next, ``second`` the largest of trace plus the margin of its intervals
        elsewhere; written to ``out``.
        """
        im, top = self._interval_margin, self._top
        np.maximum(top(v, vp, im[jp]), top(v, vn, im[j]), out=out)
        np.maximum(out, np.maximum(vp + im[jp], vn + im[j]), out=out)
        np.maximum(out, second, out=out)

    def closest(
        self, Qf: np.ndarray, scanned: tuple[np.ndarray, np.ndarray] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Nearest members to flattened rotations ``Qf`` (n, 9), the table not empty.

        The best coarse point of :meth:`scan` (or ``scanned``: its ``j1, j2`` for these
        rows) is refined by :meth:`_refine`, and so is the second basin where there is one;
        the better result is kept. Returns the members (n, 3, 3) and ``trace(Q^T R)`` (n,).
        """
        j1, j2 = self.scan(Qf)[::2] if scanned is None else scanned
        R, val = self._refine(Qf, self._coarse[j1])
        again = np.flatnonzero(j2 >= 0)
        if len(again):
            R2, val2 = self._refine(np.take(Qf, again, axis=0), self._coarse[j2[again]])
            better = val2 > val[again]
            R[again[better]] = R2[better]
            val[again[better]] = val2[better]
        return R, val

    def nearest(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Members of the (kept part of the) curve nearest to rotations ``Q`` (n, 3, 3).

        See :meth:`closest`. Returns ``(R (n, 3, 3), found (n,))``; ``found`` is False (and
        ``R`` NaN) when the table is empty.
        """
        n = len(Q)
        if self.empty:
            return np.full((n, 3, 3), np.nan), np.zeros(n, bool)
        R, _ = self.closest(np.ascontiguousarray(np.reshape(Q, (n, 9)), dtype=float))
        return R, np.ones(n, bool)
