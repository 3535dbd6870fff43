"""Vectorised pieces of the mixed (non-separable) projection (thesis Table 2.1, Fig. 4.5).

On a mixed manifold the anchor's translation set depends on the rotation.
The projection minimises ``weight * angle(R, R0) + dist(u0, M_u(R))`` over
the rotation manifold; for a one-parameter rotation manifold that is a
search over one angle ``phi``. This module supplies

- :class:`CylinderBandFamily`: ``M_u(R)`` for constraint sets made only of
  distance bands from parallel axes and slabs along them (the cup grasp of
  thesis Fig. 4.5), evaluated for a whole batch of rotations at once: for
  rotation ``R`` every band is a thick cylinder about the axis through
  ``p_i + R v_i`` (``v_i`` the body offset from the constrained point to
  the anchor), so ``M_u(R)`` is a :class:`~.bounded.CylinderIntersection`
  whose axes move with ``R``;
- :func:`minimise_on_circle`: the search itself, a uniform grid over
  ``phi`` followed by zoom rounds around the best value, each round one
  vectorised evaluation.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

__all__ = ["CylinderBandFamily", "minimise_on_circle"]

_SLACK = 1e-12  # m: slack on the annulus bounds when testing candidates (as CylinderIntersection)
_GRID = 72  # uniform phi values of the first pass (5 degree spacing)
_ZOOM = 65  # phi values per zoom round (each round narrows the bracket 32 times)
_PHI_TOL = 1e-8  # rad: stop zooming when the bracket half-width is below this


class CylinderBandFamily:
    """The anchor's set ``M_u(R)``: thick cylinders about moving parallel axes, axial bounds.

    Args:
        a: (3,) unit common axis direction (world).
        points: (k, 3) a point on each band's axis (world) for ``R = I``, before the offset.
        offsets: (k, 3) body vectors ``v_i``: for rotation ``R`` band ``i``'s axis
            passes through ``points[i] + R v_i``.
        r_min: (k,) inner radii (0 for solid).
        r_max: (k,) outer radii (may be inf).
        axial: ``(lo, hi, v)`` triples: ``lo + a . R v <= a . x <= hi + a . R v``.
    """

    def __init__(
        self,
        a: np.ndarray,
        points: np.ndarray,
        offsets: np.ndarray,
        r_min: np.ndarray,
        r_max: np.ndarray,
        axial: list[tuple[float, float, np.ndarray]],
    ) -> None:
        self.a = np.asarray(a, dtype=float)
        P = np.asarray(points, dtype=float).reshape(-1, 3)
        self.points = P - np.outer(P @ self.a, self.a)  # the axial part only shifts bounds
        self.offsets = np.asarray(offsets, dtype=float).reshape(-1, 3)
        self.r_min = np.asarray(r_min, dtype=float)
        self.r_max = np.asarray(r_max, dtype=float)
        self.axial_lo = np.array([lo for lo, _, _ in axial] + [-math.inf])
        self.axial_hi = np.array([hi for _, hi, _ in axial] + [math.inf])
        self.axial_v = np.array([v for _, _, v in axial] + [np.zeros(3)]).reshape(-1, 3)
        circle_of, radius = [], []
        for i, (lo, hi) in enumerate(zip(self.r_min, self.r_max, strict=True)):
            if lo > 0:
                circle_of.append(i)
                radius.append(float(lo))
            if math.isfinite(hi):
                circle_of.append(i)
                radius.append(float(hi))
        self._circle_of = np.array(circle_of, dtype=int)
        self._radius = np.array(radius)
        pairs = [(i, j) for i in range(len(radius)) for j in range(i + 1, len(radius))]
        pairs = [(i, j) for i, j in pairs if circle_of[i] != circle_of[j]]  # concentric: none
        self._pi = np.array([i for i, _ in pairs], dtype=int)
        self._pj = np.array([j for _, j in pairs], dtype=int)
        self._offsets_t = np.ascontiguousarray(self.offsets.T)
        self._axial_v_t = np.ascontiguousarray(self.axial_v.T)
        e1 = _perpendicular(self.a)
        self._frame = (e1, np.cross(self.a, e1), self.a)  # right-handed: a x e1 = e2
        self._px, self._py = self.points @ e1, self.points @ self._frame[1]
        # squared bounds with the slack of CylinderIntersection (|d| within r +- 1e-12)
        self._lo2 = np.maximum(self.r_min - _SLACK, 0.0) ** 2
        self._hi2 = (self.r_max + _SLACK) ** 2

    def project(self, R: np.ndarray, u0: np.ndarray) -> np.ndarray:
        """Nearest point of ``M_u(R)`` to ``u0`` (3,) for each rotation ``R`` (B, 3, 3): (B, 3).

        The same candidates as :meth:`CylinderIntersection.project` (the input,
        radial projections on every boundary circle, crossings of two circles),
        for every rotation at once; NaN where ``M_u(R)`` is empty.
        """
        e1, e2, a = self._frame
        B = len(R)
        # everything in the plane normal to a, in coordinates along (e1, e2): one array
        # per coordinate, so every step is an elementwise operation on (B, ...) arrays
        cx = self._px + e1 @ R @ self._offsets_t  # (B, k) axis points
        cy = self._py + e2 @ R @ self._offsets_t
        qx, qy, s0 = float(u0 @ e1), float(u0 @ e2), float(u0 @ a)
        shift = a @ R @ self._axial_v_t  # (B, m): a . R v_j
        s_lo = np.max(self.axial_lo + shift, axis=1)
        s_hi = np.min(self.axial_hi + shift, axis=1)
        X = [np.full((B, 1), qx)]
        Y = [np.full((B, 1), qy)]
        if len(self._radius):
            ccx, ccy = cx[:, self._circle_of], cy[:, self._circle_of]  # (B, m) circle centres
            rx, ry = qx - ccx, qy - ccy
            n = np.sqrt(rx * rx + ry * ry)
            deg = n <= 1e-12  # the input on an axis: any boundary point is nearest
            n = np.where(deg, 1.0, n)
            ux, uy = np.where(deg, 1.0, rx / n), np.where(deg, 0.0, ry / n)
            X.append(ccx + self._radius * ux)
            Y.append(ccy + self._radius * uy)
        if len(self._pi):
            x1, y1 = ccx[:, self._pi], ccy[:, self._pi]
            dx, dy = ccx[:, self._pj] - x1, ccy[:, self._pj] - y1
            r1, r2 = self._radius[self._pi], self._radius[self._pj]
            dist = np.sqrt(dx * dx + dy * dy)
            ok = (dist > 1e-12) & (dist <= r1 + r2) & (dist >= np.abs(r1 - r2))
            dist = np.where(ok, dist, 1.0)
            along = (dist * dist + (r1 * r1 - r2 * r2)) / (2 * dist)
            h = np.sqrt(np.maximum(r1 * r1 - along * along, 0.0)) + np.where(ok, 0.0, np.nan)
            ex, ey = dx / dist, dy / dist  # a x e = (-ey, ex) in the (e1, e2) plane
            mx, my = x1 + along * ex, y1 + along * ey
            X += [mx - h * ey, mx + h * ey]
            Y += [my + h * ex, my - h * ex]
        X, Y = np.concatenate(X, axis=1), np.concatenate(Y, axis=1)  # (B, n_cand)
        inside = np.ones(X.shape, dtype=bool)
        for i in range(len(self._lo2)):  # squared distance of every candidate to axis i
            gx, gy = X - cx[:, i, None], Y - cy[:, i, None]
            dd = gx * gx + gy * gy
            inside &= (dd >= self._lo2[i]) & (dd <= self._hi2[i])
        gx, gy = X - qx, Y - qy
        cost = np.where(inside, gx * gx + gy * gy, np.inf)
        k = np.argmin(cost, axis=1)
        rows = np.arange(B)
        bx, by = X[rows, k], Y[rows, k]
        s = np.clip(s0, s_lo, s_hi)
        out = bx[:, None] * e1 + by[:, None] * e2 + s[:, None] * a
        empty = ~np.isfinite(cost[rows, k]) | (s_lo > s_hi + _SLACK)
        out[empty] = np.nan
        return out


def _angle_to(R: np.ndarray, R0: np.ndarray) -> np.ndarray:
    """Geodesic angles (B,) of ``R R0^T``: ``atan2(sin, cos)`` from its skew part and trace."""
    M = R @ R0.T
    sx = M[:, 2, 1] - M[:, 1, 2]
    sy = M[:, 0, 2] - M[:, 2, 0]
    sz = M[:, 1, 0] - M[:, 0, 1]
    trace = M[:, 0, 0] + M[:, 1, 1] + M[:, 2, 2]
    return np.arctan2(0.5 * np.sqrt(sx * sx + sy * sy + sz * sz), 0.5 * (trace - 1.0))


def _perpendicular(a: np.ndarray) -> np.ndarray:
    e = np.eye(3)[int(np.argmin(np.abs(a)))]
    p = np.cross(a, e)
    return p / np.linalg.norm(p)


def minimise_on_circle(
    rotation_at: Callable[[np.ndarray], np.ndarray],
    anchors_at: Callable[[np.ndarray], np.ndarray],
    R0: np.ndarray,
    u0: np.ndarray,
    weight: float,
) -> tuple[np.ndarray, np.ndarray] | None:
    """Minimise ``weight * angle(R(phi), R0) + |u(phi) - u0|`` over ``phi`` in [-pi, pi].

    Args:
        rotation_at: ``phi`` (B,) -> (B, 3, 3) member rotations.
        anchors_at: (B, 3, 3) rotations -> (B, 3) nearest anchors (NaN: no room).
        R0: (3, 3) rotation of the input pose.
        u0: (3,) anchor of the input pose.
        weight: metres per radian.

    Returns:
        ``(R, u)`` of the best pose found, or None if every rotation leaves no room.
        A grid of 72 values finds the best basin; zoom rounds of 65 values around
        the best one narrow it 32 times each, to 1e-8 rad.
    """

    def cost(phi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        R = rotation_at(phi)
        u = anchors_at(R)
        gap = u - u0
        val = weight * _angle_to(R, R0) + np.sqrt(np.sum(gap * gap, axis=1))
        return np.where(np.isfinite(val), val, np.inf), R, u

    phi = np.linspace(-np.pi, np.pi, _GRID, endpoint=False)
    val, R, u = cost(phi)
    k = int(np.argmin(val))
    if not math.isfinite(val[k]):
        return None
    best = (val[k], phi[k], R[k], u[k])
    half = 2 * np.pi / _GRID
    while half > _PHI_TOL:
        phi = best[1] + np.linspace(-half, half, _ZOOM)
        val, R, u = cost(phi)
        k = int(np.argmin(val))
        if val[k] <= best[0]:
            best = (val[k], phi[k], R[k], u[k])
        half *= 2 / (_ZOOM - 1)
    return best[2], best[3]
