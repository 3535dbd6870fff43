"""The pruned batched AngleSet projection against its unpruned candidates (thesis Table 2.5).

``AngleSet.project`` skips a face set where a bound shows it cannot beat the best candidate
so far (the largest angle change it asks for, the coarse search of a TwoAngle table, the
ThreeAngle points). Here the result is compared with every face set's candidate evaluated
for every input, the table bounds with dense members of the curve, the matrix-free
OneAngle turns with ``OneAngle.project``, and the series used for small turns with
``cos``/``sin``.
"""

from __future__ import annotations

import numpy as np
import pytest

from cstr.solver.geometry.rotations import (
    angle_between,
    normalize,
    random_rotations,
    rotation_angle,
    rotvec_to_matrix,
)
from cstr.solver.manifolds.angle_curve import _turn
from cstr.solver.manifolds.angles import AngleSet
from cstr.solver.manifolds.rotation import OneAngle


def _set(rng, kind: str, width: float) -> AngleSet:
    w, b = normalize(rng.normal(size=(3, 3))), normalize(rng.normal(size=(3, 3)))
    R = random_rotations(1, rng)[0]
    t = [float(angle_between(w[i], R @ b[i])) for i in range(3)]
    band = [(w[i], b[i], max(t[i] - width, 0.0), min(t[i] + width, np.pi)) for i in range(3)]
    if kind == "TwoAngleMinMax":
        return AngleSet(band[:2])
    if kind == "ThreeAngleMinMax":
        return AngleSet(band)
    return AngleSet([(w[0], b[0], t[0], t[0]), band[1], band[2]])  # one equality


def _every_candidate(m: AngleSet, Q: np.ndarray) -> np.ndarray:
    """Nearest feasible candidate of every face set, each evaluated for every input."""
    n = len(Q)
    Qf = Q.reshape(n, 9)
    best, out = np.full(n, -np.inf), np.full((n, 9), np.nan)

    def offer(C: np.ndarray) -> None:
        C = C.reshape(n, 9)
        val = np.where(m.contains(C.reshape(n, 3, 3), 1e-8), np.sum(Qf * C, axis=1), -np.inf)
        better = val > best
        best[better], out[better] = val[better], C[better]

    for idx, ts in m._face_sets():
        if len(idx) == 1:
            offer(OneAngle(m.w[idx[0]], m.b[idx[0]], ts[0]).project(Q))
        elif len(idx) == 2:
            curve = m._curve(idx[0], ts[0], idx[1], ts[1])
            if not curve.empty:
                offer(curve.nearest(Q)[0])
        else:
            P = m._triples(idx, ts).reshape(-1, 9)
            for p in P:
                offer(np.broadcast_to(p, (n, 9)).copy())
    return out.reshape(n, 3, 3)


@pytest.mark.parametrize("kind", ["TwoAngleMinMax", "ThreeAngleMinMax", "OneEqualTwoBands"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pruned_projection_equals_the_best_of_every_candidate(kind: str, seed: int) -> None:
    rng = np.random.default_rng(seed)
    m = _set(rng, kind, 0.25)
    Q = random_rotations(400, rng)
    P = m.project(Q)
    inside = m.contains(Q)
    ref = _every_candidate(m, Q[~inside])
    d = rotation_angle(P[~inside], Q[~inside])
    d_ref = rotation_angle(ref, Q[~inside])
    # never farther than any candidate; nearer only where an exact end of an open arc
    # (a member the bisection of the curve finds) beats the ThreeAngle points found on
    # the grid of the first two parts' curve
    assert np.all(d <= d_ref + 1e-12)
    assert np.mean(np.abs(d - d_ref) <= 1e-12) > 0.9
    np.testing.assert_array_equal(P[inside], Q[inside])
    assert np.all(m.contains(P, 1e-8))


def test_a_batch_with_inputs_inside_projects_the_others_as_alone() -> None:
    rng = np.random.default_rng(3)
    m = _set(rng, "ThreeAngleMinMax", 0.4)
    members = m.sample(50, rng)
    outside = random_rotations(50, rng)
    outside = outside[~m.contains(outside)]
    Q = np.concatenate([members, outside])[rng.permutation(len(members) + len(outside))]
    P = m.project(Q)
    inside = m.contains(Q)
    np.testing.assert_array_equal(P[inside], Q[inside])
    np.testing.assert_allclose(P[~inside], m.project(Q[~inside]), atol=1e-14)


@pytest.mark.parametrize("kind", ["TwoAngleMinMax", "ThreeAngleMinMax"])
def test_table_bound_is_above_every_member_of_the_curve(kind: str) -> None:
    rng = np.random.default_rng(4)
    m = _set(rng, kind, 0.3)
    m.project(random_rotations(10, rng))  # builds the tables
    Q = random_rotations(300, rng)
    Qf = Q.reshape(-1, 9)
    for curve in m._curves.values():
        if curve.empty:
            continue
        _, v1, _, ub = curve.scan(Qf, bound=True)
        table = Qf @ curve._R.T  # every table point, (n, G)
        refined = curve.closest(Qf)[1]
        assert np.all(ub >= table.max(axis=1) - 1e-12)
        assert np.all(ub >= refined - 1e-12)
        assert np.all(v1 <= table.max(axis=1) + 1e-12)


def test_matrix_free_turns_equal_one_angle_projections() -> None:
    rng = np.random.default_rng(5)
    m = _set(rng, "ThreeAngleMinMax", 0.3)
    Q = random_rotations(300, rng)
    # a few inputs with Q b_0 along w_0 (any turn axis normal to w_0)
    align = rotvec_to_matrix(
        normalize(np.cross(m.b[0], m.w[0]))[None] * angle_between(m.b[0], m.w[0])
    )
    Q[:3] = rotvec_to_matrix(m.w[0][None] * rng.uniform(-3, 3, (3, 1))) @ align
    angles = m._angles_t(Q.reshape(-1, 9))
    rows = np.arange(len(Q))
    for p in range(3):
        t = float(m.hi[p])
        got_rows, got, val = m._turns(Q.reshape(-1, 9), rows, p, t, angles[p])
        ref = OneAngle(m.w[p], m.b[p], t).project(Q)
        ok = m.contains(ref, 1e-8)
        np.testing.assert_array_equal(np.sort(got_rows), rows[ok])
        order = np.argsort(got_rows)
        np.testing.assert_allclose(got[order].reshape(-1, 3, 3), ref[ok], atol=1e-12)
        np.testing.assert_allclose(val[order], np.einsum("nij,nij->n", Q[ok], ref[ok]), atol=1e-12)


@pytest.mark.parametrize("scale", [1e-7, 1e-3, 0.04, 0.5, 3.0])
def test_series_turns_equal_cos_and_sin(scale: float) -> None:
    rng = np.random.default_rng(6)
    phi = rng.uniform(-np.pi, np.pi, 200)
    e = rng.uniform(-scale, scale, 200)
    c, s = _turn(np.cos(phi), np.sin(phi), e)
    np.testing.assert_allclose(c, np.cos(phi + e), atol=2e-16 * 4)
    np.testing.assert_allclose(s, np.sin(phi + e), atol=2e-16 * 4)
