"""Single 3-vectors as plain float tuples: the scalar twin of :mod:`rotations`.

The exact solver's constraint processing works on a handful of vectors per
solve, where numpy's per-call cost (about a microsecond) dominates the
arithmetic. These functions do the same maths on ``(x, y, z)`` tuples; the
tests check them against the batched numpy versions.
"""

from __future__ import annotations

import math

import numpy as np

from cstr.solver.geometry.tolerances import DEGENERATE_NORM

__all__ = [
    "Vec",
    "vec",
    "dot",
    "cross",
    "norm",
    "unit",
    "normalized",
    "LazyArray",
    "scale",
    "add",
    "sub",
    "angle",
    "matvec",
    "matmul",
    "transpose_matmul",
    "any_perpendicular",
    "perpendicular_basis",
    "axis_angle",
    "minimal_rotation",
    "two_vector_pair_rotation",
    "two_vector_pair_rows",
]

Mat = list[list[float]]

Vec = tuple[float, float, float]


def vec(v: np.ndarray | Vec) -> Vec:
    """A float tuple from a (3,) array or sequence (a tuple is taken as it is)."""
    if type(v) is tuple:
        return v
    x, y, z = v.tolist() if isinstance(v, np.ndarray) else v
    return (float(x), float(y), float(z))


def dot(a: Vec, b: Vec) -> float:
    """``a . b``."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross(a: Vec, b: Vec) -> Vec:
    """``a x b``."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def norm(a: Vec) -> float:
    """``|a|``."""
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


def unit(a: Vec) -> Vec:
    """``a / |a|`` (the zero vector stays zero)."""
    n = norm(a)
    return (a[0] / n, a[1] / n, a[2] / n) if n > 0 else (0.0, 0.0, 0.0)


def normalized(a: Vec) -> Vec:
    """``a / |a|``, zero below ``DEGENERATE_NORM`` (the rule of ``rotations.normalize``)."""
    n = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    if n <= DEGENERATE_NORM:
        return (0.0, 0.0, 0.0)
    return (a[0] / n, a[1] / n, a[2] / n)


class LazyArray:
    """A read-only array attribute built on first use from the float attribute ``source``.

    Objects built by the thousand for one pose (manifolds of the exact solver) keep
    their vectors as floats; batch code reads the array, which is then stored in the
    instance, so later reads cost a plain attribute lookup.
    """

    def __init__(self, source: str) -> None:
        self.source = source

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    def __get__(self, obj: object, owner: type | None = None) -> np.ndarray:
        if obj is None:
            return self  # type: ignore[return-value]
        out = np.array(getattr(obj, self.source), dtype=float)
        out.setflags(write=False)
        obj.__dict__[self.name] = out
        return out


def scale(s: float, a: Vec) -> Vec:
    """``s a``."""
    return (s * a[0], s * a[1], s * a[2])


def add(a: Vec, b: Vec) -> Vec:
    """``a + b``."""
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def sub(a: Vec, b: Vec) -> Vec:
    """``a - b``."""
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def angle(a: Vec, b: Vec) -> float:
    """Angle (rad, in [0, pi]) between ``a`` and ``b``, as ``atan2(|a x b|, a . b)``."""
    return math.atan2(norm(cross(a, b)), dot(a, b))


def matvec(R: list[list[float]], a: Vec) -> Vec:
    """``R a`` with ``R`` as nested lists (3 x 3)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
    x, y, z = a
    return (
        r00 * x + r01 * y + r02 * z,
        r10 * x + r11 * y + r12 * z,
        r20 * x + r21 * y + r22 * z,
    )


def matmul(A: Mat, B: Mat) -> Mat:
    """``A B`` for 3 x 3 nested lists."""
    (b00, b01, b02), (b10, b11, b12), (b20, b21, b22) = B
    (a0, a1, a2), (c0, c1, c2), (d0, d1, d2) = A
    return [
        [
            a0 * b00 + a1 * b10 + a2 * b20,
            a0 * b01 + a1 * b11 + a2 * b21,
            a0 * b02 + a1 * b12 + a2 * b22,
        ],
        [
            c0 * b00 + c1 * b10 + c2 * b20,
            c0 * b01 + c1 * b11 + c2 * b21,
            c0 * b02 + c1 * b12 + c2 * b22,
        ],
        [
            d0 * b00 + d1 * b10 + d2 * b20,
            d0 * b01 + d1 * b11 + d2 * b21,
            d0 * b02 + d1 * b12 + d2 * b22,
        ],
    ]


def transpose_matmul(A: Mat, B: Mat) -> Mat:
    """``A^T B`` for 3 x 3 nested lists (entry ``ij``: ``A0i B0j + A1i B1j + A2i B2j``)."""
    (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = A
    (g00, g01, g02), (g10, g11, g12), (g20, g21, g22) = B
    return [
        [
            a0 * g00 + b0 * g10 + c0 * g20,
            a0 * g01 + b0 * g11 + c0 * g21,
            a0 * g02 + b0 * g12 + c0 * g22,
        ],
        [
            a1 * g00 + b1 * g10 + c1 * g20,
            a1 * g01 + b1 * g11 + c1 * g21,
            a1 * g02 + b1 * g12 + c1 * g22,
        ],
        [
            a2 * g00 + b2 * g10 + c2 * g20,
            a2 * g01 + b2 * g11 + c2 * g21,
            a2 * g02 + b2 * g12 + c2 * g22,
        ],
    ]


def any_perpendicular(v: Vec) -> Vec:
    """A unit vector perpendicular to unit ``v`` (the rule of ``rotations.any_perpendicular``)."""
    x, y, z = v
    ax, ay, az = abs(x), abs(y), abs(z)
    if ax <= ay and ax <= az:  # cross with e_x
        c = (0.0, z, -y)
    elif ay <= az:  # cross with e_y
        c = (-z, 0.0, x)
    else:  # cross with e_z
        c = (y, -x, 0.0)
    return unit(c)


def perpendicular_basis(n: Vec) -> tuple[Vec, Vec]:
    """``(n_perp1, n_perp2)`` of ``rotations.perpendicular_basis`` (same rule) for one ``n``."""
    x, y, z = n
    n1 = math.sqrt(x * x + y * y + z * z)
    u = (x / n1, y / n1, z / n1) if n1 > DEGENERATE_NORM else (0.0, 0.0, 0.0)
    p1 = any_perpendicular(u)
    return p1, cross(u, p1)


def axis_angle(u: Vec, phi: float) -> Mat:
    """R_AA(u, phi) of thesis eq. (A.1) for a unit axis, as nested lists."""
    ux, uy, uz = u
    c, s = math.cos(phi), math.sin(phi)
    a = 1.0 - c
    return [
        [a * ux * ux + c, a * ux * uy - uz * s, a * ux * uz + uy * s],
        [a * ux * uy + uz * s, a * uy * uy + c, a * uy * uz - ux * s],
        [a * ux * uz - uy * s, a * uy * uz + ux * s, a * uz * uz + c],
    ]


def minimal_rotation(v_from: Vec, v_to: Vec) -> Mat:
    """The smallest rotation taking unit ``v_from`` onto unit ``v_to`` (nested lists).

    For opposite vectors the axis is :func:`any_perpendicular` of ``v_from``,
    as in ``rotations.minimal_rotation``.
    """
    k = cross(v_from, v_to)
    s = norm(k)
    axis = scale(1.0 / s, k) if s > DEGENERATE_NORM else any_perpendicular(v_from)
    return axis_angle(axis, math.atan2(s, dot(v_from, v_to)))


def two_vector_pair_rotation(a: Vec, b: Vec, d: Vec, e: Vec) -> np.ndarray:
    """R_vv((a, b) -> (d, e)) of thesis eqs. (A.2)-(A.4) for one pair of pairs: (3, 3)."""
    return np.array(two_vector_pair_rows(a, b, d, e))


def _pair_frame(a: Vec, b: Vec) -> tuple[float, ...]:
    """The orthonormal frame ``(a', b', a' x b')`` of eq. (A.2), flattened (9 floats).

    ``a' = unit(a)``, ``b' = unit(b - (a' . b) a')``, written out in the operations
    (and order) of :func:`unit`, :func:`dot`, :func:`scale`, :func:`sub`, :func:`cross`.
    """
    x, y, z = a
    n = math.sqrt(x * x + y * y + z * z)
    a0, a1, a2 = (x / n, y / n, z / n) if n > 0 else (0.0, 0.0, 0.0)
    s = a0 * b[0] + a1 * b[1] + a2 * b[2]
    x, y, z = b[0] - s * a0, b[1] - s * a1, b[2] - s * a2
    n = math.sqrt(x * x + y * y + z * z)
    b0, b1, b2 = (x / n, y / n, z / n) if n > 0 else (0.0, 0.0, 0.0)
    return a0, a1, a2, b0, b1, b2, a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


def two_vector_pair_rows(a: Vec, b: Vec, d: Vec, e: Vec) -> Mat:
    """:func:`two_vector_pair_rotation` as nested lists (3 x 3)."""
    # dst^T src with the bases as rows: src (a, ba, a x ba), dst (d, ed, d x ed)
    a0, a1, a2, b0, b1, b2, c0, c1, c2 = _pair_frame(a, b)
    d0, d1, d2, e0, e1, e2, f0, f1, f2 = _pair_frame(d, e)
    return [
        [d0 * a0 + e0 * b0 + f0 * c0, d0 * a1 + e0 * b1 + f0 * c1, d0 * a2 + e0 * b2 + f0 * c2],
        [d1 * a0 + e1 * b0 + f1 * c0, d1 * a1 + e1 * b1 + f1 * c1, d1 * a2 + e1 * b2 + f1 * c2],
        [d2 * a0 + e2 * b0 + f2 * c0, d2 * a1 + e2 * b1 + f2 * c1, d2 * a2 + e2 * b2 + f2 * c2],
    ]
