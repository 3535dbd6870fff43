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

from cstr.solver.geometry.rotations import perpendicular_basis
from cstr.solver.geometry.tolerances import ANGLE_TOL, LENGTH_TOL

__all__ = ["AffineAccumulator", "affine_rows"]

Vec = tuple[float, float, float]


def affine_rows(kind: str, point: np.ndarray, axis: np.ndarray | None) -> list[tuple[Vec, float]]:
    """Equations ``n . x = v`` of a ``point``, ``line`` (axis = direction) or ``plane`` (normal)."""
    p = point.tolist()
    if kind == "point":
        return [((1.0, 0.0, 0.0), p[0]), ((0.0, 1.0, 0.0), p[1]), ((0.0, 0.0, 1.0), p[2])]
    if kind == "plane":
        n = axis.tolist()
        return [(tuple(n), n[0] * p[0] + n[1] * p[1] + n[2] * p[2])]
    rows = []
    for b in perpendicular_basis(axis):
        n = b.tolist()
        rows.append((tuple(n), n[0] * p[0] + n[1] * p[1] + n[2] * p[2]))
    return rows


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
        x = self.x
        for n, v in rows:
            r = list(n)
            for e, _ in self.basis:
                d = r[0] * e[0] + r[1] * e[1] + r[2] * e[2]
                r[0] -= d * e[0]
                r[1] -= d * e[1]
                r[2] -= d * e[2]
            norm = math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
            gap = v - (n[0] * x[0] + n[1] * x[1] + n[2] * x[2])
            if norm <= ANGLE_TOL:
                if abs(gap) > 10 * LENGTH_TOL:
                    return "contradicts", self._closest_source(n)
                continue
            e = (r[0] / norm, r[1] / norm, r[2] / norm)
            ne = n[0] * e[0] + n[1] * e[1] + n[2] * e[2]
            step = gap / ne
            x = [x[0] + step * e[0], x[1] + step * e[1], x[2] + step * e[2]]
            self.basis.append((e, source))
            reduced = True
        self.x = x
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
