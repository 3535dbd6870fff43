"""Blocks of constraint rows ``lb <= g(x) <= ub`` with their analytic gradients.

Every constraint of the catalogue is written, for the iterative solver, as a
few *blocks* (:mod:`cstr.solver.iterative.functions` says which): a plane
offset, a point on an axis, two parallel directions, ... Each block kind is
one class here that evaluates its rows for a batch of N instances at once.

Inputs are the world data of the two sides of each instance
(:class:`Side`): a point ``P``, the lever arm ``L = P - u`` from the
reference point ``u`` of the side's object, and three direction rows ``D``
(a feature's axis and two perpendiculars ``(n, n_perp1, n_perp2)``
right-handed, thesis Table 2.3; a frame's x, y, z axes; the object's axes for
a point). ``p = P_c - P_f`` is the vector from the fixed to the constrained
point.

A block returns its rows ``g`` (N, m) and the gradients needed for the
*twist* Jacobian of each side: ``d g / d P_c`` (``JU``, N x m x 3; the fixed
point's is ``-JU``, every row depends on the points only through ``p``) and
the direction part of the rotation gradient of each side (``JD_f``,
``JD_c``). :mod:`cstr.solver.iterative.model` adds the lever-arm part
``L x JU`` and chains the result through the rotation parametrisation: for a
world rotation ``phi`` of an object, ``dP = phi x L`` and ``dD_k = phi x D_k``,
so ``dg/dphi = L x dg/dP + sum_k D_k x dg/dD_k``.

Rows and bounds follow thesis Table 3.3 where it has them (the signed plane
offset ``n_1 . p``, the distances ``|p|`` and ``|p - (n . p) n|`` (Table 3.3
squares them; see :class:`_Length`), ``n_1 . n_2`` between ``cos`` bounds).
Where a Table 3.3 row has a zero gradient at its solution (``|p|**2 = 0`` for
coincident points, ``n_1 . n_2 = +-1`` for parallel directions), an
equivalent *regular* form is used instead, so that SLSQP converges
quadratically: coincidence as the
components of ``p`` along three (or two) directions, parallelism as
the vector part of the quaternion taking ``n_f`` to ``n_c`` (and, between
frames, of the rotation still to go); neither has a spurious root at the
opposite direction or the half turn.

Each block also measures its violation in metres or radians
(:meth:`Block.residual`) and the slope of its rows against that measure
(:meth:`Block.scale`), which turns ``constraint-tol`` into NLopt's
per-row tolerances and weights the penalty costs of eq. (3.9).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import NamedTuple

import numpy as np

from cstr.solver.geometry.rotations import rotation_angle
from cstr.solver.geometry.vec3 import Vec
from cstr.solver.geometry.vec3 import cross as _cross
from cstr.solver.geometry.vec3 import dot as _dot
from cstr.solver.geometry.vec3 import scale as _scale
from cstr.solver.geometry.vec3 import sub as _sub

__all__ = [
    "Side",
    "ScalarSide",
    "ScalarRow",
    "BlockRows",
    "Block",
    "Offset",
    "OnAxis",
    "Coincide",
    "Distance",
    "AxisDistance",
    "Tangent",
    "Angle",
    "Parallel",
    "SameFrame",
    "BLOCKS",
    "cross",
]

_INF = np.inf
_PARALLEL_SIN2 = 1e-24  # |n_f x a_c|**2 below this: Tangent treats the lines as parallel
_POLE = 1e-12  # floor of 1 + cos(angle) in the Parallel and SameFrame rows (half turns)

# cross(a, b) = (a @ _EPS).reshape(..., 3, 3) @ b: the Levi-Civita symbol as a (3, 9) matrix
_EPS = np.zeros((3, 9))
for _i, _j, _k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
    _EPS[_j, _i * 3 + _k] = 1.0
    _EPS[_k, _i * 3 + _j] = -1.0
_EPS.setflags(write=False)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` for (..., 3) arrays of the same shape, with two matmuls.

    Faster than ``np.cross`` and a component-wise formula on the small
    batches of the solver's hot path.
    """
    S = (a @ _EPS).reshape(a.shape + (3,))
    return (S @ b[..., None])[..., 0]


ScalarRow = tuple[float, Vec, Vec, Vec]
"""One row of one instance as plain floats: ``(g, JU, JD_f, JD_c)``."""
_ZERO: Vec = (0.0, 0.0, 0.0)






def _neg(a: Vec) -> Vec:
    return (-a[0], -a[1], -a[2])


class ScalarSide(NamedTuple):
    """World data of one side of one instance as float tuples (the scalar twin of :class:`Side`).

    Attributes:
        P: the feature's point.
        L: the lever arm ``P - u``.
        D: the three direction rows.
    """

    P: Vec
    L: Vec
    D: tuple[Vec, Vec, Vec]


class Side(NamedTuple):
    """World data of one side (fixed or constrained) of N block instances.

    Attributes:
        P: (N, 3) the feature's point.
        L: (N, 3) lever arm ``P - u``, ``u`` the reference point of the side's object.
        D: (N, 3, 3) direction rows (axis, perpendicular 1, perpendicular 2; or frame axes).
    """

    P: np.ndarray
    L: np.ndarray
    D: np.ndarray


class BlockRows(NamedTuple):
    """Rows of N block instances and their gradients (see the module docstring).

    Attributes:
        g: (N, m) row values.
        JU: (N, m, 3) ``d g / d P_c`` (``d g / d P_f = -JU``).
        JD_f: (N, m, 3) direction part of ``d g / d phi_f``.
        JD_c: (N, m, 3) direction part of ``d g / d phi_c``.
    """

    g: np.ndarray
    JU: np.ndarray
    JD_f: np.ndarray
    JD_c: np.ndarray


def _interval_gap(v: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """How far ``v`` lies outside ``[lo, hi]`` (0 inside), elementwise."""
    return np.maximum(lo - v, 0.0) + np.maximum(v - hi, 0.0)


def _gap(v: float, lo: float, hi: float) -> float:
    """Scalar :func:`_interval_gap`."""
    return lo - v if v < lo else (v - hi if v > hi else 0.0)


def _clip1(v: float) -> float:
    return -1.0 if v < -1.0 else (1.0 if v > 1.0 else v)


class Block(ABC):
    """One kind of constraint rows, evaluated for a batch of instances.

    Attributes:
        rows: number of rows m per instance.
        unit: ``"m"`` or ``"rad"``, the unit of :meth:`residual`.
        default_bounds: (lb, ub) of every row when the rule gives none, each (m,).
        reads: how many leading direction rows ``D`` of the fixed and of the constrained
            side the block reads (the scalar path turns only those).
        measure: how a row maps to metres or radians for the penalty of eq. (3.9):
            ``"linear"`` (``g / scale``) or ``"acos"`` (cosines).
        curved: whether the rows are lengths from a point or an axis, whose level sets
            curve around it: a band on them is not convex (its lower bound), and its
            linearisation far away is poor.
    """

    rows: int
    unit: str
    default_bounds: tuple[tuple[float, ...], tuple[float, ...]]
    reads: tuple[int, int] = (3, 3)
    measure: str = "linear"
    curved: bool = False

    @abstractmethod
    def evaluate(self, f: Side, c: Side) -> BlockRows:
        """Rows and gradients of N instances (sides with N entries)."""

    @abstractmethod
    def scalar_rows(self, f: ScalarSide, c: ScalarSide) -> list[ScalarRow]:
        """The same rows and gradients as :meth:`evaluate` for one instance, in plain floats.

        The solver's hot path calls this for small problems, where numpy's per-call
        cost would dominate; tests check it against :meth:`evaluate`.
        """

    @abstractmethod
    def residual(
        self, f: Side, c: Side, g: np.ndarray, lb: np.ndarray, ub: np.ndarray
    ) -> np.ndarray:
        """Violation in metres or radians (0 inside the bounds).

        Args:
            f: fixed sides (N entries).
            c: constrained sides (N entries).
            g: (N, m) rows of these instances (from :meth:`evaluate`).
            lb: (N, m) lower bounds.
            ub: (N, m) upper bounds.

        Returns:
            (N,) violations.
        """

    @abstractmethod
    def scalar_residual(
        self, f: ScalarSide, c: ScalarSide, g: list[float], lb: list[float], ub: list[float]
    ) -> float:
        """:meth:`residual` for one instance in plain floats (``g``, ``lb``, ``ub``: its rows)."""

    def scale(self, bound: float) -> float:
        """Slope of a row against the violation measure at a bound value.

        1 for rows that are already lengths or angles (the default); 1 at infinite bounds.
        """
        return 1.0


# --- translation blocks ---------------------------------------------------------------------


class _Project(Block):
    """Rows ``D_f[k] . p`` for the direction rows ``k`` of :attr:`index`."""

    index: tuple[int, ...]
    unit = "m"

    def evaluate(self, f: Side, c: Side) -> BlockRows:
        """``g_k = D_f[k] . p``: ``JU = D_f[k]``, ``JD_f = D_f[k] x p``."""
        A = f.D[:, self.index]
        p = c.P - f.P
        g = (A @ p[:, :, None])[:, :, 0]
        JD_f = cross(A, np.broadcast_to(p[:, None, :], A.shape))
        return BlockRows(g, A, JD_f, np.zeros_like(A))

    def scalar_rows(self, f: ScalarSide, c: ScalarSide) -> list[ScalarRow]:
        """Scalar twin of :meth:`evaluate` (written out)."""
        (cx, cy, cz), (fx, fy, fz) = c.P, f.P
        px, py, pz = cx - fx, cy - fy, cz - fz
        out = []
        for k in self.index:
            d = f.D[k]
            dx, dy, dz = d
            out.append((dx * px + dy * py + dz * pz, d,
                        (dy * pz - dz * py, dz * px - dx * pz, dx * py - dy * px), _ZERO))
        return out

    def residual(
        self, f: Side, c: Side, g: np.ndarray, lb: np.ndarray, ub: np.ndarray
    ) -> np.ndarray:
        """Euclidean norm of the rows' distances to their bounds (m)."""
        gap = _interval_gap(g, lb, ub)
        return np.sqrt(np.sum(gap * gap, axis=1))

    def scalar_residual(
        self, f: ScalarSide, c: ScalarSide, g: list[float], lb: list[float], ub: list[float]
    ) -> float:
        """Scalar twin of :meth:`residual`."""
        return math.sqrt(sum(_gap(v, lo, hi) ** 2 for v, lo, hi in zip(g, lb, ub, strict=True)))


class Offset(_Project):
    """Signed distance of the constrained point along the fixed normal: ``n_f . p`` (Table 3.3)."""

    index = (0,)
    reads = (1, 0)
    rows = 1
    default_bounds = ((0.0,), (0.0,))


class OnAxis(_Project):
    """Constrained point on the fixed axis: ``n_perp1 . p = n_perp2 . p = 0``."""

    index = (1, 2)
    reads = (3, 0)
    rows = 2
    default_bounds = ((0.0, 0.0), (0.0, 0.0))


class Coincide(_Project):
    """Constrained point on the fixed point: ``p`` along all three fixed directions is 0."""

    index = (0, 1, 2)
    reads = (3, 0)
    rows = 3
    default_bounds = ((0.0,) * 3, (0.0,) * 3)


class _Length(Block):
    """Rows that are lengths ``d = sqrt(q)`` of a squared length ``q`` a subclass computes.

    Table 3.3 bounds the squared lengths themselves; a Newton step on ``q = r**2``
    from far away only halves the gap (``(q - r**2) / 2 d``), one on ``d = r`` closes
    it, so SLSQP needs fewer iterations from a distant start. ``dd = dq / (2 d)``,
    taken as 0 where ``d = 0`` (there ``dq`` vanishes too).
    """

    rows = 1
    unit = "m"
    default_bounds = ((-_INF,), (_INF,))
    curved = True

    @abstractmethod
    def squared(self, f: Side, c: Side) -> BlockRows:
        """Rows ``q`` (N, 1) and their gradients."""

    @abstractmethod
    def scalar_squared(self, f: ScalarSide, c: ScalarSide) -> list[ScalarRow]:
        """Scalar twin of :meth:`squared`."""

    def evaluate(self, f: Side, c: Side) -> BlockRows:
        """``sqrt`` of :meth:`squared`, gradients divided by ``2 d``."""
        q = self.squared(f, c)
        d = np.sqrt(np.maximum(q.g, 0.0))
        k = np.divide(0.5, d, out=np.zeros_like(d), where=d > 0)[:, :, None]
        return BlockRows(d, q.JU * k, q.JD_f * k, q.JD_c * k)

    def scalar_rows(self, f: ScalarSide, c: ScalarSide) -> list[ScalarRow]:
        """Scalar twin of :meth:`evaluate`."""
        out = []
        for q, JU, JDf, JDc in self.scalar_squared(f, c):
            d = math.sqrt(q) if q > 0 else 0.0
            k = 0.5 / d if d > 0 else 0.0
            out.append((d, _scale(k, JU), _scale(k, JDf), _scale(k, JDc)))
        return out

    def residual(
        self, f: Side, c: Side, g: np.ndarray, lb: np.ndarray, ub: np.ndarray
    ) -> np.ndarray:
        """Distance of the length from its bounds (m)."""
        return _interval_gap(g, lb, ub)[:, 0]

    def scalar_residual(
        self, f: ScalarSide, c: ScalarSide, g: list[float], lb: list[float], ub: list[float]
    ) -> float:
        """Scalar twin of :meth:`residual`."""
        return _gap(g[0], lb[0], ub[0])


class Distance(_Length):
    """Point-point distance ``|p|`` between ``d_min`` and ``d_max`` (Table 3.3, unsquared)."""

    reads = (0, 0)

    def squared(self, f: Side, c: Side) -> BlockRows:
        """``g = p . p``, ``JU = 2 p``."""
        p = c.P - f.P
        g = np.sum(p * p, axis=1)[:, None]
        zero = np.zeros((len(p), 1, 3))
        return BlockRows(g, 2.0 * p[:, None, :], zero, zero)

    def scalar_squared(self, f: ScalarSide, c: ScalarSide) -> list[ScalarRow]:
        """Scalar twin of :meth:`squared`."""
        p = _sub(c.P, f.P)
        return [(_dot(p, p), _scale(2.0, p), _ZERO, _ZERO)]

    def scalar_rows(self, f: ScalarSide, c: ScalarSide) -> list[ScalarRow]:
        """:meth:`_Length.scalar_rows` written out: ``|p|`` and ``p / |p|``."""
        (cx, cy, cz), (fx, fy, fz) = c.P, f.P
        px, py, pz = cx - fx, cy - fy, cz - fz
        q = px * px + py * py + pz * pz
        if q <= 0.0:
            return [(0.0, _ZERO, _ZERO, _ZERO)]
        d = math.sqrt(q)
        return [(d, (px / d, py / d, pz / d), _ZERO, _ZERO)]


class AxisDistance(_Length):
    """Distance of a point from an axis: ``|p - (n . p) n|`` (Table 3.3 Pt-L and L-L Dist).

    ``side`` says whose axis: ``"fixed"`` (the constrained point around the
    fixed axis) or ``"constrained"`` (the fixed point around the constrained
    line, for circle-line tangency).
    """

    def __init__(self, side: str) -> None:
        self.side = side
        self.reads = (1, 0) if side == "fixed" else (0, 1)
        self._on_fixed = side == "fixed"

    def squared(self, f: Side, c: Side) -> BlockRows:
        """``g = p.p - (n.p)**2``: ``JU = 2 (p - (n.p) n)``, ``JD = -2 (n.p) n x p`` on n's side."""
        p = c.P - f.P
        n = (f if self.side == "fixed" else c).D[:, 0]
        a = np.sum(n * p, axis=1)
        q = p - a[:, None] * n
        g = (np.sum(p * p, axis=1) - a * a)[:, None]
        JD = (-2.0 * a)[:, None] * cross(n, p)
        zero = np.zeros((len(p), 1, 3))
        JD = JD[:, None, :]
        if self.side == "fixed":
            return BlockRows(g, 2.0 * q[:, None, :], JD, zero)
        return BlockRows(g, 2.0 * q[:, None, :], zero, JD)

    def scalar_squared(self, f: ScalarSide, c: ScalarSide) -> list[ScalarRow]:
        """Scalar twin of :meth:`squared`."""
        p = _sub(c.P, f.P)
        n = (f if self.side == "fixed" else c).D[0]
        a = _dot(n, p)
        JU = (2.0 * (p[0] - a * n[0]), 2.0 * (p[1] - a * n[1]), 2.0 * (p[2] - a * n[2]))
        JD = _scale(-2.0 * a, _cross(n, p))
        g = _dot(p, p) - a * a
        return [(g, JU, JD, _ZERO) if self.side == "fixed" else (g, JU, _ZERO, JD)]

    def scalar_rows(self, f: ScalarSide, c: ScalarSide) -> list[ScalarRow]:
        """:meth:`_Length.scalar_rows` written out: ``d = |p - a n|``, ``a = n . p``.

        ``JU = (p - a n) / d`` and, on the axis' side, ``JD = -a (n x p) / d``.
        """
        (cx, cy, cz), (fx, fy, fz) = c.P, f.P
        px, py, pz = cx - fx, cy - fy, cz - fz
        nx, ny, nz = (f if self._on_fixed else c).D[0]
        a = nx * px + ny * py + nz * pz
        q = px * px + py * py + pz * pz - a * a
        if q <= 0.0:
            return [(0.0, _ZERO, _ZERO, _ZERO)]
        d = math.sqrt(q)
        k = 1.0 / d
        JU = ((px - a * nx) * k, (py - a * ny) * k, (pz - a * nz) * k)
        m = -a * k
        JD = (m * (ny * pz - nz * py), m * (nz * px - nx * pz), m * (nx * py - ny * px))
        return [(d, JU, JD, _ZERO) if self._on_fixed else (d, JU, _ZERO, JD)]


class Tangent(_Length):
    """A line tangent to a cylinder: the common perpendicular of the axis and the line is r.

    ``g = |p . m| / |m|`` with ``m = n_f x a_c`` (the distance between the two
    infinite lines), bounds ``r``. For parallel lines
    (``|m|**2`` below 1e-24) the distance of the line's point from the axis is
    used instead. Non-separable (thesis Fig. 2.2i, Table 2.1).
    """

    reads = (1, 1)

    def squared(self, f: Side, c: Side) -> BlockRows:
        """Chain rule through ``m``: ``dg/dn_f = a_c x dg/dm``, ``dg/da_c = dg/dm x n_f``."""
        p = c.P - f.P
        n, a_c = f.D[:, 0], c.D[:, 0]
        m = cross(n, a_c)
        s2 = np.sum(m * m, axis=1)
        parallel = s2 < _PARALLEL_SIN2
        s2 = np.where(parallel, 1.0, s2)
        t = np.sum(p * m, axis=1)
        g = t * t / s2
        gp = (2.0 * t / s2)[:, None] * m
        gm = (2.0 * t / s2)[:, None] * (p - (t / s2)[:, None] * m)
        JD_f = cross(n, cross(a_c, gm))
        JD_c = cross(a_c, cross(gm, n))
        if parallel.any():
            radial = AxisDistance("fixed").squared(f, c)
            g = np.where(parallel, radial.g[:, 0], g)
            gp = np.where(parallel[:, None], radial.JU[:, 0], gp)
            JD_f = np.where(parallel[:, None], radial.JD_f[:, 0], JD_f)
            JD_c = np.where(parallel[:, None], 0.0, JD_c)
        return BlockRows(g[:, None], gp[:, None, :], JD_f[:, None, :], JD_c[:, None, :])

    def scalar_squared(self, f: ScalarSide, c: ScalarSide) -> list[ScalarRow]:
        """Scalar twin of :meth:`squared`."""
        n, a_c = f.D[0], c.D[0]
        m = _cross(n, a_c)
        s2 = _dot(m, m)
        if s2 < _PARALLEL_SIN2:
            return AxisDistance("fixed").scalar_squared(f, c)
        p = _sub(c.P, f.P)
        t = _dot(p, m)
        k = 2.0 * t / s2
        gm = _scale(k, _sub(p, _scale(t / s2, m)))
        return [(t * t / s2, _scale(k, m), _cross(n, _cross(a_c, gm)), _cross(a_c, _cross(gm, n)))]


# --- rotation blocks ------------------------------------------------------------------------


class _Dots(Block):
    """Rows ``D_f[i_k] . D_c[j_k]`` for the index pairs of :attr:`pairs`."""

    pairs: tuple[tuple[int, int], ...]
    unit = "rad"

    def evaluate(self, f: Side, c: Side) -> BlockRows:
        """``g_k = A_k . B_k``: ``JD_f = A x B``, ``JD_c = B x A``, no translation part."""
        i = [a for a, _ in self.pairs]
        j = [b for _, b in self.pairs]
        A, B = f.D[:, i], c.D[:, j]
        g = np.sum(A * B, axis=2)
        JD_f = cross(A, B)
        return BlockRows(g, np.zeros_like(A), JD_f, -JD_f)

    def scalar_rows(self, f: ScalarSide, c: ScalarSide) -> list[ScalarRow]:
        """Scalar twin of :meth:`evaluate`."""
        out = []
        for i, j in self.pairs:
            jd = _cross(f.D[i], c.D[j])
            out.append((_dot(f.D[i], c.D[j]), _ZERO, jd, _neg(jd)))
        return out


class Angle(_Dots):
    """Angle between the fixed and the constrained axis: ``n_f . n_c`` between cos bounds.

    Table 3.3: ``cos(theta_max) <= n_1 . n_2 <= cos(theta_min)``; the
    ``flip`` of the spec negates ``n_c`` before the block sees it.
    """

    pairs = ((0, 0),)
    reads = (1, 1)
    rows = 1
    default_bounds = ((0.0,), (0.0,))

    def residual(
        self, f: Side, c: Side, g: np.ndarray, lb: np.ndarray, ub: np.ndarray
    ) -> np.ndarray:
        """Distance of the angle from ``[acos(ub), acos(lb)]`` (rad)."""
        ang = np.arccos(np.clip(g, -1.0, 1.0))
        lo = np.arccos(np.clip(np.where(np.isfinite(ub), ub, 1.0), -1.0, 1.0))
        hi = np.arccos(np.clip(np.where(np.isfinite(lb), lb, -1.0), -1.0, 1.0))
        return _interval_gap(ang, lo, hi)[:, 0]

    def scalar_residual(
        self, f: ScalarSide, c: ScalarSide, g: list[float], lb: list[float], ub: list[float]
    ) -> float:
        """Scalar twin of :meth:`residual`."""
        lo = math.acos(_clip1(ub[0])) if ub[0] < _INF else 0.0
        hi = math.acos(_clip1(lb[0])) if lb[0] > -_INF else math.pi
        return _gap(math.acos(_clip1(g[0])), lo, hi)

    def scale(self, bound: float) -> float:
        """``|d cos / d theta| = sin(theta)`` at ``cos(theta) = bound``."""
        if not math.isfinite(bound):
            return 1.0
        b = _clip1(bound)
        return math.sqrt(1.0 - b * b)


class Parallel(Block):
    """Constrained axis along the fixed one: Table 3.3's ``n_1 . n_2 = 1`` in a regular form.

    Rows ``g_k = (n_perp_k . n_c) / sqrt(2 (1 + n_f . n_c))``, k = 1, 2: the
    vector part of the quaternion of the smallest rotation from ``n_f`` to
    ``n_c``, in the fixed perpendicular directions; ``|g| = sin(angle / 2)``.
    They vanish only at ``n_c = n_f`` (the opposite direction is a branch
    point, not a root), have a full-rank gradient there, and a Newton step
    from far away is long (``-2 tan(angle / 2)``). ``flip`` and the opposite
    normals of touching planes negate ``n_c`` before the block sees it.
    """

    reads = (3, 1)
    rows = 2
    unit = "rad"
    default_bounds = ((0.0, 0.0), (0.0, 0.0))

    def evaluate(self, f: Side, c: Side) -> BlockRows:
        """``dg_k/dphi_c = (n_c x n_perp_k) / s - g_k (n_c x n_f) / s**2``, ``JD_f = -JD_c``."""
        nf, B, n = f.D[:, 0], f.D[:, 1:], c.D[:, 0]
        s = np.sqrt(2.0 * np.maximum(1.0 + np.sum(nf * n, axis=1), _POLE))
        g = np.sum(B * n[:, None, :], axis=2) / s[:, None]
        nn = np.broadcast_to(n[:, None, :], B.shape)
        JD_c = (cross(nn, B) - (g / s[:, None])[:, :, None] * cross(n, nf)[:, None, :]) / s[
            :, None, None
        ]
        return BlockRows(g, np.zeros_like(B), -JD_c, JD_c)

    def scalar_rows(self, f: ScalarSide, c: ScalarSide) -> list[ScalarRow]:
        """Scalar twin of :meth:`evaluate` (written out)."""
        (fx, fy, fz), b1, b2 = f.D
        nx, ny, nz = c.D[0]
        s = math.sqrt(2.0 * max(1.0 + fx * nx + fy * ny + fz * nz, _POLE))
        # n_c x n_f
        qx, qy, qz = ny * fz - nz * fy, nz * fx - nx * fz, nx * fy - ny * fx
        out = []
        for bx, by, bz in (b1, b2):
            g = (bx * nx + by * ny + bz * nz) / s
            k = g / s
            jd = ((ny * bz - nz * by - k * qx) / s, (nz * bx - nx * bz - k * qy) / s,
                  (nx * by - ny * bx - k * qz) / s)
            out.append((g, _ZERO, (-jd[0], -jd[1], -jd[2]), jd))
        return out

    def residual(
        self, f: Side, c: Side, g: np.ndarray, lb: np.ndarray, ub: np.ndarray
    ) -> np.ndarray:
        """Angle between ``n_f`` and ``n_c``, ``2 asin |g|`` (rad)."""
        return 2.0 * np.arcsin(np.minimum(np.hypot(g[:, 0], g[:, 1]), 1.0))

    def scalar_residual(
        self, f: ScalarSide, c: ScalarSide, g: list[float], lb: list[float], ub: list[float]
    ) -> float:
        """Scalar twin of :meth:`residual`."""
        return 2.0 * math.asin(min(math.hypot(g[0], g[1]), 1.0))

    def scale(self, bound: float) -> float:
        """``d sin(a/2) / da = 1/2`` at the solution."""
        return 0.5


# (i, j) index pairs of E_ij = G_i . C_j read by vee(E - E^T)
_VEE_PLUS = ((2, 1), (0, 2), (1, 0))
_VEE_MINUS = ((1, 2), (2, 0), (0, 1))


class SameFrame(Block):
    """Constrained frame axes equal to the goal axes (frame_frame ``transform``; Table 3.3).

    With ``G`` the goal axes (fixed side, columns) and ``C`` the constrained
    ones, ``E = G^T C`` is the rotation still to go. The rows are the vector
    part of its quaternion, ``vee(E - E^T) / (2 sqrt(1 + trace E))``
    (``sin(angle / 2)`` times the axis): zero only at ``E = I``, with a
    full-rank gradient there; half turns are its only branch points. Table
    3.3 writes the same constraint as ``dist(T, T_d) = 0``. The solver also
    uses this block for the relative rotation that several parallel
    constraints between two objects pin down together
    (:mod:`cstr.solver.iterative.reduction`).
    """

    reads = (3, 3)
    rows = 3
    unit = "rad"
    default_bounds = ((0.0,) * 3, (0.0,) * 3)

    def evaluate(self, f: Side, c: Side) -> BlockRows:
        """``dE_ij/dphi_c = C_j x G_i`` chained through ``vee`` and ``sqrt(1 + trace)``."""
        G, C = f.D, c.D
        E = G @ np.swapaxes(C, 1, 2)
        t = np.sqrt(np.maximum(1.0 + E[:, 0, 0] + E[:, 1, 1] + E[:, 2, 2], _POLE))
        den = 2.0 * t
        pi, pj = zip(*_VEE_PLUS, strict=True)
        mi, mj = zip(*_VEE_MINUS, strict=True)
        g = (E[:, pi, pj] - E[:, mi, mj]) / den[:, None]
        X_plus = cross(C[:, pj], G[:, pi])
        X_minus = cross(C[:, mj], G[:, mi])
        trace = np.sum(cross(C, G), axis=1)
        JD_c = (X_plus - X_minus - (g / t[:, None])[:, :, None] * trace[:, None, :]) / den[
            :, None, None
        ]
        return BlockRows(g, np.zeros_like(JD_c), -JD_c, JD_c)

    def scalar_rows(self, f: ScalarSide, c: ScalarSide) -> list[ScalarRow]:
        """Scalar twin of :meth:`evaluate` (written out: it is the hottest scalar kernel)."""
        (g0x, g0y, g0z), (g1x, g1y, g1z), (g2x, g2y, g2z) = f.D
        (c0x, c0y, c0z), (c1x, c1y, c1z), (c2x, c2y, c2z) = c.D
        e00 = g0x * c0x + g0y * c0y + g0z * c0z
        e11 = g1x * c1x + g1y * c1y + g1z * c1z
        e22 = g2x * c2x + g2y * c2y + g2z * c2z
        e01 = g0x * c1x + g0y * c1y + g0z * c1z
        e10 = g1x * c0x + g1y * c0y + g1z * c0z
        e02 = g0x * c2x + g0y * c2y + g0z * c2z
        e20 = g2x * c0x + g2y * c0y + g2z * c0z
        e12 = g1x * c2x + g1y * c2y + g1z * c2z
        e21 = g2x * c1x + g2y * c1y + g2z * c1z
        t = math.sqrt(max(1.0 + e00 + e11 + e22, _POLE))
        den = 2.0 * t
        # X_ij = C_j x G_i for the pairs that vee(E - E^T) and the trace read
        trx = (c0y * g0z - c0z * g0y) + (c1y * g1z - c1z * g1y) + (c2y * g2z - c2z * g2y)
        tr_y = (c0z * g0x - c0x * g0z) + (c1z * g1x - c1x * g1z) + (c2z * g2x - c2x * g2z)
        trz = (c0x * g0y - c0y * g0x) + (c1x * g1y - c1y * g1x) + (c2x * g2y - c2y * g2x)
        out = []
        for v, (ax, ay, az), (bx, by, bz), (mx, my, mz), (nx, ny, nz) in (
            (e21 - e12, (c1x, c1y, c1z), (g2x, g2y, g2z), (c2x, c2y, c2z), (g1x, g1y, g1z)),
            (e02 - e20, (c2x, c2y, c2z), (g0x, g0y, g0z), (c0x, c0y, c0z), (g2x, g2y, g2z)),
            (e10 - e01, (c0x, c0y, c0z), (g1x, g1y, g1z), (c1x, c1y, c1z), (g0x, g0y, g0z)),
        ):
            g = v / den
            k = g / t
            jd = (
                ((ay * bz - az * by) - (my * nz - mz * ny) - k * trx) / den,
                ((az * bx - ax * bz) - (mz * nx - mx * nz) - k * tr_y) / den,
                ((ax * by - ay * bx) - (mx * ny - my * nx) - k * trz) / den,
            )
            out.append((g, _ZERO, (-jd[0], -jd[1], -jd[2]), jd))
        return out

    def residual(
        self, f: Side, c: Side, g: np.ndarray, lb: np.ndarray, ub: np.ndarray
    ) -> np.ndarray:
        """Rotation angle between the goal and the constrained frame (rad)."""
        return rotation_angle(np.swapaxes(c.D, 1, 2), np.swapaxes(f.D, 1, 2))

    def scalar_residual(
        self, f: ScalarSide, c: ScalarSide, g: list[float], lb: list[float], ub: list[float]
    ) -> float:
        """Scalar twin of :meth:`residual`: ``atan2(|vee(E - E^T)| / 2, (trace E - 1) / 2)``."""
        G, C = f.D, c.D
        E = [[_dot(G[i], C[j]) for j in range(3)] for i in range(3)]
        v = [E[a][b] - E[m][n] for (a, b), (m, n) in zip(_VEE_PLUS, _VEE_MINUS, strict=True)]
        return math.atan2(0.5 * math.sqrt(_dot(v, v)), 0.5 * (E[0][0] + E[1][1] + E[2][2] - 1.0))

    def scale(self, bound: float) -> float:
        """``d sin(a/2) / da = 1/2`` at the solution."""
        return 0.5


BLOCKS: dict[str, Block] = {
    "offset": Offset(),
    "on_axis": OnAxis(),
    "coincide": Coincide(),
    "distance": Distance(),
    "axis_distance": AxisDistance("fixed"),
    "line_distance": AxisDistance("constrained"),
    "tangent": Tangent(),
    "angle": Angle(),
    "parallel": Parallel(),
    "same_frame": SameFrame(),
}
"""Block name -> the block (stateless; instances differ only in their sides and bounds)."""
