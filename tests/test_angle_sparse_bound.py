"""The sparse-table bound that prunes TwoAngle curves in the AngleSet projection (Table 2.5).

``AngleSet._sparse_bounds`` bounds ``trace(Q^T R)`` over each curve of a MinMax set from a
sparse subset of its table in float32, and leaves the exact ends of open arcs to the
caller where the trace rises to them (the caller offers them as candidates). Here the
bound, or the nearest exact end where that is higher, is checked against every table
point of the curve (dense: the table spacing is 2 pi / 1024) and against the refined
nearest member, on seeded random rotations.
"""

from __future__ import annotations

import numpy as np
import pytest

from cstr.solver.geometry.rotations import angle_between, normalize, random_rotations
from cstr.solver.manifolds.angles import AngleSet


def _set(rng: np.random.Generator, parts: int, width: float) -> AngleSet:
    w, b = normalize(rng.normal(size=(3, 3))), normalize(rng.normal(size=(3, 3)))
    R = random_rotations(1, rng)[0]
    t = [float(angle_between(w[i], R @ b[i])) for i in range(3)]
    return AngleSet(
        [(w[i], b[i], max(t[i] - width, 0.0), min(t[i] + width, np.pi)) for i in range(parts)]
    )


@pytest.mark.parametrize(("parts", "seed"), [(2, 0), (2, 1), (3, 0), (3, 1), (3, 2)])
def test_sparse_bound_is_above_every_member_of_each_curve(parts: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    m = _set(rng, parts, 0.25)
    m.project(random_rotations(10, rng))  # builds the tables
    curves = [c for c in m._curves.values() if not c.empty]
    Qf = random_rotations(400, rng).reshape(-1, 9)
    U = np.full((len(curves), len(Qf)), np.inf)
    best = np.full(len(Qf), -np.inf)  # every exact end that beats it is returned
    ends = m._sparse_bounds(Qf, curves, best, U)
    E_rows = m._sparse_layout(curves)["E_rows"]
    nearest_end = np.full(len(Qf), -np.inf)
    for rows, e, val in ends:
        np.testing.assert_allclose(val, np.sum(Qf[rows] * E_rows[e], axis=1), atol=1e-12)
        nearest_end[rows] = val
    for c, curve in enumerate(curves):
        table = (Qf @ curve._R.T).max(axis=1)  # every table point
        refined = curve.closest(Qf)[1]
        covered = np.maximum(U[c], nearest_end)
        assert np.all(covered >= table - 1e-12)
        assert np.all(covered >= refined - 1e-12)
