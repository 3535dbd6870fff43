"""Intersection of affine sets (points, lines, planes), one linear equation at a time.

Each set is a few equations ``n . x = v`` with unit ``n``. The accumulator
keeps an orthonormal basis of the equations seen so far (Gram-Schmidt) and
the minimum-norm point satisfying all of them, so each new equation is
classified at once as *independent* (it cuts the set down), *redundant* (it
holds already) or *contradictory*. This is the affine part of the
combination rules of thesis Table 3.2 (plane with plane -> line, plane with
line -> point, ...) and the anchor choice of the exact solver. Plain floats:
the sets are tiny and numpy's per-call cost would dominate.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from cstr.solver.geometry import vec3 as v3
from cstr.solver.geometry.tolerances import ANGLE_TOL, LENGTH_TOL

__all__ = ["AffineAccumulator", "affine_rows"]

Vec = tuple[float, float, float]


def affine_rows(
    kind: str, point: np.ndarray | Vec, axis: np.ndarray | Vec | None
) -> list[tuple[Vec, float]]:
    """Equations ``n . x = v`` of a ``point``, ``line`` (axis = direction) or ``plane`` (normal).

    ``point`` and ``axis`` are (3,) arrays or float triples; a line's two rows are
    the normals of ``rotations.perpendicular_basis`` of its direction.
    """
    p0, p1, p2 = v3.vec(point)
    if kind == "point":
        return [((1.0, 0.0, 0.0), p0), ((0.0, 1.0, 0.0), p1), ((0.0, 0.0, 1.0), p2)]
    n = v3.vec(axis)
    normals = (n,) if kind == "plane" else v3.perpendicular_basis(n)
    return [(m, m[0] * p0 + m[1] * p1 + m[2] * p2) for m in normals]


class AffineAccumulator:
    """The intersection of the equations added so far.

    Attributes:
        basis: orthonormal normals of the independent equations, with the name
            of the set each came from.
        x: the point of the intersection closest to the origin.
    """

    def __init__(self) -> None:
        self.basis: list[tuple[Vec, str]] = []
        self.x = [0.0, 0.0, 0.0]

    @property
    def rank(self) -> int:
        """Number of independent equations (3 - DoF of the intersection)."""
        return len(self.basis)

    def add(self, rows: Iterable[tuple[Vec, float]], source: str) -> tuple[str, str | None]:
        """Add one set's equations.

        Returns:
            ``("reduced", None)`` if the set cut the intersection down,
            ``("redundant", None)`` if it held already, or
            ``("contradicts", other)`` with the name of the set it contradicts.
        """
        reduced = False
        x0, x1, x2 = self.x
        basis = self.basis
        for n, v in rows:
            n0, n1, n2 = n
            gap = v - (n0 * x0 + n1 * x1 + n2 * x2)
            if len(basis) == 3:  # a point already: every equation is dependent
                if abs(gap) > 10 * LENGTH_TOL:
                    return "contradicts", self._closest_source(n)
                continue
            r0, r1, r2 = n0, n1, n2
            for (e0, e1, e2), _ in basis:
                d = r0 * e0 + r1 * e1 + r2 * e2
                r0 -= d * e0
                r1 -= d * e1
                r2 -= d * e2
            norm = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
            if norm <= ANGLE_TOL:
                if abs(gap) > 10 * LENGTH_TOL:
                    return "contradicts", self._closest_source(n)
                continue
            e0, e1, e2 = r0 / norm, r1 / norm, r2 / norm
            step = gap / (n0 * e0 + n1 * e1 + n2 * e2)
            x0, x1, x2 = x0 + step * e0, x1 + step * e1, x2 + step * e2
            basis.append(((e0, e1, e2), source))
            reduced = True
        self.x = [x0, x1, x2]
        return ("reduced" if reduced else "redundant"), None

    def _closest_source(self, n: Vec) -> str:
        """The set whose equations share most of ``n``'s direction."""
        return max(self.basis, key=lambda b: abs(n[0] * b[0][0] + n[1] * b[0][1] + n[2] * b[0][2]))[
            1
        ]

    def point(self) -> np.ndarray:
        """(3,) the intersection's point closest to the origin."""
        return np.array(self.x)

    def free_direction(self) -> np.ndarray:
        """(3,) the direction of a rank-2 intersection (a line)."""
        (a, _), (b, _) = self.basis
        return np.array(
            [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
        )

    def normal(self) -> np.ndarray:
        """(3,) the normal of a rank-1 intersection (a plane)."""
        return np.array(self.basis[0][0])
