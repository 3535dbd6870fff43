"""The coaxial shortcut of the mixed projection (cup grasp, thesis Fig. 4.5, Table 4.5 D).

:class:`CoaxialBands` must give the nearest pose in the stated metric
(``MIXED_ROTATION_WEIGHT * angle + anchor distance``): checked against the
general grid search it replaces (:func:`minimise_on_circle`), against a dense
scan of the free rotation with Table 3.2's combined translation manifold, and
between its one-pose (floats) and batched (numpy) forms, on random cup and
gripper poses.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cstr.schemas.loader import load_task
from cstr.solver.exact import _compile, object_manifold, solve_order
from cstr.solver.geometry.rotations import (
    make_pose,
    pose_distance,
    random_rotations,
    rotation_angle,
)
from cstr.solver.geometry.tolerances import MIXED_ROTATION_WEIGHT
from cstr.solver.manifolds import mixed
from cstr.solver.manifolds.mixed import CoaxialBands, CylinderBandFamily, minimise_on_circle
from cstr.solver.manifolds.rotation import OneParallel
from cstr.solver.problem import build_problem

W = MIXED_ROTATION_WEIGHT
TASK = Path(__file__).resolve().parent.parent / "tasks" / "cup_grasp.json"


def _cup(rng: np.random.Generator):
    """The cup grasp's compiled constraints with the cup at a random pose."""
    loaded = load_task(TASK)
    base = build_problem(loaded.task, loaded.path)
    T_cup = make_pose(random_rotations(1, rng)[0], rng.uniform(-1, 1, 3))
    ((oid, specs),) = solve_order(base)
    return _compile(oid, specs, {0: T_cup}), T_cup, base


def _cost(R: np.ndarray, u: np.ndarray, R0: np.ndarray, u0: np.ndarray) -> np.ndarray:
    return W * rotation_angle(R, R0) + np.linalg.norm(u - u0, axis=-1)


def _inputs(rng: np.random.Generator, T_cup: np.ndarray, n: int):
    """Gripper rotations and anchors: near the cup (within its bands) and far from it."""
    R0 = random_rotations(n, rng)
    scale = rng.choice([0.02, 0.06, 0.2, 1.0], size=(n, 1))
    return R0, T_cup[:3, 3] + rng.uniform(-1, 1, (n, 3)) * scale


@pytest.mark.parametrize("seed", range(4))
def test_coaxial_projection_is_never_worse_than_the_grid_search(seed: int) -> None:
    rng = np.random.default_rng(seed)
    k, T_cup, _ = _cup(rng)
    coax = CoaxialBands.detect(k.family, k.rotation.rotation_at, W)
    assert coax is not None
    R0, u0 = _inputs(rng, T_cup, 30)
    R, u, ok = coax.project(R0, u0)
    assert ok.all()
    new = _cost(R, u, R0, u0)
    for i in range(len(R0)):
        R_old, u_old = minimise_on_circle(
            lambda phi: k.rotation.rotation_at(phi[:, None]),
            lambda Rs, i=i: k.family.project(Rs, u0[i]),
            R0[i],
            u0[i],
            W,
        )
        assert new[i] <= _cost(R_old, u_old, R0[i], u0[i]) + 1e-10
    # on the manifold: a member rotation, and the anchor in M_u(R)
    assert k.rotation.contains(R, 1e-9).all()
    for Ri, ui in zip(R, u, strict=True):
        assert k.translation_at(Ri).contains(ui[None], 1e-9).all()


@pytest.mark.parametrize("seed", range(10, 13))
def test_coaxial_projection_beats_a_dense_scan_of_the_free_rotation(seed: int) -> None:
    """Dense scans: 3600 member rotations with the per-rotation anchor sets, and 90
    with Table 3.2's combined manifold (CylinderIntersection), which they equal."""
    rng = np.random.default_rng(seed)
    k, T_cup, _ = _cup(rng)
    coax = k.family.coaxial(k.rotation, W)
    phi = np.linspace(-np.pi, np.pi, 3600, endpoint=False)[:, None]
    scan_R = k.rotation.rotation_at(phi)
    R0, u0 = _inputs(rng, T_cup, 6)
    R, u, _ = coax.project(R0, u0)
    for i in range(len(R0)):
        scan = _cost(scan_R, k.family.project(scan_R, u0[i]), R0[i], u0[i])
        assert _cost(R[i], u[i], R0[i], u0[i]) <= np.nanmin(scan) + 1e-12
    coarse = scan_R[::40]
    combined = [k.translation_at(Rs).project(u0[0][None])[0] for Rs in coarse]
    assert _cost(R[0], u[0], R0[0], u0[0]) <= _cost(coarse, np.array(combined), R0[0], u0[0]).min()


@pytest.mark.parametrize("seed", range(20, 24))
def test_one_pose_in_floats_equals_the_batched_search(seed: int) -> None:
    rng = np.random.default_rng(seed)
    k, T_cup, _ = _cup(rng)
    coax = k.family.coaxial(k.rotation, W)
    R0, u0 = _inputs(rng, T_cup, 60)
    keep = mixed._SCALAR_POSES
    try:
        mixed._SCALAR_POSES = 0  # force the numpy search for the whole batch
        R_b, u_b, _ = coax.project(R0, u0)
    finally:
        mixed._SCALAR_POSES = keep
    one = [coax.project_one(Ri.tolist(), ui.tolist()) for Ri, ui in zip(R0, u0, strict=True)]
    R_1, u_1 = np.array([o[0] for o in one]), np.array([o[1] for o in one])
    np.testing.assert_allclose(_cost(R_1, u_1, R0, u0), _cost(R_b, u_b, R0, u0), atol=1e-10)


def test_a_pose_on_the_manifold_is_unchanged() -> None:
    rng = np.random.default_rng(30)
    k, T_cup, base = _cup(rng)
    T0 = make_pose(random_rotations(1, rng)[0], rng.uniform(-1, 1, 3))
    m = object_manifold(1, list(base.constraints), {0: T_cup}, T0, k).manifold
    T_on = m.project(make_pose(random_rotations(8, rng), T_cup[:3, 3] + rng.normal(size=(8, 3))))
    np.testing.assert_allclose(m.project(T_on), T_on, atol=1e-12)
    # and a batch (numpy search) projects as its poses one at a time (floats), to the
    # same cost; the poses agree to the search's tolerance on the turning angle
    T = make_pose(random_rotations(12, rng), T_cup[:3, 3] + rng.normal(size=(12, 3)) * 0.3)
    batch, one = m.project(T), np.stack([m.project(Ti) for Ti in T])
    r = m.anchor
    cost = [pose_distance(X, T, W, r) for X in (batch, one)]
    np.testing.assert_allclose(cost[0], cost[1], atol=1e-10)
    np.testing.assert_allclose(batch, one, atol=1e-6)


def test_detection_declines_when_the_symmetry_fails() -> None:
    a = np.array([0.0, 0.0, 1.0])
    inf = np.inf
    coaxial = CylinderBandFamily(
        a, np.zeros((2, 3)), np.array([[0.0, 0.06, 0.0], [0.0, -0.06, 0.0]]),
        np.array([0.04, 0.04]), np.array([0.08, inf]), [],
    )
    about_a = OneParallel(a, np.array([1.0, 0.0, 0.0]))
    assert CoaxialBands.detect(coaxial, about_a.rotation_at, W) is not None
    tilted = OneParallel(np.array([0.0, 0.6, 0.8]), np.array([1.0, 0.0, 0.0]))
    assert CoaxialBands.detect(coaxial, tilted.rotation_at, W) is None
    apart = CylinderBandFamily(
        a, np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0]]), coaxial.offsets,
        coaxial.r_min, coaxial.r_max, [],
    )
    assert CoaxialBands.detect(apart, about_a.rotation_at, W) is None


@pytest.mark.parametrize("seed", range(40, 43))
def test_combined_manifold_turned_equals_the_combination_at_the_rotation(seed: int) -> None:
    """The reported translation manifold: turning the one at R_0 = combining at R."""
    from cstr.solver.combination import combine_translations

    rng = np.random.default_rng(seed)
    k, _, _ = _cup(rng)
    coax = k.family.coaxial(k.rotation, W)

    def combine(R):
        return combine_translations(k.translation_parts(R))

    for R in k.rotation.sample(5, rng):
        (turned, red_t), (direct, red_d) = coax.combined_at(R, combine), combine(R)
        assert type(turned) is type(direct) and red_t == red_d
        pt, pd = turned.params(), direct.params()
        assert pt.keys() == pd.keys()
        for key in pt:
            np.testing.assert_allclose(pt[key], pd[key], atol=1e-12)


def test_closed_form_emptiness_of_annuli_matches_their_projection() -> None:
    """``CylinderIntersection.is_empty`` (crossings and whole circles) against the
    projection's own candidates (the input, radial feet, feasible crossings)."""
    from cstr.solver.manifolds.bounded import CylinderIntersection

    rng = np.random.default_rng(50)
    a = np.array([0.0, 0.0, 1.0])
    seen = {True: 0, False: 0}
    for _ in range(300):
        k = int(rng.integers(2, 4))
        centres = np.c_[rng.uniform(-0.1, 0.1, (k, 2)), rng.uniform(-1, 1, k)]
        r_min = np.where(rng.random(k) < 0.7, rng.uniform(0.0, 0.08, k), 0.0)
        r_max = np.where(rng.random(k) < 0.85, r_min + rng.uniform(0.005, 0.1, k), np.inf)
        m = CylinderIntersection(a, centres, r_min, r_max)
        reference = bool(np.isnan(m.project(m.c[0])).any())
        assert m.is_empty() == reference
        seen[reference] += 1
        if not reference:  # projected points are inside every annulus
            q = m.project(rng.normal(size=(20, 3)) * 0.2)
            d = np.linalg.norm((q - q @ a[:, None] * a)[:, None, :] - m.c, axis=-1)
            assert ((d >= r_min - 1e-9) & (d <= r_max + 1e-9)).all()
    assert min(seen.values()) > 30  # both outcomes exercised


@pytest.mark.parametrize("seed", range(60, 62))
def test_the_closed_form_symmetry_test_equals_the_sampled_one(seed: int) -> None:
    """``family.coaxial`` (OneParallel: axis test, a float member rotation) projects as
    ``CoaxialBands.detect`` with sampled rotations (another origin of the turning angle)."""
    rng = np.random.default_rng(seed)
    k, T_cup, _ = _cup(rng)
    fast = k.family.coaxial(k.rotation, W)
    sampled = CoaxialBands.detect(k.family, k.rotation.rotation_at, W)
    assert fast is not None and sampled is not None
    assert k.rotation.contains(fast.R_zero[None], 1e-12).all()
    R0, u0 = _inputs(rng, T_cup, 20)
    one = [fast.project_one(Ri.tolist(), ui.tolist()) for Ri, ui in zip(R0, u0, strict=True)]
    two = [sampled.project_one(Ri.tolist(), ui.tolist()) for Ri, ui in zip(R0, u0, strict=True)]
    cost = [_cost(np.array([o[0] for o in x]), np.array([o[1] for o in x]), R0, u0)
            for x in (one, two)]
    np.testing.assert_allclose(cost[0], cost[1], atol=1e-10)


def test_thick_cylinder_point_projection_in_floats_equals_the_batched_one() -> None:
    from cstr.solver.manifolds.bounded import ThickCylinder

    rng = np.random.default_rng(70)
    for _ in range(20):
        p, a = rng.normal(size=3), rng.normal(size=3)
        lo = rng.uniform(0, 0.3)
        cyl = ThickCylinder(p, a, lo, lo + rng.uniform(0.01, 0.5), *sorted(rng.normal(size=2)))
        u = np.vstack([rng.normal(size=(10, 3)), cyl.p + 0.3 * cyl.a])  # the last on the axis
        one = np.array([cyl.project_point(tuple(x)) for x in u.tolist()])
        np.testing.assert_allclose(one, cyl.project(u), atol=1e-15)
        dist = [cyl.distance_point(tuple(x)) for x in u.tolist()]
        np.testing.assert_allclose(dist, cyl.distance(u), atol=1e-15)
