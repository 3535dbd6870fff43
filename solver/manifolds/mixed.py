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
- :func:`minimise_on_circle`: the general search, a uniform grid over
  ``phi`` followed by zoom rounds around the best value, each round one
  vectorised evaluation;
- :class:`CoaxialBands`: the exact shortcut when every band is about the same
  axis line and the free rotation turns about that axis (the cup grasp):
  turning the object turns its whole anchor set, so the cost is a closed-form
  function of the turning angle (an axial term and the distance from a point
  moving on a circle to one fixed intersection of annuli). One pose is solved
  in floats piece by piece with lower bounds, a batch on a grid with a
  branch-and-bound certificate; both are tested against each other and
  against :func:`minimise_on_circle`. :meth:`CylinderBandFamily.coaxial`
  detects the symmetry (None when it does not hold: the general search stays).

The weight is the caller's (``MIXED_ROTATION_WEIGHT``, 0.1 m/rad, for the
exact solver): the projection minimises ``weight * angle + anchor distance``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from functools import cached_property, partial
from typing import TYPE_CHECKING

import numpy as np

from cstr.solver.geometry import vec3 as v3

if TYPE_CHECKING:
    from cstr.solver.manifolds.rotation import RotationManifold
    from cstr.solver.manifolds.translation import TranslationManifold

__all__ = ["CoaxialBands", "CylinderBandFamily", "minimise_on_circle"]

_SLACK = 1e-12  # m: slack on the annulus bounds when testing candidates (as CylinderIntersection)
_GRID = 72  # uniform phi values of the first pass (5 degree spacing)
_ZOOM = 65  # phi values per zoom round (each round narrows the bracket 32 times)
_PHI_TOL = 1e-8  # rad: stop zooming when the bracket half-width is below this
_SYM_TOL = 1e-12  # m and matrix entries: the coaxial symmetry test (CoaxialBands.detect)
_FAST_GRID = 64  # CoaxialBands: grid values of the turning angle (5.6 degree spacing)
_BASINS = 3  # CoaxialBands: grid local minima refined per pose
_REFINE_MAX = 60  # CoaxialBands: regula falsi steps at most (stops at _PHI_TOL)
_COST_TOL = 1e-10  # m: a cell that cannot beat the best by more than this is not searched
_BISECT_LEVELS = 40  # CoaxialBands certificate: bisection levels at most
_BISECT_CELLS = 256  # CoaxialBands certificate: cells kept per level at most
_SCALAR_POSES = 4  # CoaxialBands: batches up to this size go pose by pose in floats
_PIECE_STEP = 0.5  # rad: CoaxialBands, one pose: sample spacing along a piece's interval
_SAME_POINT = 1e-7  # m: arc end points closer than this are one vertex
_BATCH_CHUNK = 4096  # CoaxialBands.project: poses per block (bounds the (poses, 64, arcs) arrays)
# CoaxialBands state used only by the batched search, built from the floats on first use
_COAXIAL_ARRAYS = frozenset(
    {"_mx", "_my", "_lo2", "_hi2", "_skew", "_cx", "_cy", "_cr", "_arcs", "_arc_half"}
)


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
        self.r_min = np.asarray(r_min, dtype=float).reshape(-1)
        self.r_max = np.asarray(r_max, dtype=float).reshape(-1)
        self._axial = [(float(lo), float(hi), np.asarray(v, dtype=float)) for lo, hi, v in axial]
        self._batch_ready = False

    @property
    def axial_lo(self) -> np.ndarray:
        """(m + 1,) lower axial bounds, the last one -inf (no bound)."""
        return np.array([lo for lo, _, _ in self._axial] + [-math.inf])

    @property
    def axial_hi(self) -> np.ndarray:
        """(m + 1,) upper axial bounds, the last one +inf (no bound)."""
        return np.array([hi for _, hi, _ in self._axial] + [math.inf])

    @property
    def axial_v(self) -> np.ndarray:
        """(m + 1, 3) body offsets of the axial bounds (the last one zero)."""
        return np.array([v for _, _, v in self._axial] + [np.zeros(3)]).reshape(-1, 3)

    @cached_property
    def _floats(self) -> dict:
        """The family as floats for :class:`CoaxialBands` (no numpy on the one-pose path).

        ``frame``: ``(e1, e2, a)`` right-handed (``a x e1 = e2``); ``px``, ``py``: the
        axis points along ``e1``, ``e2``; ``offsets``; ``r_min``, ``r_max``; ``axial``:
        ``(lo, hi, v)`` with the unbounded sentinel last.
        """
        a = self.a.tolist()
        e1 = _perpendicular_1(a)
        e2 = [a[1] * e1[2] - a[2] * e1[1], a[2] * e1[0] - a[0] * e1[2],
              a[0] * e1[1] - a[1] * e1[0]]
        pts = self.points.tolist()
        return {
            "frame": (e1, e2, a),
            "px": [p[0] * e1[0] + p[1] * e1[1] + p[2] * e1[2] for p in pts],
            "py": [p[0] * e2[0] + p[1] * e2[1] + p[2] * e2[2] for p in pts],
            "offsets": self.offsets.tolist(),
            "r_min": self.r_min.tolist(),
            "r_max": self.r_max.tolist(),
            "axial": [(lo, hi, v.tolist()) for lo, hi, v in self._axial]
            + [(-math.inf, math.inf, [0.0, 0.0, 0.0])],
        }

    def _prepare_batch(self) -> None:
        """The arrays of :meth:`project` (built on its first call only)."""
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
        self._axial_lo, self._axial_hi = self.axial_lo, self.axial_hi
        self._axial_v_t = np.ascontiguousarray(self.axial_v.T)
        e1, e2, a = (np.array(v) for v in self._floats["frame"])
        self._frame = (e1, e2, a)
        self._px, self._py = self.points @ e1, self.points @ e2
        # squared bounds with the slack of CylinderIntersection (|d| within r +- 1e-12)
        self._lo2 = np.maximum(self.r_min - _SLACK, 0.0) ** 2
        self._hi2 = (self.r_max + _SLACK) ** 2
        self._batch_ready = True

    def coaxial(self, rotation: RotationManifold, weight: float) -> CoaxialBands | None:
        """:meth:`CoaxialBands.detect` for this family and ``rotation``, built once per pair."""
        cache = self.__dict__.setdefault("_coaxial_cache", {})
        key = (id(rotation), float(weight))
        if key not in cache:  # the manifold is kept with its entry, so its id stays unique
            from cstr.solver.manifolds.rotation import OneParallel

            member = None
            if type(rotation) is OneParallel:  # R(phi) = Rot_w(phi) R_0, R_0 b = w
                w, b = tuple(rotation.w.tolist()), tuple(rotation.b.tolist())
                member = (w, v3.minimal_rotation(b, w))
            cache[key] = (
                rotation, CoaxialBands.detect(self, rotation.rotation_at, weight, member)
            )
        return cache[key][1]

    def project(self, R: np.ndarray, u0: np.ndarray) -> np.ndarray:
        """Nearest point of ``M_u(R)`` to ``u0`` (3,) for each rotation ``R`` (B, 3, 3): (B, 3).

        The same candidates as :meth:`CylinderIntersection.project` (the input,
        radial projections on every boundary circle, crossings of two circles),
        for every rotation at once; NaN where ``M_u(R)`` is empty.
        """
        if not self._batch_ready:
            self._prepare_batch()
        e1, e2, a = self._frame
        B = len(R)
        # everything in the plane normal to a, in coordinates along (e1, e2): one array
        # per coordinate, so every step is an elementwise operation on (B, ...) arrays
        cx = self._px + e1 @ R @ self._offsets_t  # (B, k) axis points
        cy = self._py + e2 @ R @ self._offsets_t
        qx, qy, s0 = float(u0 @ e1), float(u0 @ e2), float(u0 @ a)
        shift = a @ R @ self._axial_v_t  # (B, m): a . R v_j
        s_lo = np.max(self._axial_lo + shift, axis=1)
        s_hi = np.min(self._axial_hi + shift, axis=1)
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


def _perpendicular_1(a: list[float]) -> list[float]:
    """A unit vector normal to ``a`` (3 floats): ``a`` crossed with its smallest axis."""
    k = min(range(3), key=lambda i: abs(a[i]))  # the first of equal ones, as np.argmin
    e = [0.0, 0.0, 0.0]
    e[k] = 1.0
    p = [a[1] * e[2] - a[2] * e[1], a[2] * e[0] - a[0] * e[2], a[0] * e[1] - a[1] * e[0]]
    n = math.sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2])
    return [p[0] / n, p[1] / n, p[2] / n]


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


class CoaxialBands:
    """Mixed projection when the free rotation turns about the bands' common axis.

    Holds when every band's axis is the same line (in the plane normal to
    ``a``, one centre ``c``) and the member rotations are ``R(t) = Rot_a(t)
    R_0``: turning the object by ``t`` about ``a`` then turns its whole anchor
    set about that line, ``M_u(R(t)) = Rot_a(t) M_u(R_0)`` (the axial bounds
    ``a . R v`` do not change). The distance from ``u0`` to ``M_u(R(t))`` is
    that from ``Rot_a(-t) u0`` to the fixed set ``M_u(R_0)``: an axial part
    ``delta`` (clamping ``a . u0``) and a planar part ``d(t)``, the distance from
    a point turning on a circle of radius ``rho = |u0 - c|`` (in the plane) to
    a fixed intersection of annuli ``S``. The cost of thesis Fig. 4.5's mixed
    projection (weight ``w`` m/rad) is then

        ``f(t) = w theta(t) + sqrt(delta^2 + d(t)^2)``,
        ``cos theta(t) = alpha + beta cos(t - t0)``

    (``theta`` the geodesic angle to the input rotation, in closed form from
    ``trace(Rot_a(t) R_0 R0^T)``). Its global minimum is among:

    - ``t0`` itself when ``Rot_a(-t0) u0`` is in ``S`` (the rotation's own
      projection admits the anchor: nothing else can cost less);
    - the points where the circle of radius ``rho`` enters ``S`` (crossings with
      the boundary circles that lie in ``S``; there ``d = 0``, exact);
    - the stationary points of ``f`` outside ``S``.

    ``d`` is the distance to the boundary arcs of ``S`` (each boundary circle
    cut at its crossings with the others, the pieces inside every other
    annulus kept), computed once per manifold. A batch (:meth:`project`) is
    searched on a grid of 64 values of ``t`` centred on ``t0``; the three lowest
    grid minima are refined by regula falsi (Illinois) on ``f'`` in closed form
    (``d d' = P_x y* - P_y x*``, ``x*`` the nearest point of ``S``). Every other
    grid cell whose lower bound is below the best cost (``w theta`` at its point
    nearest ``t0`` plus a bound on ``d`` from the arcs, see :meth:`_bound`) is
    searched by branch and bound (bisection down to that bound), so a narrow
    basin between grid values is not missed. One pose (:meth:`project_one`) is
    searched piece by piece in floats instead (same minimum, tested).

    Build with :meth:`detect`, which returns None when the symmetry does not
    hold (then the caller keeps the general search :func:`minimise_on_circle`).
    """

    def __init__(
        self, family: CylinderBandFamily, R_zero: np.ndarray | list, weight: float
    ) -> None:
        fl = family._floats
        e1, e2, a = fl["frame"]
        self._frame_1 = [e1, e2, a]
        self.weight = float(weight)
        z = np.asarray(R_zero, dtype=float).tolist()
        self._rz = z
        self.centre = (fl["px"][0], fl["py"][0])
        zt = list(zip(*z, strict=True))  # zt[k]: column k of R_0

        (z0, z1, z2), (z3, z4, z5), (z6, z7, z8) = z
        frame = (e1, e2, a)

        def turned(v: list[float]) -> tuple[float, float, float]:  # R_0 v along e1, e2, a
            v0, v1, v2 = v
            x0 = z0 * v0 + z1 * v1 + z2 * v2
            x1 = z3 * v0 + z4 * v1 + z5 * v2
            x2 = z6 * v0 + z7 * v1 + z8 * v2
            # sum()'s order from its start 0 (0.0 + t: a -0.0 becomes 0.0 as in sum())
            return tuple([0.0 + e[0] * x0 + e[1] * x1 + e[2] * x2 for e in frame])

        moved = [turned(v) for v in fl["offsets"]]
        self._mx_1, self._my_1 = [m[0] for m in moved], [m[1] for m in moved]
        shifts = [(lo, hi, turned(v)[2]) for lo, hi, v in fl["axial"]]  # a . R_0 v
        self.s_lo = max(lo + sh for lo, _, sh in shifts)
        self.s_hi = min(hi + sh for _, hi, sh in shifts)
        # squared bounds with the slack of CylinderIntersection (|d| within r +- 1e-12)
        self._lo2_1 = [max(r - _SLACK, 0.0) ** 2 for r in fl["r_min"]]
        self._hi2_1 = [(r + _SLACK) ** 2 for r in fl["r_max"]]
        self._annuli_1 = list(zip(self._mx_1, self._my_1, self._lo2_1, self._hi2_1, strict=True))
        circles = []  # (cx, cy, r) of every boundary circle, with its band
        for i, (lo, hi) in enumerate(zip(fl["r_min"], fl["r_max"], strict=True)):
            if lo > 0:
                circles.append((self._mx_1[i], self._my_1[i], lo))
            if math.isfinite(hi):
                circles.append((self._mx_1[i], self._my_1[i], hi))
        self._circles_1 = circles
        self._arcs_1 = self._boundary_arcs()
        self._reach = max((math.hypot(r[0], r[1]) + r[2] for r in self._arcs_1), default=0.0)
        self._za = [zk[0] * a[0] + zk[1] * a[1] + zk[2] * a[2] for zk in zt]
        self._axz = [
            [a[1] * zk[2] - a[2] * zk[1], a[2] * zk[0] - a[0] * zk[2],
             a[0] * zk[1] - a[1] * zk[0]]
            for zk in zt
        ]  # a x (column k of R_0)
        ends: list[tuple[float, float]] = []  # arc end points, each once (crossings repeat)
        for row in self._arcs_1:
            for ex, ey in ((row[6], row[7]), (row[8], row[9])):
                if all(math.hypot(ex - fx, ey - fy) > _SAME_POINT for fx, fy in ends):
                    ends.append((ex, ey))
        self._vertices_1 = [(math.hypot(x, y), math.atan2(y, x)) for x, y in ends]
        self._ends_1 = [(row[6], row[7]) for row in self._arcs_1] + [
            (row[8], row[9]) for row in self._arcs_1
        ]  # every arc's two ends (not merged: exact distances)
        self._arcs_6 = [row[:6] for row in self._arcs_1]
        self._radial_1 = []  # (|centre|, its angle, radius, arc row, the wedge's two rays)
        for row in self._arcs_1:
            half, mid = math.acos(min(max(row[5], -1.0), 1.0)), math.atan2(row[4], row[3])
            rays = None if half >= math.pi - 1e-12 else tuple(
                (math.cos(ang), math.sin(ang)) for ang in (mid - half, mid + half)
            )
            self._radial_1.append(
                (math.hypot(row[0], row[1]), math.atan2(row[1], row[0]), row[2], row, rays,
                 _radial_extent(row))
            )
        self.empty = self.s_lo > self.s_hi + _SLACK or (len(circles) > 0 and not self._arcs_1)

    @cached_property
    def R_zero(self) -> np.ndarray:  # noqa: N802 (a rotation matrix, as R_0 in the docs)
        """(3, 3) the member rotation at turning angle 0."""
        return np.array(self._rz)

    @cached_property
    def frame(self) -> np.ndarray:
        """(3, 3) rows ``e1, e2, a``: the plane's axes and the common axis."""
        return np.array(self._frame_1)

    def __getattr__(self, name: str):
        """The numpy forms of the float state, built on first use by the batched search."""
        if name not in _COAXIAL_ARRAYS:
            raise AttributeError(name)
        a = self._frame_1[2]
        arcs = tuple(np.array(c, dtype=float) for c in zip(*self._arcs_1, strict=True))
        if not arcs:
            arcs = tuple(np.zeros(0) for _ in range(10))
        cir = self._circles_1
        self.__dict__.update(
            _mx=np.array(self._mx_1), _my=np.array(self._my_1),
            _lo2=np.array(self._lo2_1), _hi2=np.array(self._hi2_1),
            _skew=np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]]),
            _cx=np.array([c[0] for c in cir]), _cy=np.array([c[1] for c in cir]),
            _cr=np.array([c[2] for c in cir]), _arcs=arcs,
            _arc_half=np.arccos(np.clip(arcs[5], -1.0, 1.0)),
        )
        return self.__dict__[name]

    def combined_at(
        self,
        R: np.ndarray,
        combine: Callable[[np.ndarray], tuple[TranslationManifold, set[int]]],
        family: CylinderBandFamily | None = None,
    ) -> tuple[TranslationManifold, set[int]]:
        """Table 3.2's combined anchor manifold at member rotation ``R`` (3, 3).

        ``combine(R)`` builds it (e.g. ``combine_translations`` of the parts at
        ``R``). With two or more bands and at most one axial bound (one slab
        along the axis, or one band of finite height) and a non-empty set, the
        combination is known without running it: the
        :class:`~.bounded.CylinderIntersection` of the bands about their axes at
        ``R`` (``p_i + R v_i``), cut by the axial bounds (turning about the axis
        leaves them: ``s_lo``, ``s_hi``), none of the parts redundant (a single
        slab is never redundant and parallel bands always cut). Otherwise
        ``combine`` is called once, at ``R_0``, and a
        :class:`~.bounded.CylinderIntersection` result turned about the common
        axis line by the angle of ``R R_0^T`` (every band turns with the
        object, so the same bands stay redundant); other manifold types are
        built by ``combine(R)`` itself.
        """
        from cstr.solver.manifolds.bounded import CylinderIntersection

        family = family if family is not None else self.__dict__.get("_family")
        if family is not None and self._direct(family):
            R = np.asarray(R, dtype=float)
            centres = family.points + family.offsets @ R.T
            return CylinderIntersection(
                family.a, centres, family.r_min, family.r_max, self.s_lo, self.s_hi
            ), set()
        cached = self.__dict__.get("_combined")
        if cached is None:
            cached = self.__dict__["_combined"] = combine(self.R_zero)
        m, redundant = cached
        if not isinstance(m, CylinderIntersection):
            return combine(R)
        a = self.frame[2]
        M = np.asarray(R, dtype=float) @ self.R_zero.T  # Rot_a(t)
        t = math.atan2(float(a @ np.array([M[2, 1] - M[1, 2], M[0, 2] - M[2, 0],
                                             M[1, 0] - M[0, 1]])) / 2, (np.trace(M) - 1) / 2)
        C = self.centre[0] * self.frame[0] + self.centre[1] * self.frame[1]
        centres = C + (m.c - C) @ _rot_about(a, np.array([t]))[0].T
        return CylinderIntersection(m.a, centres, m.r_min, m.r_max, m.s_min, m.s_max), redundant

    def _direct(self, family: CylinderBandFamily) -> bool:
        """Whether :meth:`combined_at` may build the combination itself (see there)."""
        return len(family.r_min) >= 2 and len(family._axial) <= 1 and not self.empty

    @classmethod
    def detect(
        cls,
        family: CylinderBandFamily,
        rotation_at: Callable[[np.ndarray], np.ndarray],
        weight: float,
        member: tuple[Sequence[float], Sequence[Sequence[float]]] | None = None,
    ) -> CoaxialBands | None:
        """The coaxial projection if the symmetry holds (to 1e-12), else None.

        Args:
            family: the anchor's sets.
            rotation_at: ``phi`` (B, 1) -> (B, 3, 3), a one-parameter rotation manifold.
            weight: metres per radian.
            member: ``(w, R_0)``, a unit axis (3 floats) and a member rotation (3x3
                nested floats), when the members are known to be ``Rot_w(phi) R_0``
                (a OneParallel manifold): the symmetry is then ``w = +-a``, tested
                without calling ``rotation_at``; ``R_0`` is the turning angle's origin.
        """
        fl = family._floats
        px, py = fl["px"], fl["py"]
        if max(max(px) - min(px), max(py) - min(py)) > _SYM_TOL:
            return None
        if member is not None:
            a, (w, R_zero) = fl["frame"][2], member
            if min(max(abs(w[i] - sg * a[i]) for i in range(3)) for sg in (1.0, -1.0)) > _SYM_TOL:
                return None
        else:
            phi = np.array([0.0, 0.7, -2.3])
            R = rotation_at(phi[:, None])
            R_zero, R = R[0], R[1:]
            turn = _rot_about(family.a, phi[1:])
            if not (np.abs(R - turn @ R_zero).max() <= _SYM_TOL):  # else turning the other way
                if not (np.abs(R - np.swapaxes(turn, 1, 2) @ R_zero).max() <= _SYM_TOL):
                    return None
        out = cls(family, R_zero, weight)
        if len(out._circles_1) > 0 and not out._arcs_1:
            return None  # S empty or a single point: leave it to the general search
        out.__dict__["_family"] = family
        return out

    def _inside(self, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        """Mask (...) of planar points (relative to ``c``) inside every annulus of ``S``."""
        inside = np.ones(np.shape(px), dtype=bool)
        for mx, my, lo2, hi2 in self._annuli_1:
            gx, gy = px - mx, py - my
            dd = gx * gx + gy * gy
            inside &= (dd >= lo2) & (dd <= hi2)
        return inside

    def _boundary_arcs(self) -> list[tuple[float, ...]]:
        """Arcs of the boundary circles lying in ``S``: one row of 10 floats each.

        Each row is ``(cx, cy, r, mid_x, mid_y, cos_half, p1x, p1y, p2x, p2y)``:
        centre, radius, unit direction of the arc's middle, cosine of its half-span
        and its two end points (a whole circle has half-span pi).
        """
        circles = self._circles_1
        rows = []
        for cxj, cyj, rj in circles:
            cuts = []
            for cxi, cyi, ri in circles:
                dx, dy = cxi - cxj, cyi - cyj
                dist = math.hypot(dx, dy)
                if dist <= 1e-12 or dist > rj + ri or dist < abs(rj - ri):
                    continue
                along = (dist * dist + rj * rj - ri * ri) / (2 * dist)
                half = math.acos(max(-1.0, min(1.0, along / rj)))
                base = math.atan2(dy, dx)
                cuts += [base - half, base + half]
            if not cuts:
                pieces = [(0.0, math.pi)]
            else:
                cuts = sorted(c % (2 * math.pi) for c in cuts)
                ends = cuts[1:] + [cuts[0] + 2 * math.pi]
                pieces = [((s + e) / 2, (e - s) / 2) for s, e in zip(cuts, ends, strict=True)]
            for mid, half in pieces:
                x, y = cxj + rj * math.cos(mid), cyj + rj * math.sin(mid)
                if half > 0 and self._inside_1(x, y):
                    rows.append(
                        (
                            cxj,
                            cyj,
                            rj,
                            math.cos(mid),
                            math.sin(mid),
                            math.cos(half),
                            cxj + rj * math.cos(mid - half),
                            cyj + rj * math.sin(mid - half),
                            cxj + rj * math.cos(mid + half),
                            cyj + rj * math.sin(mid + half),
                        )
                    )
        return rows

    def _distance(
        self, px: np.ndarray, py: np.ndarray, nearest: bool = False
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """Distance (...) of planar points to ``S``, and optionally the nearest points."""
        inside = self._inside(px, py)
        if len(self._cr) == 0:  # S is the whole plane
            return np.zeros(np.shape(px)), px, py
        if not nearest:  # every arc end is in S: the nearest of them and of the feet on arcs
            best = None  # elementwise over the points, one arc or end at a time
            for ex, ey in self._ends_1:
                gx, gy = px - ex, py - ey
                sq = gx * gx + gy * gy
                best = sq if best is None else np.minimum(best, sq, out=best)
            d = np.full(np.shape(px), np.inf) if best is None else np.sqrt(best, out=best)
            for cx, cy, r, mx, my, ch in self._arcs_6:
                gx, gy = px - cx, py - cy
                n = np.sqrt(gx * gx + gy * gy)
                foot = np.abs(n - r)
                foot[gx * mx + gy * my < n * ch] = np.inf  # the radial foot is off the arc
                np.minimum(d, foot, out=d)
            d[inside] = 0.0
            return d, None, None
        cx, cy, r, mx, my, ch, p1x, p1y, p2x, p2y = self._arcs
        X, Y = px[..., None], py[..., None]
        gx, gy = X - cx, Y - cy
        n = np.sqrt(gx * gx + gy * gy)
        along = gx * mx + gy * my >= n * ch  # the radial foot is on the arc
        ax, ay = X - p1x, Y - p1y
        bx, by = X - p2x, Y - p2y
        da, db = np.sqrt(ax * ax + ay * ay), np.sqrt(bx * bx + by * by)
        dist = np.where(along, np.abs(n - r), np.minimum(da, db))
        k = np.argmin(dist, axis=-1)[..., None]
        d = np.take_along_axis(dist, k, -1)[..., 0]
        d = np.where(inside, 0.0, d)
        safe = np.where(n > 1e-300, n, 1.0)
        fx = np.where(n > 1e-300, cx + r * gx / safe, cx + r * mx)
        fy = np.where(n > 1e-300, cy + r * gy / safe, cy + r * my)
        first = da <= db
        ex, ey = np.where(first, p1x, p2x), np.where(first, p1y, p2y)
        qx = np.take_along_axis(np.where(along, fx, ex), k, -1)[..., 0]
        qy = np.take_along_axis(np.where(along, fy, ey), k, -1)[..., 0]
        return d, np.where(inside, px, qx), np.where(inside, py, qy)

    def project(
        self, R0: np.ndarray, u0: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Nearest poses: rotations (B, 3, 3) and anchors (B, 3) -> ``(R, u, ok)``.

        ``ok`` (B,) is False where no member rotation leaves room (``R``, ``u`` NaN).
        """
        R0 = np.asarray(R0, dtype=float).reshape(-1, 3, 3)
        u0 = np.asarray(u0, dtype=float).reshape(-1, 3)
        B = len(R0)
        if B > _BATCH_CHUNK:  # blocks whose (poses, grid, arcs) arrays stay in cache
            parts = [
                self.project(R0[i : i + _BATCH_CHUNK], u0[i : i + _BATCH_CHUNK])
                for i in range(0, B, _BATCH_CHUNK)
            ]
            return tuple(np.concatenate([p[j] for p in parts]) for j in range(3))
        if B <= _SCALAR_POSES and not self.empty:
            out = [self.project_one(R, u) for R, u in zip(R0.tolist(), u0.tolist(), strict=True)]
            return (
                np.array([o[0] for o in out]).reshape(B, 3, 3),
                np.array([o[1] for o in out]).reshape(B, 3),
                np.ones(B, dtype=bool),
            )
        if self.empty:
            return np.full((B, 3, 3), np.nan), np.full((B, 3), np.nan), np.zeros(B, bool)
        e1, e2, a = self.frame
        M = self.R_zero @ np.swapaxes(R0, 1, 2)  # (B, 3, 3)
        ama = np.einsum("i,bij,j->b", a, M, a)
        kc = np.trace(M, axis1=1, axis2=2) - ama
        ls = np.einsum("ij,bji->b", self._skew, M)
        t0 = np.arctan2(ls, kc)
        alpha, beta = 0.5 * (ama - 1.0), 0.5 * np.hypot(kc, ls)
        U = u0 @ self.frame.T  # (B, 3) along e1, e2, a
        qx, qy, s0 = U[:, 0] - self.centre[0], U[:, 1] - self.centre[1], U[:, 2]
        s = np.clip(s0, self.s_lo, self.s_hi)
        delta = np.abs(s0 - s)
        t_best = t0.copy()
        c0, s0_ = np.cos(t0), np.sin(t0)
        done = self._inside(c0 * qx + s0_ * qy, c0 * qy - s0_ * qx)  # t0 admits the anchor
        todo = np.flatnonzero(~done)
        if len(todo):
            t_best[todo] = self._search(
                t0[todo], alpha[todo], beta[todo], qx[todo], qy[todo], delta[todo]
            )
        c, sn = np.cos(t_best), np.sin(t_best)
        _, x, y = self._distance(c * qx + sn * qy, c * qy - sn * qx, nearest=True)
        ux, uy = c * x - sn * y + self.centre[0], sn * x + c * y + self.centre[1]
        u = ux[:, None] * e1 + uy[:, None] * e2 + s[:, None] * a
        R = _rot_about(a, t_best) @ self.R_zero
        return R, u, np.ones(B, dtype=bool)

    def project_one(self, R0: list, u0: list) -> tuple[list, list]:
        """One pose in floats: ``R0`` 3x3 and ``u0`` 3 nested lists -> ``(R, u)`` lists.

        The same minimum as :meth:`project`, found piece by piece instead of on a
        grid: outside ``S`` the distance ``d`` is the smallest of the distances to
        the arcs' end points (always attained in ``S``) and to each arc's circle
        where the radial foot falls on the arc. For an end point ``e`` both terms
        of ``f`` are symmetric about their minima (``t0`` and the ``t`` that turns
        ``P`` toward ``e``) and monotone between, so its minimum lies on the
        shorter arc between them; a circle's piece is searched over the whole turn
        and kept where its foot is on the arc (at the end of that range the foot
        is an end point, already covered). Pieces whose lower bound (``w theta(t0)``
        plus the closest approach of the circle of ``P`` to the piece) cannot beat
        the best value so far are skipped. Empty ``S``: call :meth:`project`.
        """
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R0
        (z00, z01, z02), (z10, z11, z12), (z20, z21, z22) = self._rz
        (e1x, e1y, e1z), (e2x, e2y, e2z), (ax, ay, az) = self._frame_1
        # trace(R_0 R0^T), a . R_0 R0^T a and trace([a]x R_0 R0^T): cos theta(t) in closed form
        tr = (
            z00 * r00 + z01 * r01 + z02 * r02 + z10 * r10 + z11 * r11 + z12 * r12
            + z20 * r20 + z21 * r21 + z22 * r22
        )
        ra = (r00 * ax + r10 * ay + r20 * az, r01 * ax + r11 * ay + r21 * az,
              r02 * ax + r12 * ay + r22 * az)  # R0^T a
        za = self._za
        ama = za[0] * ra[0] + za[1] * ra[1] + za[2] * ra[2]
        ls = 0.0
        for k, (cx_, cy_, cz_) in enumerate(self._axz):  # sum_k R0 col k . (a x R_0 col k)
            ls += (R0[0][k] * cx_ + R0[1][k] * cy_ + R0[2][k] * cz_)
        kc = tr - ama
        t0 = math.atan2(ls, kc)
        alpha, beta = 0.5 * (ama - 1.0), 0.5 * math.hypot(kc, ls)
        ux, uy, uz = u0
        qx = ux * e1x + uy * e1y + uz * e1z - self.centre[0]
        qy = ux * e2x + uy * e2y + uz * e2z - self.centre[1]
        s0 = ux * ax + uy * ay + uz * az
        s = min(max(s0, self.s_lo), self.s_hi)
        delta = abs(s0 - s)
        rho, psi = math.hypot(qx, qy), math.atan2(qy, qx)
        t_best = t0
        c, sn = math.cos(t0), math.sin(t0)
        px, py = c * qx + sn * qy, c * qy - sn * qx
        x, y = self._nearest_1(px, py)
        if x != px or y != py:  # t0 leaves the anchor outside S: search
            t_best = self._search_1(t0, alpha, beta, qx, qy, delta, rho, psi, px - x, py - y)
            c, sn = math.cos(t_best), math.sin(t_best)
            x, y = self._nearest_1(c * qx + sn * qy, c * qy - sn * qx)
        gx, gy = c * x - sn * y + self.centre[0], sn * x + c * y + self.centre[1]
        u = [gx * e1x + gy * e2x + s * ax, gx * e1y + gy * e2y + s * ay,
             gx * e1z + gy * e2z + s * az]
        # R = Rot_a(t) R_0 (Rodrigues), in floats
        v = 1.0 - c
        rot = (
            (c + ax * ax * v, ax * ay * v - az * sn, ax * az * v + ay * sn),
            (ay * ax * v + az * sn, c + ay * ay * v, ay * az * v - ax * sn),
            (az * ax * v - ay * sn, az * ay * v + ax * sn, c + az * az * v),
        )
        R = [[row[0] * z[0] + row[1] * z[1] + row[2] * z[2] for z in zip(*self._rz, strict=True)]
             for row in rot]
        return R, u

    def _search_1(self, t0, alpha, beta, qx, qy, delta, rho, psi, gx0, gy0) -> float:
        """Global minimiser of ``f`` for one pose whose ``t0`` leaves ``P`` outside ``S``."""
        w = self.weight
        acos, cos, sin, sqrt = math.acos, math.cos, math.sin, math.sqrt
        th0 = acos(min(max(alpha + beta, -1.0), 1.0))
        t_best = t0
        f_best = w * th0 + sqrt(delta * delta + gx0 * gx0 + gy0 * gy0)

        def theta(t: float) -> float:
            c = alpha + beta * cos(t - t0)
            return acos(-1.0 if c < -1.0 else (1.0 if c > 1.0 else c))

        # entries of the circle of P into S: d = 0 there
        for cx, cy, r in self._circles_1:
            D = math.hypot(cx, cy)
            if D <= 1e-12 or D > rho + r or D < abs(rho - r):
                continue
            along = (D * D + rho * rho - r * r) / (2 * D)
            h = sqrt(max(rho * rho - along * along, 0.0))
            ex, ey = cx / D, cy / D
            for px, py in ((along * ex - h * ey, along * ey + h * ex),
                           (along * ex + h * ey, along * ey - h * ex)):
                if self._inside_1(px, py):
                    t = psi - math.atan2(py, px)
                    f = w * theta(t) + delta
                    if f < f_best:
                        t_best, f_best = t, f
        # end points of the arcs: the shorter arc between t0 and tau_e
        # lower bounds: w theta rises and the distance to e falls from t0 to tau_e, so
        # on each third of that arc both are bounded by their values at its ends
        pieces = []
        d2 = delta * delta
        rot0 = w * th0
        near = sorted(  # the vertices by the least value their piece could take
            (rot0 + sqrt(d2 + (rho - E) * (rho - E)), E, phi_e) for E, phi_e in self._vertices_1
        )
        for lb0, E, phi_e in near:
            if lb0 >= f_best - _COST_TOL:  # nor any later one: skip their pieces
                break
            tau = psi - phi_e
            span = _wrap_1(tau - t0)
            cuts = [t0 + span * i / 3 for i in range(4)]
            rot = [w * theta(t) for t in cuts]
            far = [sqrt(delta * delta + max(rho * rho + E * E - 2 * rho * E * cos(t - tau), 0.0))
                   for t in cuts]
            lb = min(rot[i] + far[i + 1] for i in range(3))
            pieces.append((lb, 0, E, tau, 0.0, None))
            for t, f in zip(cuts, map(sum, zip(rot, far, strict=True)), strict=True):
                if f < f_best:  # the end point is in S: its value is attained
                    t_best, f_best = t, f
        for D, phi_m, r, row, rays, (lo, hi) in self._radial_1:
            gap = max(rho - hi, lo - rho, 0.0)  # P stays at radius rho, the arc within [lo, hi]
            lb = w * th0 + sqrt(delta * delta + gap * gap)
            pieces.append((lb, 1, D, psi - phi_m, r, (row, rays)))
        pieces.sort(key=lambda p: p[0])
        for lb, kind, D, tau, r, row in pieces:
            if lb >= f_best - _COST_TOL:
                break
            rD = rho * D
            base = rho * rho + D * D

            def piece(t: float, rD=rD, base=base, tau=tau, r=r, kind=kind) -> tuple[float, float]:
                dt = t - t0
                cth = alpha + beta * cos(dt)
                cth = -1.0 if cth < -1.0 else (1.0 if cth > 1.0 else cth)
                s2 = 1.0 - cth * cth
                sth = sqrt(s2) if s2 > 1e-300 else 1e-150
                g2 = base - 2 * rD * cos(t - tau)
                g2 = g2 if g2 > 0.0 else 0.0
                g = sqrt(g2)
                if kind == 0:  # distance to an end point
                    h = g
                    root = sqrt(delta * delta + g2)
                    slope = rD * sin(t - tau)
                else:  # distance to the circle: (g - r) g'
                    h = g - r
                    root = sqrt(delta * delta + h * h)
                    slope = h * rD * sin(t - tau) / (g if g > 0 else 1.0)
                dth = beta * sin(dt) / sth
                dth = -1.0 if dth < -1.0 else (1.0 if dth > 1.0 else dth)  # |theta'| <= 1
                rot = w * acos(cth)
                return rot + root, w * dth + slope / (root if root > 0 else 1.0), rot, root, h

            if kind == 0:
                spans = [(t0, t0 + _wrap_1(tau - t0))]
                on_arc = None
            else:
                row, rays = row
                spans = self._feet_on_arc_1(rho, psi, row, rays)
                on_arc = partial(self._on_arc_1, qx=qx, qy=qy, row=row)
            for ta, tb in spans:
                if kind == 1 and self._span_bound(ta, tb, t0, theta, rho, D, tau, r, delta) >= (
                    f_best - _COST_TOL
                ):
                    continue
                m = max(2, math.ceil(abs(tb - ta) / _PIECE_STEP))
                grid = [ta + (tb - ta) * i / m for i in range(m + 1)]
                t, f = _min_on_grid(piece, grid, on_arc, f_best - _COST_TOL, (t0, tau))
                if f < f_best:
                    t_best, f_best = t, f
        return t_best

    def _feet_on_arc_1(
        self, rho: float, psi: float, row: list, rays: tuple | None
    ) -> list[tuple[float, float]]:
        """Intervals of ``t`` where the radial foot of ``P(t)`` on arc ``row``'s circle is on it.

        ``P`` runs on the circle of radius ``rho``; the foot is on the arc while ``P``
        is inside the wedge from the circle's centre spanned by the arc, so the
        intervals end where ``P`` crosses the wedge's two rays (closed form).
        """
        if rays is None:  # a whole circle
            return [(psi - math.pi, psi + math.pi)]
        cx, cy = row[0], row[1]
        cuts = []
        for dx, dy in rays:  # unit directions of the wedge's rays from the centre
            b = cx * dx + cy * dy
            disc = b * b - (cx * cx + cy * cy) + rho * rho
            if disc < 0:
                continue
            for sgn in (-1.0, 1.0):
                along = -b + sgn * math.sqrt(disc)
                if along >= 0:
                    cuts.append(math.atan2(cy + along * dy, cx + along * dx) % (2 * math.pi))
        cuts.sort()
        if not cuts:  # the circle of P is wholly inside or outside the wedge
            return [(psi - math.pi, psi + math.pi)] if self._in_wedge(rho, 0.0, row) else []
        out = []
        ends = cuts[1:] + [cuts[0] + 2 * math.pi]
        for a, b in zip(cuts, ends, strict=True):
            if b - a > 1e-15 and self._in_wedge(rho, 0.5 * (a + b), row):
                out.append((psi - b, psi - a))  # P's angle is psi - t
        return out

    def _span_bound(self, ta, tb, t0, theta, rho, D, tau, r, delta) -> float:
        """Lower bound of a circle's piece on ``[ta, tb]``: each term at its least there."""
        if abs(tb - ta) >= math.pi:  # (the piece's own bound already holds)
            return -math.inf
        near = t0 if _gap_1(ta, tb, t0) == 0 else (ta if abs(_wrap_1(ta - t0)) <=
                                                    abs(_wrap_1(tb - t0)) else tb)
        lo = _gap_1(ta, tb, tau)  # the distance to the centre is least nearest tau
        hi = math.pi - _gap_1(ta, tb, tau + math.pi)
        g_lo = math.sqrt(max(rho * rho + D * D - 2 * rho * D * math.cos(lo), 0.0))
        g_hi = math.sqrt(max(rho * rho + D * D - 2 * rho * D * math.cos(hi), 0.0))
        h = max(g_lo - r, r - g_hi, 0.0)
        return self.weight * theta(near) + math.sqrt(delta * delta + h * h)

    @staticmethod
    def _in_wedge(rho: float, omega: float, row: list) -> bool:
        """Whether the point at radius ``rho``, angle ``omega`` sees arc ``row`` radially."""
        gx, gy = rho * math.cos(omega) - row[0], rho * math.sin(omega) - row[1]
        return gx * row[3] + gy * row[4] >= math.hypot(gx, gy) * row[5]

    def _on_arc_1(self, t: float, qx: float, qy: float, row: list) -> bool:
        """Whether the radial foot of ``P(t)`` on the arc ``row``'s circle is on the arc."""
        c, sn = math.cos(t), math.sin(t)
        gx, gy = c * qx + sn * qy - row[0], c * qy - sn * qx - row[1]
        return gx * row[3] + gy * row[4] >= math.hypot(gx, gy) * row[5]

    def _inside_1(self, px: float, py: float) -> bool:
        """:meth:`_inside` for one point, in floats."""
        for mx, my, lo2, hi2 in self._annuli_1:
            dd = (px - mx) ** 2 + (py - my) ** 2
            if dd < lo2 or dd > hi2:
                return False
        return True

    def _cost(self, t, t0, alpha, beta, qx, qy, delta, slope=False):
        """``(f, d, f')`` at ``t`` (...), parameters broadcast; ``f'`` is None without slope."""
        dt = t - t0
        cth = np.clip(alpha + beta * np.cos(dt), -1.0, 1.0)
        c, sn = np.cos(t), np.sin(t)
        px, py = c * qx + sn * qy, c * qy - sn * qx
        d, x, y = self._distance(px, py, nearest=slope)
        root = np.sqrt(delta * delta + d * d)
        f = self.weight * np.arccos(cth) + root
        if not slope:
            return f, d, None
        dth = np.clip(beta * np.sin(dt) / np.sqrt(np.maximum(1.0 - cth * cth, 1e-300)), -1, 1)
        dd = px * y - py * x
        return f, d, self.weight * dth + dd / np.where(root > 0, root, 1.0)

    def _bound(self, ta, tb, da, db, args):
        """Lower bound of ``f`` on the cells ``[ta, tb]`` (...), ``d`` given at both ends.

        ``w theta`` at the cell's point nearest ``t0`` plus a bound on ``d`` built
        from each boundary arc: the point ``P(t)`` stays within ``rho`` times the
        half-width of the cell's middle point, which bounds the directions it is
        seen under from the arc's centre; if none is within the arc's span, only
        its end points can be nearest (their distances along the cell are
        unimodal in ``t``, minimised exactly), else the distance to the whole
        circle (also exact). Zero if an end of the cell is inside ``S``.
        """
        t0, alpha, beta, qx, qy, delta = args
        cth = np.clip(alpha + beta * np.cos(_gap(ta, tb, t0)), -1.0, 1.0)
        rot = self.weight * np.arccos(cth)
        if len(self._cr) == 0:
            return rot + delta
        cx, cy, r, mx, my, ch, p1x, p1y, p2x, p2y = self._arcs
        half = self._arc_half
        rho = np.sqrt(qx * qx + qy * qy)[..., None]
        psi = np.arctan2(qy, qx)[..., None]
        A, Bt = ta[..., None], tb[..., None]
        tm = 0.5 * (A + Bt)
        eps = rho * 0.5 * (Bt - A)
        c, sn = np.cos(tm), np.sin(tm)
        qxx, qyy = qx[..., None], qy[..., None]
        gx, gy = c * qxx + sn * qyy - cx, c * qyy - sn * qxx - cy
        gm = np.sqrt(gx * gx + gy * gy)
        seen = np.arccos(np.clip((gx * mx + gy * my) / np.where(gm > 0, gm, 1.0), -1.0, 1.0))
        widen = np.arcsin(np.clip(eps / np.where(gm > 0, gm, 1.0), 0.0, 1.0))
        radial = (seen <= half + widen) | (eps >= gm)
        D = np.sqrt(cx * cx + cy * cy)
        tau = psi - np.arctan2(cy, cx)  # P(t) nearest the circle's centre at t = tau
        g_lo = _chord(rho, D, _gap(A, Bt, tau))
        g_hi = _chord(rho, D, np.pi - _gap(A, Bt, tau + np.pi))
        to_circle = np.maximum(np.maximum(g_lo - r, r - g_hi), 0.0)
        ends = []
        for ex, ey in ((p1x, p1y), (p2x, p2y)):
            E = np.sqrt(ex * ex + ey * ey)
            ends.append(_chord(rho, E, _gap(A, Bt, psi - np.arctan2(ey, ex))))
        arc = np.where(radial, to_circle, np.minimum(ends[0], ends[1]))
        # d d' = -P' . x* and |P'| = rho, |x*| <= r_S: d^2 is (2 rho r_S)-Lipschitz in t
        sq = 0.5 * (da * da + db * db) - rho[..., 0] * self._reach * (tb - ta)
        d_lb = np.maximum(np.min(arc, axis=-1), np.sqrt(np.maximum(sq, 0.0)))
        d_lb = np.where((da <= 0) | (db <= 0), 0.0, d_lb)
        return rot + np.sqrt(delta * delta + d_lb * d_lb)

    def _search(self, t0, alpha, beta, qx, qy, delta) -> np.ndarray:
        """Global minimiser (B,) of ``f`` for poses whose ``t0`` leaves the anchor outside."""
        w = self.weight
        n = len(t0)
        col = lambda v: v[:, None]  # noqa: E731
        args = tuple(col(v) for v in (t0, alpha, beta, qx, qy, delta))
        rho = col(np.hypot(qx, qy))
        # 1. entry points of the circle |P| = rho into S (d = 0 there): cost w theta + delta
        cand_t, cand_f = [], []
        if len(self._cr):
            cx, cy, cr = self._cx, self._cy, self._cr
            D = np.hypot(cx, cy)  # (m,)
            ok = (D > 1e-12) & (D <= rho + cr) & (D >= np.abs(rho - cr))
            Dn = np.where(D > 1e-12, D, 1.0)
            along = (Dn * Dn + rho * rho - cr * cr) / (2 * Dn)
            h = np.sqrt(np.maximum(rho * rho - along * along, 0.0))
            ex, ey = cx / Dn, cy / Dn
            mx, my = along * ex, along * ey
            px = np.concatenate([mx - h * ey, mx + h * ey], axis=1)
            py = np.concatenate([my + h * ex, my - h * ex], axis=1)
            ok = np.concatenate([ok, ok], axis=1) & self._inside(px, py)
            tc = np.arctan2(col(qy), col(qx)) - np.arctan2(py, px)
            cth = np.clip(col(alpha) + col(beta) * np.cos(tc - col(t0)), -1.0, 1.0)
            cand_t.append(tc)
            cand_f.append(np.where(ok, w * np.arccos(cth) + col(delta), np.inf))
        # 2. a grid centred on t0; brackets around its lowest local minima, refined
        k = np.arange(_FAST_GRID) - _FAST_GRID // 2
        step = 2 * np.pi / _FAST_GRID
        tg = col(t0) + k * step
        fg, dg, _ = self._cost(tg, *args)
        local = (fg <= np.roll(fg, 1, axis=1)) & (fg <= np.roll(fg, -1, axis=1))
        order = np.argsort(np.where(local, fg, np.inf), axis=1)[:, :_BASINS]
        rows = np.arange(n)[:, None]
        mid = tg[rows, order]
        # slopes at both ends of each bracket only (not on the whole grid)
        _, _, g2 = self._cost(np.concatenate([mid - step, mid + step], axis=1), *args, slope=True)
        glo, ghi = g2[:, : order.shape[1]], g2[:, order.shape[1] :]
        refined = local[rows, order] & (glo < 0) & (ghi > 0)
        cand_t += [tg]
        cand_f += [fg]
        cand_t.append(mid.copy())
        cand_f.append(np.full(mid.shape, np.inf))
        self._illinois(mid, step, glo, ghi, refined, args, cand_t[-1], cand_f[-1])
        T, F = np.concatenate(cand_t, axis=1), np.concatenate(cand_f, axis=1)
        best = np.argmin(F, axis=1)
        t_best, f_best = T[np.arange(n), best], F[np.arange(n), best]
        # 3. certificate: a grid cell (between grid values c and c + 1) that no refined
        #    bracket covers and whose lower bound is below the best cost is searched by
        #    branch and bound (all such cells of all poses at once; rare)
        cover = np.zeros(fg.shape, dtype=bool)
        for b in range(order.shape[1]):
            for off in (-2, -1, 0, 1):
                cover[rows[:, 0], (order[:, b] + off) % _FAST_GRID] |= refined[:, b]
        tb = np.concatenate([tg[:, 1:], tg[:, :1] + 2 * np.pi], axis=1)
        db = np.roll(dg, -1, axis=1)
        lipschitz = np.maximum(0.5 * (dg + db - rho * step), 0.0)  # d is rho-Lipschitz in t
        sq = 0.5 * (dg * dg + db * db) - rho * self._reach * step  # and d^2 2 rho r_S-Lipschitz
        lipschitz = np.maximum(lipschitz, np.sqrt(np.maximum(sq, 0.0)))
        near = np.minimum(np.abs(k), np.abs(k + 1)) * step  # the cell's end nearer t0
        cth = np.clip(args[1] + args[2] * np.cos(near), -1.0, 1.0)
        cheap = w * np.arccos(cth) + np.sqrt(args[5] ** 2 + lipschitz**2)
        pose, cell = np.nonzero(~cover & (cheap < f_best[:, None] - _COST_TOL))
        if len(pose):
            one = tuple(v[pose, 0] for v in args)
            a, b = tg[pose, cell], tb[pose, cell]
            da, db = dg[pose, cell], db[pose, cell]
            keep = self._bound(a, b, da, db, one) < f_best[pose] - _COST_TOL
            if keep.any():
                self._branch_and_bound(
                    pose[keep], a[keep], b[keep], da[keep], db[keep], args, t_best, f_best
                )
        return t_best

    def _illinois(self, mid, step, glo, ghi, active, args, out_t, out_f) -> None:
        """Regula falsi (Illinois) on ``f'`` in ``[mid - step, mid + step]`` where ``active``.

        ``glo < 0 < ghi`` are the slopes at the ends; the lowest value met and its
        ``t`` are written to ``out_f``, ``out_t`` (same shape as ``mid``).
        """
        ia, ja = np.nonzero(active)
        lo, hi = mid[ia, ja] - step, mid[ia, ja] + step
        glo, ghi = glo[ia, ja], ghi[ia, ja]
        side = np.zeros(len(ia))  # +1: lo moved last, -1: hi moved last
        t_prev = np.full(len(ia), np.inf)
        for _ in range(_REFINE_MAX):
            if len(ia) == 0:
                return
            one = tuple(v[ia, 0] for v in args)
            tm = np.clip(hi - ghi * (hi - lo) / (ghi - glo), lo, hi)
            fm, _, gm = self._cost(tm, *one, slope=True)
            better = fm < out_f[ia, ja]
            out_t[ia[better], ja[better]] = tm[better]
            out_f[ia[better], ja[better]] = fm[better]
            go_hi = gm > 0  # the minimum is in [lo, tm]
            ghi = np.where(go_hi, gm, np.where(side == 1, ghi / 2, ghi))
            glo = np.where(~go_hi, gm, np.where(side == -1, glo / 2, glo))
            hi, lo = np.where(go_hi, tm, hi), np.where(go_hi, lo, tm)
            side = np.where(go_hi, -1.0, 1.0)
            keep = (np.abs(tm - t_prev) > _PHI_TOL) & (hi - lo > _PHI_TOL) & (gm != 0)
            ia, ja, lo, hi, glo, ghi = ia[keep], ja[keep], lo[keep], hi[keep], glo[keep], ghi[keep]
            side, t_prev = side[keep], tm[keep]

    def _nearest_1(self, px: float, py: float) -> tuple[float, float]:
        """Nearest point of ``S`` to one planar point, in floats (as :meth:`_distance`)."""
        inside = True
        for mx, my, lo2, hi2 in self._annuli_1:
            dd = (px - mx) ** 2 + (py - my) ** 2
            if dd < lo2 or dd > hi2:
                inside = False
                break
        if inside or not self._arcs_1:
            return px, py
        best, bx, by = math.inf, px, py
        for cx, cy, r, mx, my, ch, p1x, p1y, p2x, p2y in self._arcs_1:
            gx, gy = px - cx, py - cy
            n = math.sqrt(gx * gx + gy * gy)
            if gx * mx + gy * my >= n * ch:
                d = abs(n - r)
                if d < best:
                    best = d
                    bx, by = (cx + r * gx / n, cy + r * gy / n) if n > 1e-300 else (
                        cx + r * mx,
                        cy + r * my,
                    )
            else:
                da = math.hypot(px - p1x, py - p1y)
                db = math.hypot(px - p2x, py - p2y)
                if da <= db and da < best:
                    best, bx, by = da, p1x, p1y
                elif db < da and db < best:
                    best, bx, by = db, p2x, p2y
        return bx, by

    def _branch_and_bound(self, pose, a, b, da, db, args, t_best, f_best) -> None:
        """Bisect cells ``[a, b]`` (m,) of poses ``pose`` (m,); improve ``t_best, f_best``."""
        for _ in range(_BISECT_LEVELS):
            one = tuple(v[pose, 0] for v in args)
            m = 0.5 * (a + b)
            fm, dm, _ = self._cost(m, *one)
            better = fm < f_best[pose]
            if better.any():
                order = np.argsort(fm)  # per pose, the lowest value wins
                for j in order[better[order]]:
                    if fm[j] < f_best[pose[j]]:
                        t_best[pose[j]], f_best[pose[j]] = m[j], fm[j]
            pose = np.concatenate([pose, pose])
            a, b = np.concatenate([a, m]), np.concatenate([m, b])
            da, db = np.concatenate([da, dm]), np.concatenate([dm, db])
            one = tuple(v[pose, 0] for v in args)
            lb = self._bound(a, b, da, db, one)
            keep = np.flatnonzero(lb < f_best[pose] - _COST_TOL)
            if len(keep) == 0:
                return
            if len(keep) > _BISECT_CELLS:  # keep the most promising cells
                keep = keep[np.argsort(lb[keep])[:_BISECT_CELLS]]
            pose, a, b, da, db = pose[keep], a[keep], b[keep], da[keep], db[keep]


def _radial_extent(row: Sequence[float]) -> tuple[float, float]:
    """Least and greatest distance from the origin of the points of one boundary arc.

    ``row`` as in :meth:`CoaxialBands._boundary_arcs`. On the arc's circle the
    distance from the origin is monotone between the circle's points nearest and
    farthest from the origin, so the extremes are at the arc's ends or at those
    two points where the arc holds them.
    """
    cx, cy, r, mx, my, ch = row[:6]
    ends = (math.hypot(row[6], row[7]), math.hypot(row[8], row[9]))
    lo, hi = min(ends), max(ends)
    D = math.hypot(cx, cy)
    if D <= 1e-300:  # about the origin: every point at radius r
        return r, r
    for sg in (-1.0, 1.0):  # the circle's points on the line through the origin and its centre
        ux, uy = sg * cx / D, sg * cy / D
        if ux * mx + uy * my >= ch:  # on the arc
            dist = abs(D + sg * r)
            lo, hi = min(lo, dist), max(hi, dist)
    return lo, hi


def _wrap_1(x: float) -> float:
    """One angle wrapped to [-pi, pi)."""
    return (x + math.pi) % (2 * math.pi) - math.pi


def _min_on_grid(
    fun: Callable[[float], tuple[float, float, float, float, float]],
    grid: list[float],
    valid: Callable[[float], bool] | None,
    ceiling: float,
    centres: tuple[float, float],
) -> tuple[float, float]:
    """Lowest value of a piece ``fun`` over ``grid``, local minima refined.

    ``fun(t)`` gives ``(value, slope, w theta, root, h)``: the value is the sum of
    ``w theta`` and ``root = sqrt(delta^2 + h^2)``, ``theta`` symmetric about
    ``centres[0]`` and ``h`` a distance to a point (``h > 0``) or a signed distance
    to a circle, both functions of the distance to ``centres[1]``: on a cell
    holding neither centre nor an antipode each is monotone, so the smaller end
    values bound them (``root`` by 0 when ``h`` changes sign in the cell). Every
    cell whose slopes go from negative (at its lower ``t``) to positive holds a
    local minimum and is refined by regula falsi (Illinois) on the slope unless
    that bound is not below ``ceiling``. Only values at ``t`` where ``valid``
    holds count. Returns ``(nan, inf)`` if none does.
    """
    vals = [fun(t) for t in grid]
    t_best, f_best = math.nan, math.inf
    for t, v in zip(grid, vals, strict=True):
        if v[0] < f_best and (valid is None or valid(t)):
            t_best, f_best = t, v[0]
    for i in range(len(grid) - 1):
        ta, va, tb, vb = grid[i], vals[i], grid[i + 1], vals[i + 1]
        if tb < ta:
            ta, va, tb, vb = tb, vb, ta, va
        if not (va[1] < 0 < vb[1]):
            continue
        plain = all(_gap_1(ta, tb, c) > 0 and _gap_1(ta, tb, c + math.pi) > 0 for c in centres)
        root = min(va[3], vb[3]) if va[4] * vb[4] > 0 else 0.0
        if plain and min(va[2], vb[2]) + root >= min(ceiling, f_best):
            continue
        t, f = _illinois_1(fun, ta, tb, va[1], vb[1])
        if f < f_best and (valid is None or valid(t)):
            t_best, f_best = t, f
    return t_best, f_best


def _gap_1(ta: float, tb: float, t: float) -> float:
    """Angular distance from ``t`` to the cell ``[ta, tb]`` (width < pi): 0 if inside."""
    pi, tau = math.pi, 2 * math.pi  # _wrap_1, written out (called many times per pose)
    lo, hi = (ta - t + pi) % tau - pi, (tb - t + pi) % tau - pi
    if lo <= 0 <= hi and hi - lo < pi:
        return 0.0
    return min(abs(lo), abs(hi))


def _illinois_1(
    fun: Callable[[float], tuple[float, float]], lo: float, hi: float, glo: float, ghi: float
) -> tuple[float, float]:
    """Regula falsi (Illinois) for a zero of the slope in ``[lo, hi]``: ``(t, value)`` best met."""
    t_best, f_best = lo, math.inf
    side, t_prev = 0, math.inf
    for _ in range(_REFINE_MAX):
        tm = min(max(hi - ghi * (hi - lo) / (ghi - glo), lo), hi)
        fm, gm = fun(tm)[:2]
        if fm < f_best:
            t_best, f_best = tm, fm
        if gm > 0:
            hi, ghi = tm, gm
            if side == -1:
                glo /= 2
            side = -1
        else:
            lo, glo = tm, gm
            if side == 1:
                ghi /= 2
            side = 1
        if abs(tm - t_prev) <= _PHI_TOL or hi - lo <= _PHI_TOL or gm == 0:
            break
        t_prev = tm
    return t_best, f_best


def _gap(ta: np.ndarray, tb: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Angular distance (...) in [0, pi] from ``t`` to the cells ``[ta, tb]`` (width < pi)."""
    lo, hi = _wrap(ta - t), _wrap(tb - t)
    inside = (lo <= 0) & (hi >= 0) & (hi - lo < np.pi)
    return np.where(inside, 0.0, np.minimum(np.abs(lo), np.abs(hi)))


def _chord(rho: np.ndarray, D: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Distance between points at radii ``rho`` and ``D`` ``angle`` apart (law of cosines)."""
    return np.sqrt(np.maximum(rho * rho + D * D - 2 * rho * D * np.cos(angle), 0.0))


def _wrap(x: np.ndarray) -> np.ndarray:
    """Angles (...) wrapped to [-pi, pi] (nearest multiple of 2 pi removed; no fmod).

    Only :func:`_gap` uses it, through absolute values, so either end of the
    range serves; the rounding of the product (~1e-16 rad) is far below the
    certificate's cost tolerance.
    """
    return x - (2 * np.pi) * np.rint(x * (0.5 / np.pi))


def _rot_about(a: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Rotations (B, 3, 3) by angles ``t`` (B,) about the unit axis ``a`` (3,)."""
    from cstr.solver.geometry.rotations import axis_angle_matrix

    t = np.asarray(t, dtype=float).reshape(-1)
    return axis_angle_matrix(np.broadcast_to(a, (len(t), 3)), t)
