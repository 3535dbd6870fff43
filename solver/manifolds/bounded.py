"""Bounded translation submanifolds for min/max constraints (thesis Table 2.4, Figs. 2.2j-l, 3.5).

- :class:`Polytope`: an affine set (point, line, plane or R^3) cut by slabs
  ``lo <= n . x <= hi``. One slab is the *infinite box* of Fig. 3.5a
  (``Slab``), two the infinite parallelepiped (3.5b), three the finite
  parallelepiped (3.5c, a ``Box`` when the normals are orthogonal); a line
  cut by a slab is a ``LineSegment`` (Table 3.2).
- :class:`ThickCylinder`: points whose distance from an axis lies in
  ``[r_min, r_max]`` and whose axial coordinate lies in ``[s_min, s_max]``
  (Fig. 2.2j; a slab along the axis gives it a height, Table 3.2 last row).
- :class:`Shell`: points whose distance from a centre lies in ``[r_min, r_max]``.
- :class:`Annulus`: a plane region between two circles (a plane normal to a
  thick cylinder's axis, Table 3.2).
- :class:`Ellipse`: a plane cutting a cylinder obliquely (Table 3.2).

All projections are exact nearest points; a point already inside is
returned unchanged. Bounds may be infinite (``min`` or ``max`` alone); the
result file writes an infinite bound as ``null``.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from functools import cached_property
from typing import Any

import numpy as np

from cstr.solver.geometry.rotations import normalize
from cstr.solver.geometry.tolerances import DEGENERATE_NORM
from cstr.solver.geometry.vec3 import Vec
from cstr.solver.manifolds.translation import TranslationManifold, _floats, _list, _vec

__all__ = [
    "Polytope",
    "ThickCylinder",
    "CylinderIntersection",
    "Shell",
    "Annulus",
    "Ellipse",
    "finite_or_none",
]

_INSIDE = 1e-12  # slack on bounds when deciding that a candidate is feasible
_HALVINGS = 30  # Ellipse: bisection halvings of the root bracket, then Newton steps
_NEWTON = 4
_CHUNK = 1 << 16  # values per block when every candidate of a batch is evaluated at once


def _rows(a: np.ndarray) -> np.ndarray:
    """A read-only (k, 3) float array (no copy when it is one already)."""
    if not (
        isinstance(a, np.ndarray) and a.dtype == float and a.ndim == 2 and not a.flags.writeable
    ):
        a = np.array(a, dtype=float).reshape(-1, 3)
        a.setflags(write=False)
    return a


def _flat(a: np.ndarray) -> np.ndarray:
    """A read-only (m,) float array."""
    out = np.array(a, dtype=float).reshape(-1)
    out.setflags(write=False)
    return out


class _cached:  # noqa: N801 (used as a decorator, like cached_property)
    """``functools.cached_property`` without the lock Python 3.11 takes on every first access.

    Polytopes are built by the dozen per exact solve and each computes a few of
    these once; nothing here is shared between threads while it is being built.
    """

    def __init__(self, fn: Callable[[Any], Any]) -> None:
        self.fn = fn
        self.__doc__ = fn.__doc__

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    def __get__(self, obj: object, owner: type | None = None) -> Any:
        if obj is None:
            return self
        value = self.fn(obj)
        obj.__dict__[self.name] = value
        return value


def _float_rows(a: np.ndarray | Sequence[Vec]) -> list[Vec]:
    """(k, 3) rows as float tuples."""
    rows = a.reshape(-1, 3).tolist() if isinstance(a, np.ndarray) else a
    return [(float(x), float(y), float(z)) for x, y, z in rows]


def _float_list(a: np.ndarray | Sequence[float]) -> list[float]:
    """(m,) values as floats."""
    return [float(x) for x in (a.reshape(-1).tolist() if isinstance(a, np.ndarray) else a)]


def finite_or_none(x: float) -> float | None:
    """JSON-ready bound: the number, or None for an infinite one."""
    return float(x) if math.isfinite(x) else None


class Polytope(TranslationManifold):
    """``{x : E x = v, lo_i <= n_i . x <= hi_i}`` with orthonormal equality rows ``E``.

    Args:
        eq_normals: (k, 3) orthonormal rows of the equalities (k = 0..3).
        point: (3,) a point satisfying the equalities.
        slab_normals: (m, 3) unit normals of the slabs, not constant on the affine set.
        lo: (m,) lower bounds (may be -inf).
        hi: (m,) upper bounds (may be +inf), ``lo < hi``.
    """

    def __init__(
        self,
        eq_normals: np.ndarray | Sequence[Vec],
        point: np.ndarray | Vec,
        slab_normals: np.ndarray | Sequence[Vec],
        lo: np.ndarray | Sequence[float],
        hi: np.ndarray | Sequence[float],
    ) -> None:
        # floats first; the arrays (E, N, lo, hi, p) are built on first use, since the
        # exact solver's single-pose path only needs the floats
        self._E = _float_rows(eq_normals)
        self._p = self._closest(_floats(point))
        self._N = _float_rows(slab_normals)
        self._lo = _float_list(lo)
        self._hi = _float_list(hi)
        self.dof = 3 - len(self._E)

    @classmethod
    def of_floats(
        cls,
        eq_normals: list[Vec],
        point: Vec,
        slab_normals: list[Vec],
        lo: list[float],
        hi: list[float],
    ) -> Polytope:
        """The polytope from lists of float triples and floats, taken without conversion.

        For callers that hold floats already (the exact solver's single-pose path);
        the lists are kept, so they must not be changed afterwards.
        """
        out = cls.__new__(cls)
        out._E, out._N, out._lo, out._hi = eq_normals, slab_normals, lo, hi
        out._p = out._closest(point) if eq_normals else (0.0, 0.0, 0.0)
        out.dof = 3 - len(eq_normals)
        return out

    def _closest(self, p: Vec) -> Vec:
        """``E^T E p``: the affine set's point closest to the origin, from any point ``p`` on it."""
        x0 = x1 = x2 = 0.0
        for e0, e1, e2 in self._E:
            d = e0 * p[0] + e1 * p[1] + e2 * p[2]
            x0, x1, x2 = x0 + d * e0, x1 + d * e1, x2 + d * e2
        return (x0, x1, x2)

    @_cached
    def E(self) -> np.ndarray:  # noqa: N802 (the established attribute name)
        """(k, 3) read-only orthonormal equality rows."""
        return _rows(self._E)

    @_cached
    def N(self) -> np.ndarray:  # noqa: N802
        """(m, 3) read-only unit slab normals."""
        return _rows(self._N)

    @_cached
    def lo(self) -> np.ndarray:
        """(m,) read-only lower bounds."""
        return _flat(self._lo)

    @_cached
    def hi(self) -> np.ndarray:
        """(m,) read-only upper bounds."""
        return _flat(self._hi)

    @_cached
    def p(self) -> np.ndarray:
        """(3,) read-only point of the affine set closest to the origin."""
        return _vec(self._p)

    @_cached
    def name(self) -> str:  # type: ignore[override]
        """LineSegment, Strip, Parallelogram, Polygon, Slab, (Infinite)Parallelepiped, Box."""
        return self._name()

    def _name(self) -> str:
        k, m = len(self._E), len(self._N)
        if k == 2:
            return "LineSegment"
        if k == 1:
            return "Strip" if m == 1 else "Parallelogram" if m == 2 else "Polygon"
        if m == 1:
            return "Slab"
        if m == 2:
            return "InfiniteParallelepiped"
        if m == 3:
            return "Box" if self._gram_error <= 1e-9 else "Parallelepiped"
        return "Polytope"

    # --- geometry -----------------------------------------------------------------------

    def _to_affine(self, u: np.ndarray) -> np.ndarray:
        if len(self.E) == 0:
            return u
        return u - (u @ self.E.T - self.E @ self.p) @ self.E

    def _free_basis(self) -> np.ndarray:
        """(d, 3) orthonormal basis of the affine set's directions."""
        if len(self.E) == 0:
            return np.eye(3)
        _, _, Vt = np.linalg.svd(np.vstack([self.E, np.zeros((3 - len(self.E), 3))]))
        return Vt[len(self.E) :]

    @_cached
    def _gram_error(self) -> float:
        """Three slab normals: the largest entry of ``|N N^T - I|``.

        Shared by the name (Box within 1e-9) and :attr:`_orthogonal` (within 1e-12).
        """
        (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = self._N
        return max(
            abs(a0 * a0 + a1 * a1 + a2 * a2 - 1.0),
            abs(b0 * b0 + b1 * b1 + b2 * b2 - 1.0),
            abs(c0 * c0 + c1 * c1 + c2 * c2 - 1.0),
            abs(a0 * b0 + a1 * b1 + a2 * b2),
            abs(a0 * c0 + a1 * c1 + a2 * c2),
            abs(b0 * c0 + b1 * c1 + b2 * c2),
        )

    @_cached
    def _orthogonal(self) -> bool:
        """Slab normals orthonormal and within the affine set's directions."""
        N, E = self._N, self._E
        if not E and len(N) == 3:  # the Box test's Gram matrix, shared with the name
            return self._gram_error <= 1e-12
        for i, n in enumerate(N):
            for j, m in enumerate(N):
                target = 1.0 if i == j else 0.0
                if abs(n[0] * m[0] + n[1] * m[1] + n[2] * m[2] - target) > 1e-12:
                    return False
            for e in E:
                if abs(n[0] * e[0] + n[1] * e[1] + n[2] * e[2]) > 1e-12:
                    return False
        return True

    @cached_property
    def _candidates(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Active face sets as ``(N_s^T, bounds, P)``: the KKT point is ``a + (b - a N_s^T) P``.

        ``P = (G G^T)^-1 G F`` with ``G`` the active normals in the free coordinates
        ``F`` of the affine set; sets with both faces of one slab or dependent
        normals are skipped.
        """
        d = self.dof
        m = len(self.N)
        F = self._free_basis()
        faces = [(i, side) for i in range(m) for side in (0, 1)]
        out = []
        for size in range(1, min(d, m) + 1):
            for combo in itertools.combinations(faces, size):
                slabs = [i for i, _ in combo]
                if len(set(slabs)) < len(slabs):
                    continue
                bounds = np.array([self.hi[i] if side else self.lo[i] for i, side in combo])
                if not np.all(np.isfinite(bounds)):
                    continue
                G = self.N[slabs] @ F.T
                gram = G @ G.T
                if abs(np.linalg.det(gram)) < 1e-12:
                    continue
                NsT = np.ascontiguousarray(self.N[slabs].T)  # contiguous: matmul takes BLAS
                out.append((NsT, bounds, np.ascontiguousarray(np.linalg.solve(gram, G) @ F)))
        return out

    @cached_property
    def _normals_t(self) -> np.ndarray:
        return np.ascontiguousarray(self.N.T)

    @cached_property
    def _stacked(self) -> tuple[np.ndarray, np.ndarray, int]:
        """Every face set's KKT point and its slab values as one affine map of the input.

        For face set ``s`` the candidate is ``q A_s + c_s`` with ``A_s = I - N_s^T P``,
        ``c_s = bounds P``, and its slab values are ``q A_s N^T + c_s N^T``. Returns
        ``(M (3, (3 + m) S), offset ((3 + m) S,), S)`` with the columns in blocks of
        ``S`` (one entry per face set): the candidates' x, y, z, then each slab's value.
        """
        A, c = [], []
        for NsT, bounds, P in self._candidates:
            As = np.eye(3) - NsT @ P
            cs = bounds @ P
            A.append(np.hstack([As, As @ self._normals_t]))  # (3, 3 + m)
            c.append(np.concatenate([cs, cs @ self._normals_t]))
        S = len(A)
        M = np.ascontiguousarray(np.stack(A, axis=2).reshape(3, -1)) if S else np.zeros((3, 0))
        off = np.stack(c, axis=1).reshape(-1) if S else np.zeros(0)
        M.setflags(write=False)
        off.setflags(write=False)
        return M, off, S

    def _project_outside(self, q: np.ndarray) -> np.ndarray:
        """Nearest points of the set to ``q`` (n, 3) on the affine set, all outside.

        Every face set's KKT point is one column of a single affine map (written
        by einsum: BLAS threads cost more than a 3-term product); the feasible ones
        are compared at once and the closest kept (argmin over face sets, the first
        of equal ones). A point with no feasible candidate (cannot happen for a
        non-empty set) is returned unchanged.
        """
        M, off, S = self._stacked
        if S == 0:
            return q.copy()
        out = q.copy()
        chunk = max(256, _CHUNK // M.shape[1])  # about _CHUNK values per block
        for start in range(0, len(q), chunk):
            qc = q[start : start + chunk]
            y = np.einsum("ni,ij->nj", qc, M)  # no BLAS call for a 3-term product
            y += off
            ok = np.ones((len(qc), S), dtype=bool)
            for i, (lo, hi) in enumerate(zip(self._lo, self._hi, strict=True)):
                v = y[:, (3 + i) * S : (4 + i) * S]
                ok &= (v >= lo - _INSIDE) & (v <= hi + _INSIDE)
            dist = np.zeros((len(qc), S))
            for j in range(3):
                d = y[:, j * S : (j + 1) * S] - qc[:, j : j + 1]
                dist += d * d
            dist[~ok] = np.inf
            k = np.argmin(dist, axis=1)
            rows = np.arange(len(qc))
            found = np.isfinite(dist[rows, k])
            pick = np.stack([y[rows, j * S + k] for j in range(3)], axis=1)
            out[start : start + chunk][found] = pick[found]
        return out

    def project(self, u: np.ndarray) -> np.ndarray:
        """Nearest points: project on the affine set, then the closest feasible KKT point.

        The KKT points of every active face set (Table 3.2's parallelepiped faces,
        edges and vertices) are evaluated together as arrays and the closest
        feasible one is kept; points already inside are returned unchanged.
        """
        u = np.asarray(u, dtype=float)
        flat = u.reshape(-1, 3)
        a = self._to_affine(flat)
        if len(self.N) == 0:
            return a.reshape(u.shape)
        if self._orthogonal:  # slabs along orthonormal directions: clamp each coordinate
            v = a @ self._normals_t
            return (a + (np.clip(v, self.lo, self.hi) - v) @ self.N).reshape(u.shape)
        vals = a @ self._normals_t
        inside = np.all((vals >= self.lo - _INSIDE) & (vals <= self.hi + _INSIDE), axis=1)
        out = a.copy()
        todo = np.flatnonzero(~inside)
        if len(todo):
            out[todo] = self._project_outside(a[todo])
        return out.reshape(u.shape)

    def project_point(self, u: Vec) -> Vec:
        """Scalar twin of :meth:`project`: floats when the slabs are orthogonal (clamping)."""
        if not self._orthogonal:
            return _floats(self.project(np.array(u, dtype=float)))
        x, y, z = u
        p = self._p
        for e in self._E:  # onto the affine set
            g = (x - p[0]) * e[0] + (y - p[1]) * e[1] + (z - p[2]) * e[2]
            x, y, z = x - g * e[0], y - g * e[1], z - g * e[2]
        for n, lo, hi in zip(self._N, self._lo, self._hi, strict=True):
            v = x * n[0] + y * n[1] + z * n[2]
            g = (lo if v < lo else hi if v > hi else v) - v
            x, y, z = x + g * n[0], y + g * n[1], z + g * n[2]
        return (x, y, z)

    def shifted(self, v: np.ndarray) -> Polytope:
        """The polytope moved by ``v`` (bounds shifted along each normal)."""
        w0, w1, w2 = _floats(v)
        p = self._p
        out = type(self).__new__(type(self))  # same normals: no conversion, cached checks kept
        out._E, out._N, out.dof = self._E, self._N, self.dof
        out._p = out._closest((p[0] + w0, p[1] + w1, p[2] + w2))
        shift = [n0 * w0 + n1 * w1 + n2 * w2 for n0, n1, n2 in self._N]
        out._lo = [a + s for a, s in zip(self._lo, shift, strict=True)]
        out._hi = [b + s for b, s in zip(self._hi, shift, strict=True)]
        for key in ("name", "_orthogonal", "_gram_error"):
            if key in self.__dict__:
                out.__dict__[key] = self.__dict__[key]
        return out

    def point_at(self, s: np.ndarray) -> np.ndarray:
        """A point of the affine set from free coordinates ``s`` (N, dof), projected inside."""
        s = np.asarray(s, dtype=float)
        F = self._free_basis()
        return self.project(self.p + s[..., : self.dof] @ F)

    def sample(self, n: int, rng: np.random.Generator, extent: float = 1.0) -> np.ndarray:
        """``n`` points inside (rejection from a box around the centre, then projection)."""
        F = self._free_basis()
        centre = self.project(self.p)
        pts = centre + rng.uniform(-extent, extent, size=(n, self.dof)) @ F
        return self.project(pts)

    def mapped(self, M: np.ndarray, offset: np.ndarray) -> Polytope:
        """Image under ``x -> M x + offset``."""
        E = self.E @ M.T
        N = self.N @ M.T
        shift = N @ offset
        return Polytope(E, M @ self.p + offset, N, self.lo + shift, self.hi + shift)

    def params(self) -> dict[str, object]:
        """Slab: point, normal, min, max; boxes: centre, axes, lengths; otherwise the faces."""
        if self.name == "Slab":
            n = self.N[0]
            return {
                "point": [0.0, 0.0, 0.0],
                "normal": _list(n),
                "min": finite_or_none(self.lo[0]),
                "max": finite_or_none(self.hi[0]),
            }
        if self.name == "LineSegment":
            F = self._free_basis()[0]
            t_lo, t_hi = -math.inf, math.inf
            for n, lo, hi in zip(self.N, self.lo, self.hi, strict=True):
                c, base = float(n @ F), float(n @ self.p)
                a, b = sorted(((lo - base) / c, (hi - base) / c))
                t_lo, t_hi = max(t_lo, a), min(t_hi, b)
            if math.isfinite(t_lo) and math.isfinite(t_hi):
                return {"start": _list(self.p + t_lo * F), "end": _list(self.p + t_hi * F)}
            return {
                "point": _list(self.p),
                "direction": _list(F),
                "min": finite_or_none(t_lo),
                "max": finite_or_none(t_hi),
            }
        if self.name in ("InfiniteParallelepiped", "Parallelepiped", "Box"):
            return self._box_params()
        return {
            "point": _list(self.p),
            "equalityNormals": [_list(e) for e in self.E],
            "normals": [_list(n) for n in self.N],
            "min": [finite_or_none(x) for x in self.lo],
            "max": [finite_or_none(x) for x in self.hi],
        }

    def _box_params(self) -> dict[str, object]:
        m = len(self._N)
        lo_f, hi_f = self._lo, self._hi
        if m == 3 and self._orthogonal and all(map(math.isfinite, lo_f + hi_f)):
            (l0, l1, l2), (h0, h1, h2) = lo_f, hi_f
            m0, m1, m2 = (l0 + h0) / 2, (l1 + h1) / 2, (l2 + h2) / 2
            (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = self._N
            return {  # the centre sum_i mid_i n_i, written out in sum()'s order
                "point": [
                    0.0 + m0 * a0 + m1 * b0 + m2 * c0,
                    0.0 + m0 * a1 + m1 * b1 + m2 * c1,
                    0.0 + m0 * a2 + m1 * b2 + m2 * c2,
                ],
                "axes": [[a0, a1, a2], [b0, b1, b2], [c0, c1, c2]],
                "lengths": [h0 - l0, h1 - l1, h2 - l2],
            }
        N = self.N if m == 3 else np.vstack([self.N, normalize(np.cross(self.N[0], self.N[1]))])
        lo = np.append(self.lo, [0.0] * (3 - m))
        hi = np.append(self.hi, [0.0] * (3 - m))
        mid = np.where(
            np.isfinite(lo) & np.isfinite(hi),
            (lo + hi) / 2,
            np.where(np.isfinite(lo), lo, np.where(np.isfinite(hi), hi, 0.0)),
        )
        centre = np.linalg.solve(N, mid)
        dual = np.linalg.inv(N)  # columns: edge directions e_j with n_i . e_j = delta_ij
        axes, lengths = [], []
        for j in range(3):
            e = dual[:, j]
            axes.append(_list(normalize(e)))
            if j < m and np.isfinite(lo[j]) and np.isfinite(hi[j]):
                lengths.append(float((hi[j] - lo[j]) * np.linalg.norm(e)))
            else:
                lengths.append(None)
        return {"point": _list(centre), "axes": axes, "lengths": lengths}


def _radial(d: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    s = d @ axis
    return s, d - s[..., None] * axis


class ThickCylinder(TranslationManifold):
    """``r_min <= dist(x, axis) <= r_max`` and ``s_min <= (x - p) . a <= s_max`` (3 DoF).

    ``r_min`` may be 0 (a solid cylinder); axial bounds default to unbounded.
    """

    name = "ThickCylinder"
    dof = 3

    def __init__(
        self,
        p: np.ndarray,
        a: np.ndarray,
        r_min: float,
        r_max: float,
        s_min: float = -math.inf,
        s_max: float = math.inf,
    ) -> None:
        self.p = _vec(p)
        self.a = _vec(normalize(np.asarray(a, dtype=float)))
        self.r_min, self.r_max = float(r_min), float(r_max)
        self.s_min, self.s_max = float(s_min), float(s_max)

    @property
    def axis(self) -> np.ndarray:
        """The axis direction."""
        return self.a

    def project(self, u: np.ndarray) -> np.ndarray:
        """Clamp the axial coordinate and the radius (exact: a product set at each azimuth)."""
        u = np.asarray(u, dtype=float)
        s, radial = _radial(u - self.p, self.a)
        rho = np.sqrt(np.sum(radial * radial, axis=-1))
        s_new = np.clip(s, self.s_min, self.s_max)
        rho_new = np.clip(rho, self.r_min, self.r_max)
        unit = self._unit_radial(radial)
        return self.p + s_new[..., None] * self.a + rho_new[..., None] * unit

    def project_point(self, u: Vec) -> Vec:
        """:meth:`project` of one point in floats (the exact solver's residuals)."""
        (px, py, pz), (ax, ay, az) = self.p.tolist(), self.a.tolist()
        gx, gy, gz = u[0] - px, u[1] - py, u[2] - pz
        s = gx * ax + gy * ay + gz * az
        rx, ry, rz = gx - s * ax, gy - s * ay, gz - s * az
        rho = math.sqrt(rx * rx + ry * ry + rz * rz)
        s = min(max(s, self.s_min), self.s_max)
        rho_new = min(max(rho, self.r_min), self.r_max)
        if rho > DEGENERATE_NORM:
            rx, ry, rz = rx / rho, ry / rho, rz / rho
        else:  # on the axis: a fixed perpendicular, as _unit_radial
            rx, ry, rz = self.basis[0].tolist()
        return (px + s * ax + rho_new * rx, py + s * ay + rho_new * ry, pz + s * az + rho_new * rz)

    def point_at(self, s: np.ndarray) -> np.ndarray:
        """``(axial, radius offset in [0, 1], angle)`` -> point."""
        s = np.asarray(s, dtype=float)
        b1, b2 = self.basis
        rho = self.r_min + np.clip(s[..., 1], 0, 1) * (min(self.r_max, 1e3) - self.r_min)
        ang = s[..., 2]
        pts = (
            self.p
            + s[..., :1] * self.a
            + rho[..., None] * (np.cos(ang)[..., None] * b1 + np.sin(ang)[..., None] * b2)
        )
        return self.project(pts)

    def sample(self, n: int, rng: np.random.Generator, extent: float = 1.0) -> np.ndarray:
        """``n`` points inside (uniform parameters, bounded by ``extent`` where unbounded)."""
        lo = max(self.s_min, -extent)
        hi = min(self.s_max, extent)
        r_hi = min(self.r_max, self.r_min + extent)
        s = np.stack(
            [rng.uniform(lo, hi, n), rng.uniform(0, 1, n), rng.uniform(-np.pi, np.pi, n)], -1
        )
        rho = self.r_min + s[:, 1] * (r_hi - self.r_min)
        b1, b2 = self.basis
        return (
            self.p
            + s[:, :1] * self.a
            + rho[:, None] * (np.cos(s[:, 2])[:, None] * b1 + np.sin(s[:, 2])[:, None] * b2)
        )

    def mapped(self, M: np.ndarray, offset: np.ndarray) -> ThickCylinder:
        """Image under ``x -> M x + offset`` (a reflected axis keeps its axial bounds' sense)."""
        a_new = M @ self.a
        return ThickCylinder(
            M @ self.p + offset, a_new, self.r_min, self.r_max, self.s_min, self.s_max
        )

    def with_axial_bounds(self, s_min: float, s_max: float) -> ThickCylinder:
        """The same cylinder cut to ``s_min <= (x - p) . a <= s_max``."""
        return ThickCylinder(
            self.p, self.a, self.r_min, self.r_max, max(self.s_min, s_min), min(self.s_max, s_max)
        )

    def params(self) -> dict[str, object]:
        """Axis, radii and (when bounded) height."""
        out: dict[str, object] = {
            "point": _list(self.p),
            "direction": _list(self.a),
            "radiusMin": self.r_min,
            "radiusMax": finite_or_none(self.r_max),
        }
        if math.isfinite(self.s_min) or math.isfinite(self.s_max):
            out["axialMin"] = finite_or_none(self.s_min)
            out["axialMax"] = finite_or_none(self.s_max)
        return out


class Shell(TranslationManifold):
    """``r_min <= |x - p| <= r_max`` (3 DoF; a ball when ``r_min = 0``)."""

    name = "Shell"
    dof = 3

    def __init__(self, p: np.ndarray, r_min: float, r_max: float) -> None:
        self.p = _vec(p)
        self.r_min, self.r_max = float(r_min), float(r_max)

    def project(self, u: np.ndarray) -> np.ndarray:
        """Clamp the radius."""
        u = np.asarray(u, dtype=float)
        d = u - self.p
        r = np.sqrt(np.sum(d * d, axis=-1))
        ok = r > DEGENERATE_NORM
        unit = np.where(ok[..., None], d / np.where(ok, r, 1.0)[..., None], [1.0, 0.0, 0.0])
        return self.p + np.clip(r, self.r_min, self.r_max)[..., None] * unit

    def point_at(self, s: np.ndarray) -> np.ndarray:
        """``(radius fraction in [0, 1], azimuth, polar)`` -> point."""
        s = np.asarray(s, dtype=float)
        r = self.r_min + np.clip(s[..., 0], 0, 1) * (min(self.r_max, 1e3) - self.r_min)
        a, b = s[..., 1], s[..., 2]
        d = np.stack([np.cos(a) * np.sin(b), np.sin(a) * np.sin(b), np.cos(b)], -1)
        return self.p + r[..., None] * d

    def sample(self, n: int, rng: np.random.Generator, extent: float = 1.0) -> np.ndarray:
        """``n`` points inside (radius uniform in the bounds, direction uniform)."""
        r = rng.uniform(self.r_min, min(self.r_max, self.r_min + extent), n)
        return self.p + r[:, None] * normalize(rng.normal(size=(n, 3)))

    def mapped(self, M: np.ndarray, offset: np.ndarray) -> Shell:
        """The image shell."""
        return Shell(M @ self.p + offset, self.r_min, self.r_max)

    def params(self) -> dict[str, object]:
        """Centre and radii."""
        return {
            "point": _list(self.p),
            "radiusMin": self.r_min,
            "radiusMax": finite_or_none(self.r_max),
        }


class Annulus(TranslationManifold):
    """Points of the plane ``(p, n)`` at a distance in ``[r_min, r_max]`` from ``p`` (2 DoF)."""

    name = "Annulus"
    dof = 2

    def __init__(self, p: np.ndarray, n: np.ndarray, r_min: float, r_max: float) -> None:
        self.p = _vec(p)
        self.n = _vec(normalize(np.asarray(n, dtype=float)))
        self.r_min, self.r_max = float(r_min), float(r_max)

    @property
    def axis(self) -> np.ndarray:
        """The normal."""
        return self.n

    def tangent(self, u: np.ndarray) -> np.ndarray:
        """Two in-plane directions."""
        return np.array(self.basis)

    def project(self, u: np.ndarray) -> np.ndarray:
        """Drop onto the plane, clamp the radius."""
        u = np.asarray(u, dtype=float)
        _, radial = _radial(u - self.p, self.n)
        rho = np.sqrt(np.sum(radial * radial, axis=-1))
        return self.p + np.clip(rho, self.r_min, self.r_max)[..., None] * self._unit_radial(radial)

    def point_at(self, s: np.ndarray) -> np.ndarray:
        """``(radius fraction, angle)`` -> point."""
        s = np.asarray(s, dtype=float)
        b1, b2 = self.basis
        r = self.r_min + np.clip(s[..., 0], 0, 1) * (min(self.r_max, 1e3) - self.r_min)
        return self.p + r[..., None] * (
            np.cos(s[..., 1])[..., None] * b1 + np.sin(s[..., 1])[..., None] * b2
        )

    def sample(self, n: int, rng: np.random.Generator, extent: float = 1.0) -> np.ndarray:
        """``n`` points inside."""
        s = np.stack([rng.uniform(0, 1, n), rng.uniform(-np.pi, np.pi, n)], -1)
        if not math.isfinite(self.r_max):
            s[:, 0] *= extent / 1e3
        return self.point_at(s)

    def mapped(self, M: np.ndarray, offset: np.ndarray) -> Annulus:
        """The image annulus."""
        return Annulus(M @ self.p + offset, M @ self.n, self.r_min, self.r_max)

    def params(self) -> dict[str, object]:
        """Centre, normal and radii."""
        return {
            "point": _list(self.p),
            "normal": _list(self.n),
            "radiusMin": self.r_min,
            "radiusMax": finite_or_none(self.r_max),
        }


class Ellipse(TranslationManifold):
    """An ellipse (1 DoF): a plane cutting a cylinder obliquely (Table 3.2).

    Centre ``p``, plane normal ``n``, semi-axis ``a`` along ``u`` and ``b``
    along ``n x u``. Projection: the closest point from the root of the
    distance function's derivative (Eberly's method): 30 bisection halvings, then
    Newton steps from the bracket's lower end (monotone on this convex function),
    exact to rounding.
    """

    name = "Ellipse"
    dof = 1

    def __init__(self, p: np.ndarray, n: np.ndarray, major: np.ndarray, a: float, b: float):
        self.p = _vec(p)
        self.n = _vec(normalize(np.asarray(n, dtype=float)))
        u = np.asarray(major, dtype=float)
        u = normalize(u - (u @ self.n) * self.n)
        self.u = _vec(u)
        self.v = _vec(np.cross(self.n, u))
        self.a, self.b = float(a), float(b)

    @property
    def axis(self) -> np.ndarray:
        """The normal."""
        return self.n

    def tangent(self, u: np.ndarray) -> np.ndarray:
        """The ellipse's tangent at the projection of ``u``."""
        q = self.project(np.asarray(u, dtype=float)) - self.p
        t = np.arctan2((q @ self.v) / self.b, (q @ self.u) / self.a)
        d = -self.a * np.sin(t) * self.u + self.b * np.cos(t) * self.v
        return normalize(d)[None, :]

    def project(self, x: np.ndarray) -> np.ndarray:
        """Nearest points on the ellipse (vectorised bisection in the first quadrant)."""
        x = np.asarray(x, dtype=float)
        d = x - self.p
        y0 = np.abs(d @ self.u)
        y1 = np.abs(d @ self.v)
        su, sv = np.sign(d @ self.u), np.sign(d @ self.v)
        su = np.where(su == 0, 1.0, su)
        sv = np.where(sv == 0, 1.0, sv)
        e0, e1 = self.a, self.b
        swap = e1 > e0
        if swap:
            e0, e1, y0, y1 = e1, e0, y1, y0
        x0, x1 = self._closest_quadrant(e0, e1, y0, y1)
        if swap:
            x0, x1 = x1, x0
        return self.p + (su * x0)[..., None] * self.u + (sv * x1)[..., None] * self.v

    @staticmethod
    def _closest_quadrant(e0: float, e1: float, y0: np.ndarray, y1: np.ndarray):
        """Closest point to (y0, y1) >= 0 on x0^2/e0^2 + x1^2/e1^2 = 1, with e0 >= e1."""
        x0 = np.empty_like(y0)
        x1 = np.empty_like(y1)
        pos = y1 > 0
        # generic case (y1 > 0): find t with F(t) = (e0 y0/(t+e0^2))^2 + (e1 y1/(t+e1^2))^2 = 1
        z0 = np.where(pos, y0 / e0, 0.0)
        z1 = np.where(pos, y1 / e1, 1.0)
        r0 = (e0 / e1) ** 2
        g = z0**2 + z1**2 - 1
        n0 = r0 * z0
        s0 = z1 - 1
        s1 = np.where(g < 0, 0.0, np.sqrt(n0**2 + z1**2) - 1)
        for _ in range(_HALVINGS):
            s = (s0 + s1) / 2
            ratio0 = n0 / (s + r0)
            ratio1 = z1 / (s + 1)
            gs = ratio0**2 + ratio1**2 - 1
            s0 = np.where(gs < 0, s0, s)
            s1 = np.where(gs < 0, s, s1)
        # F(s) is convex and decreasing, F(s0) >= 0: Newton from s0 climbs to the root
        # without overshooting (quadratically, from a bracket already 2^-30 wide)
        s = s0
        for _ in range(_NEWTON):
            ratio0 = n0 / (s + r0)
            ratio1 = z1 / (s + 1)
            f = ratio0**2 + ratio1**2 - 1
            df = -2 * (ratio0**2 / (s + r0) + ratio1**2 / (s + 1))
            s = np.minimum(s - f / np.where(df < 0, df, -1.0), s1)
        t = s * e1**2
        gx0 = r0 * y0 / (t / e1**2 + r0)
        gx1 = y1 / (t / e1**2 + 1)
        x0[pos] = gx0[pos]
        x1[pos] = gx1[pos]
        # y1 == 0: on the major axis
        zero = ~pos
        num = e0 * y0
        den = e0**2 - e1**2
        inner = zero & (num < den)
        xde = np.where(inner, num / np.where(den > 0, den, 1.0), 1.0)
        x0[inner] = e0 * xde[inner]
        x1[inner] = e1 * np.sqrt(np.maximum(1 - xde[inner] ** 2, 0.0))
        outer = zero & ~inner
        x0[outer] = e0
        x1[outer] = 0.0
        return x0, x1

    def point_at(self, s: np.ndarray) -> np.ndarray:
        """``p + a cos t u + b sin t v``."""
        t = np.asarray(s, dtype=float)[..., 0]
        return (
            self.p
            + (self.a * np.cos(t))[..., None] * self.u
            + (self.b * np.sin(t))[..., None] * self.v
        )

    def _sample_params(self, n: int, rng: np.random.Generator, extent: float) -> np.ndarray:
        return rng.uniform(-np.pi, np.pi, size=(n, 1))

    def mapped(self, M: np.ndarray, offset: np.ndarray) -> Ellipse:
        """The image ellipse."""
        return Ellipse(M @ self.p + offset, M @ self.n, M @ self.u, self.a, self.b)

    def params(self) -> dict[str, object]:
        """Centre, normal, major axis direction, semi-axes."""
        return {
            "point": _list(self.p),
            "normal": _list(self.n),
            "majorAxis": _list(self.u),
            "a": self.a,
            "b": self.b,
        }


class CylinderIntersection(TranslationManifold):
    """Points inside several thick cylinders with parallel axes, between axial bounds (3 DoF).

    Arises when distance bands from one fixed axis hold for several body
    points (the cup grasp of thesis Fig. 4.5): each band is a thick cylinder
    about the same direction ``a`` but, seen from the anchor, about a shifted
    axis. In the plane normal to ``a`` the set is an intersection of annuli.

    Projection (exact): the axial coordinate is clamped; in the normal plane
    the closest point is the input itself if inside, else on one boundary
    circle (radial projection) or at a crossing of two boundary circles;
    every candidate is tested and the closest admissible one kept.

    Args:
        a: (3,) common axis direction.
        centres: (k, 3) a point on each axis.
        r_min: (k,) inner radii (0 for solid).
        r_max: (k,) outer radii (may be inf).
        s_min: lower bound of ``a . x`` (may be -inf).
        s_max: upper bound of ``a . x`` (may be +inf).
    """

    name = "CylinderIntersection"
    dof = 3

    def __init__(
        self,
        a: np.ndarray,
        centres: np.ndarray,
        r_min: np.ndarray,
        r_max: np.ndarray,
        s_min: float = -math.inf,
        s_max: float = math.inf,
    ) -> None:
        self.a = _vec(normalize(np.asarray(a, dtype=float)))
        c = np.asarray(centres, dtype=float).reshape(-1, 3)
        self.c = _vec(c - np.outer(c @ self.a, self.a))  # axis points in the plane a . x = 0
        self.r_min = _vec(np.asarray(r_min, dtype=float).reshape(-1))
        self.r_max = _vec(np.asarray(r_max, dtype=float).reshape(-1))
        self.s_min, self.s_max = float(s_min), float(s_max)

    @property
    def axis(self) -> np.ndarray:
        """The common axis direction."""
        return self.a

    def _inside_2d(self, q: np.ndarray) -> np.ndarray:
        """Mask (...) of points (..., 3) inside every annulus."""
        diff = q[..., None, :] - self.c
        d = np.sqrt(np.sum(diff * diff, axis=-1))
        return np.all((d >= self.r_min - 1e-12) & (d <= self.r_max + 1e-12), axis=-1)

    @cached_property
    def _circles(self) -> tuple[np.ndarray, np.ndarray]:
        """Centres (m, 3) and radii (m,) of the boundary circles."""
        cs, rs = [], []
        for c, lo, hi in zip(self.c, self.r_min, self.r_max, strict=True):
            if lo > 0:
                cs.append(c)
                rs.append(float(lo))
            if math.isfinite(hi):
                cs.append(c)
                rs.append(float(hi))
        return np.array(cs).reshape(-1, 3), np.array(rs)

    @cached_property
    def _crossings(self) -> np.ndarray:
        """All pairwise crossing points (p, 3) of the boundary circles (plane a . x = 0)."""
        cs, rs = self._circles
        pts = []
        for i, j in itertools.combinations(range(len(rs)), 2):
            d = cs[j] - cs[i]
            dist = float(np.sqrt(d @ d))
            r1, r2 = rs[i], rs[j]
            if dist <= 1e-12 or dist > r1 + r2 or dist < abs(r1 - r2):
                continue
            x = (dist**2 + r1**2 - r2**2) / (2 * dist)
            h = math.sqrt(max(r1**2 - x**2, 0.0))
            e = d / dist
            f = np.array(
                [
                    self.a[1] * e[2] - self.a[2] * e[1],
                    self.a[2] * e[0] - self.a[0] * e[2],
                    self.a[0] * e[1] - self.a[1] * e[0],
                ]
            )
            pts += [cs[i] + x * e + h * f, cs[i] + x * e - h * f]
        return np.array(pts).reshape(-1, 3)

    @cached_property
    def _feasible_crossings(self) -> np.ndarray:
        """The crossing points that lie in every annulus (only they can be nearest)."""
        pts = self._crossings
        return pts[self._inside_2d(pts)] if len(pts) else pts

    @cached_property
    def _plane(self) -> dict[str, np.ndarray]:
        """Everything input-independent, in in-plane coordinates along ``basis`` (2 D)."""
        B = np.array(self.basis)  # (2, 3)
        cs, rs = self._circles
        centres = self.c @ B.T  # (k, 2)
        owner = []  # the annulus whose centre each boundary circle has
        for i, (lo, hi) in enumerate(zip(self.r_min, self.r_max, strict=True)):
            owner += [i] * (int(lo > 0) + int(math.isfinite(hi)))
        circ = centres[owner].reshape(-1, 2)  # (m, 2)
        gap = circ[:, None, :] - centres[None, :, :]  # (m, k, 2): circle centre - annulus centre
        out = {
            "B": B,
            "centres": centres,
            "lo2": np.maximum(self.r_min - 1e-12, 0.0) ** 2,
            "hi2": (self.r_max + 1e-12) ** 2,
            "circ": circ,
            "r": rs,
            # |c_j + r_j e - c_l|^2 = base_jl + 2 r_j e . gap_jl for a unit e
            "base": np.sum(gap * gap, axis=-1) + rs[:, None] ** 2,
            "gap2r": 2 * rs[:, None, None] * gap,
            "cross": self._feasible_crossings @ B.T,  # (p, 2)
        }
        for v in out.values():
            v.setflags(write=False)
        return out

    def project(self, u: np.ndarray) -> np.ndarray:
        """Nearest points (see the class docstring); NaN where the set is empty.

        Vectorised closed forms in the normal plane: the input, its radial
        projection onto every boundary circle and every feasible crossing of two
        circles are evaluated as arrays (squared distances and the annuli tests
        from the input's distances to the centres), and the closest feasible one
        is kept (argmin, the first of equal ones).
        """
        u = np.asarray(u, dtype=float)
        flat = u.reshape(-1, 3)
        n = len(flat)
        s = flat @ self.a
        q = flat - np.outer(s, self.a)
        g = self._plane
        B = g["B"]
        x, y = q @ B[0], q @ B[1]
        inside = np.ones(n, dtype=bool)
        for (cx, cy), lo2, hi2 in zip(g["centres"], g["lo2"], g["hi2"], strict=True):
            d2 = (x - cx) ** 2 + (y - cy) ** 2
            inside &= (d2 >= lo2) & (d2 <= hi2)
        out = q.copy()
        todo = np.flatnonzero(~inside)
        if len(todo):
            out[todo] = self._project_outside_2d(x[todo], y[todo]) @ B
        out = out + np.outer(np.clip(s, self.s_min, self.s_max), self.a)
        return out.reshape(u.shape)

    def _project_outside_2d(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Closest feasible candidate (t, 2) to in-plane points ``(x, y)`` (t,) outside the set.

        NaN rows where no candidate is feasible (an empty intersection).
        """
        g = self._plane
        circ, r = g["circ"], g["r"]
        m, t = len(r), len(x)
        rx = x[:, None] - circ[:, 0]  # (t, m): from each boundary circle's centre
        ry = y[:, None] - circ[:, 1]
        nr = np.sqrt(rx * rx + ry * ry)
        ok_n = nr > DEGENERATE_NORM
        inv = 1.0 / np.where(ok_n, nr, 1.0)
        ux = np.where(ok_n, rx * inv, 1.0)  # unit radial; basis[0] at a centre
        uy = np.where(ok_n, ry * inv, 0.0)
        ok = np.ones((t, m), dtype=bool)
        for a in range(len(g["lo2"])):  # the circle candidates inside annulus a
            dd = g["base"][:, a] + ux * g["gap2r"][:, a, 0] + uy * g["gap2r"][:, a, 1]
            ok &= (dd >= g["lo2"][a]) & (dd <= g["hi2"][a])
        cross = g["cross"]
        dist = np.empty((t, m + len(cross)))
        dist[:, :m] = np.where(ok, (nr - r) ** 2, np.inf)
        for j, (px, py) in enumerate(cross):
            dist[:, m + j] = (x - px) ** 2 + (y - py) ** 2
        res = np.full((t, 2), np.nan)
        if dist.shape[1] == 0:
            return res
        k = np.argmin(dist, axis=1)
        rows = np.arange(t)
        found = np.isfinite(dist[rows, k])
        on_c = found & (k < m)
        kc = k[on_c]
        res[on_c, 0] = circ[kc, 0] + r[kc] * ux[on_c, kc]
        res[on_c, 1] = circ[kc, 1] + r[kc] * uy[on_c, kc]
        on_x = found & (k >= m)
        res[on_x] = cross[k[on_x] - m]
        return res

    def is_empty(self) -> bool:
        """True if no point lies in every annulus (the projection then has no candidate).

        Closed form, in floats: a non-empty intersection of annuli other than the
        whole plane has a boundary point, on some boundary circle. The part of a
        circle inside the set is cut only at its crossings with the other
        circles, so it either contains a crossing (the end of an arc; closed
        sets) or is the whole circle. The set is therefore non-empty if and only
        if a pairwise crossing or, for a circle that crosses no other, one of its
        points lies in every annulus (with the projection's slack of 1e-12).
        """
        centres = self.c.tolist()
        r_min, r_max = self.r_min.tolist(), self.r_max.tolist()
        circles = []  # (centre, radius) of every boundary circle
        for c, lo, hi in zip(centres, r_min, r_max, strict=True):
            if lo > 0:
                circles.append((c, lo))
            if math.isfinite(hi):
                circles.append((c, hi))
        if not circles:
            return False  # the whole plane
        bounds = [
            (c, max(lo - _INSIDE, 0.0) ** 2, (hi + _INSIDE) ** 2)
            for c, lo, hi in zip(centres, r_min, r_max, strict=True)
        ]

        def inside(p: list[float]) -> bool:
            for c, lo2, hi2 in bounds:
                dx, dy, dz = p[0] - c[0], p[1] - c[1], p[2] - c[2]
                dd = dx * dx + dy * dy + dz * dz
                if dd < lo2 or dd > hi2:
                    return False
            return True

        a = self.a.tolist()
        crossed = [False] * len(circles)
        for i, j in itertools.combinations(range(len(circles)), 2):
            (ci, r1), (cj, r2) = circles[i], circles[j]
            d = [cj[0] - ci[0], cj[1] - ci[1], cj[2] - ci[2]]
            dist = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
            if dist <= 1e-12 or dist > r1 + r2 or dist < abs(r1 - r2):
                continue
            crossed[i] = crossed[j] = True
            x = (dist * dist + r1 * r1 - r2 * r2) / (2 * dist)
            h = math.sqrt(max(r1 * r1 - x * x, 0.0))
            e = [v / dist for v in d]
            f = [a[1] * e[2] - a[2] * e[1], a[2] * e[0] - a[0] * e[2], a[0] * e[1] - a[1] * e[0]]
            for sg in (h, -h):
                if inside([ci[k] + x * e[k] + sg * f[k] for k in range(3)]):
                    return False
        b = self.basis[0].tolist()  # any in-plane direction
        for (c, r), cut in zip(circles, crossed, strict=True):
            if not cut and inside([c[k] + r * b[k] for k in range(3)]):
                return False
        return True

    def point_at(self, s: np.ndarray) -> np.ndarray:
        """Free coordinates (axial, two in-plane) -> projected point."""
        s = np.asarray(s, dtype=float)
        b1, b2 = self.basis
        return self.project(s[..., :1] * self.a + s[..., 1:2] * b1 + s[..., 2:3] * b2 + self.c[0])

    def sample(self, n: int, rng: np.random.Generator, extent: float = 1.0) -> np.ndarray:
        """``n`` points of the set (random points near the axes, projected)."""
        lo = max(self.s_min, -extent)
        hi = min(self.s_max, extent)
        reach = float(np.max(np.minimum(self.r_max, extent)))
        b1, b2 = self.basis
        xy = rng.uniform(-reach, reach, size=(n, 2))
        pts = self.c[0] + xy[:, :1] * b1 + xy[:, 1:] * b2 + rng.uniform(lo, hi, n)[:, None] * self.a
        return self.project(pts)

    def mapped(self, M: np.ndarray, offset: np.ndarray) -> CylinderIntersection:
        """Image under ``x -> M x + offset``."""
        a_new = M @ self.a  # a_new . (M x + offset) = a . x + a_new . offset
        shift = float(a_new @ offset)
        return CylinderIntersection(
            a_new,
            self.c @ M.T + offset,
            self.r_min,
            self.r_max,
            self.s_min + shift,
            self.s_max + shift,
        )

    def with_axial_bounds(self, s_min: float, s_max: float) -> CylinderIntersection:
        """The same set cut to ``s_min <= a . x <= s_max``."""
        return CylinderIntersection(
            self.a, self.c, self.r_min, self.r_max, max(self.s_min, s_min), min(self.s_max, s_max)
        )

    def params(self) -> dict[str, object]:
        """Axis direction, axis points and radii, axial bounds of ``a . x``."""
        return {
            "direction": _list(self.a),
            "points": [_list(c) for c in self.c],
            "radiusMin": [float(r) for r in self.r_min],
            "radiusMax": [finite_or_none(r) for r in self.r_max],
            "axialMin": finite_or_none(self.s_min),
            "axialMax": finite_or_none(self.s_max),
        }
