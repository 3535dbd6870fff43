"""The iterative solver's building blocks: coverage of the catalogue, gradients, parametrisations.

Every catalogue ``(geometries, type)`` has a formulation; every formulation's
analytic Jacobian (blocks, lever arms and rotation parametrisation chained)
matches central differences on random features and random poses of two
moving objects; each block's violation measure agrees with the exact
solver's residual where that one exists; the scalar fast path gives the same
numbers as the batched numpy code.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from random_features import random_feature, random_pose, seeds

from cstr.solver.catalogue import CONSTRAINT_TYPES, Bounds
from cstr.solver.constraints import residual
from cstr.solver.errors import UnsupportedCombination
from cstr.solver.geometry.rotations import (
    matrix_to_rotvec,
    random_rotations,
    rotvec_to_matrix,
    skew,
)
from cstr.solver.iterative.blocks import BLOCKS, ScalarSide, Side, cross
from cstr.solver.iterative.functions import FORMULATIONS, OWN_MEASURE
from cstr.solver.iterative.model import Model
from cstr.solver.iterative.parametrisation import PARAMETRISATIONS
from cstr.solver.iterative.reduction import kabsch
from cstr.solver.problem import ConstraintSpec, ObjectSpec, Problem

PAIRS = [(pair, t) for pair, types in CONSTRAINT_TYPES.items() for t in types]


def _bounds(pair: str, type_: str, rng: np.random.Generator, style: str) -> dict:
    """value / min-max / min-only bounds for types that take them."""
    if CONSTRAINT_TYPES[pair][type_] is not Bounds.VALUE_OR_RANGE:
        return {}
    signed = pair.startswith("plane")
    if type_ == "distance":
        lo = float(rng.uniform(-0.4, 0.1) if signed else rng.uniform(0.05, 0.2))
        hi = lo + float(rng.uniform(0.05, 0.3))
    else:
        lo = float(rng.uniform(0.1, 1.0))
        hi = lo + float(rng.uniform(0.1, 1.0))
    if style == "value":
        return {"value": lo}
    if style == "range":
        return {"lower": lo, "upper": hi}
    if style == "zero" and type_ == "distance":
        return {"value": 0.0}
    if style == "zero":
        return {"value": float(rng.choice([0.0, np.pi]))}
    return {"lower": lo}


def _spec(pair: str, type_: str, rng: np.random.Generator, flip: bool, style: str,
          height: bool = False) -> ConstraintSpec:
    kf, kc = pair.split("_")
    target = random_pose(rng, 0.3) if type_ == "transform" else None
    return ConstraintSpec(0, "c0", pair, type_, flip, random_feature(kf, rng, height),
                          random_feature(kc, rng, height), 0, 1, target=target,
                          **_bounds(pair, type_, rng, style))


def _two_moving(spec: ConstraintSpec, rng: np.random.Generator) -> Problem:
    objs = {
        0: ObjectSpec(0, "a", random_pose(rng), False),
        1: ObjectSpec(1, "b", random_pose(rng), False),
        2: ObjectSpec(2, "ground", random_pose(rng), True),
    }
    return Problem(objs, (spec,), 2, "quaternions")


def _numeric_jacobian(model: Model, x: np.ndarray, h: float = 1e-7) -> np.ndarray:
    """Central differences with the step of thesis eq. (3.7)."""
    cols = []
    for i in range(model.size):
        e = np.zeros(model.size)
        e[i] = h
        cols.append((model.evaluate(x + e, False)[0] - model.evaluate(x - e, False)[0]) / (2 * h))
    return np.stack(cols, axis=1)


def _largest_turn(model: Model, x: np.ndarray) -> float:
    """The largest angle measured by any rotation block of the constraints at ``x``."""
    model.evaluate(x)
    f, c = model._sides()
    out = 0.0
    for grp in model.groups:
        if grp.block.unit != "rad":
            continue
        fs = Side(f.P[grp.start : grp.stop], f.L[grp.start : grp.stop], f.D[grp.start : grp.stop])
        cs = Side(c.P[grp.start : grp.stop], c.L[grp.start : grp.stop], c.D[grp.start : grp.stop])
        lb = model.lb[grp.r0 : grp.r1].reshape(-1, grp.block.rows)
        ub = model.ub[grp.r0 : grp.r1].reshape(-1, grp.block.rows)
        res = grp.block.residual(fs, cs, grp.block.evaluate(fs, cs).g, lb, ub)
        own = model.inst_constraint[grp.start : grp.stop] >= 0
        out = max(out, float(np.max(res[own], initial=0.0)))
    return out


def test_every_catalogue_type_has_a_formulation_and_nothing_else() -> None:
    assert set(FORMULATIONS) == set(PAIRS)


@pytest.mark.parametrize("pair, type_", PAIRS, ids=[f"{p}-{t}" for p, t in PAIRS])
@pytest.mark.parametrize("param", list(PARAMETRISATIONS))
@settings(max_examples=10, deadline=None)
@given(seed=seeds, flip=st.booleans(), style=st.sampled_from(["value", "range", "min", "zero"]))
def test_analytic_jacobian_matches_central_differences(
    pair: str, type_: str, param: str, seed: int, flip: bool, style: str
) -> None:
    """Both objects move, with reference points off their origins: every chain term is used."""
    rng = np.random.default_rng(seed)
    spec = _spec(pair, type_, rng, flip, style, height=bool(rng.integers(2)))
    model = Model(_two_moving(spec, rng), PARAMETRISATIONS[param],
                  reference={0: rng.normal(size=3), 1: rng.normal(size=3)})
    x = model.x0 + rng.normal(size=model.size) * 0.3
    G, J = model.evaluate(x)
    # near a half turn the rotation rows are ratios of two small numbers: smooth, but too
    # noisy in floating point for differences (their own rows; not the pair's combined rows)
    assume(_largest_turn(model, x) < np.pi - 0.35)
    np.testing.assert_allclose(G, model.evaluate(x, False)[0])
    rows = model.row_constraint >= 0
    Jn = _numeric_jacobian(model, x)[rows]
    scale = max(1.0, float(np.abs(Jn).max()))
    assert np.abs(J[rows] - Jn).max() <= 1e-6 * scale
    f, grad = model.distance(x)
    gn = np.array([(model.distance(x + e)[0] - model.distance(x - e)[0]) / 2e-6
                   for e in np.eye(model.size) * 1e-6])
    np.testing.assert_allclose(grad, gn, atol=1e-6)


@pytest.mark.parametrize("pair, type_", PAIRS, ids=[f"{p}-{t}" for p, t in PAIRS])
@settings(max_examples=10, deadline=None)
@given(seed=seeds, flip=st.booleans(), style=st.sampled_from(["value", "range", "min"]))
def test_violation_measure_agrees_with_the_exact_residual(
    pair: str, type_: str, seed: int, flip: bool, style: str
) -> None:
    """Where the exact decomposition has a residual, ours is the same number (m or rad).

    The solver reports ours for these types (it is cheaper) and the exact one for the
    types of OWN_MEASURE, so this test is what keeps the two solvers' reports in step.
    """
    if (pair, type_) in OWN_MEASURE:
        pytest.skip("measured differently on purpose (see OWN_MEASURE)")
    rng = np.random.default_rng(seed)
    spec = _spec(pair, type_, rng, flip, style)
    model = Model(_two_moving(spec, rng), PARAMETRISATIONS["axis-angles"])
    x = model.x0 + rng.normal(size=model.size) * 0.3
    poses = model.poses(x)
    try:
        expected = residual(spec, spec.fixed.transformed(poses[0]),
                            spec.constrained.transformed(poses[1]))
    except UnsupportedCombination:
        pytest.skip("no exact residual for this type")
    own = model.residuals(x).values[0]
    assert own == pytest.approx(expected, rel=1e-7, abs=1e-9)


@pytest.mark.parametrize("name", list(BLOCKS))
@settings(max_examples=20, deadline=None)
@given(seed=seeds)
def test_block_is_invariant_to_a_common_rigid_motion(name: str, seed: int) -> None:
    """Rows depend on the relative pose only: moving both sides together changes nothing."""
    rng = np.random.default_rng(seed)
    N = 4
    D = np.stack([np.stack(list(_frame(rng))) for _ in range(2 * N)])
    P = rng.normal(size=(2 * N, 3))
    f, c = Side(P[:N], P[:N], D[:N]), Side(P[N:], P[N:], D[N:])
    R = random_rotations(1, rng)[0]
    t = rng.normal(size=3)
    moved = [Side(s.P @ R.T + t, s.L @ R.T, s.D @ R.T) for s in (f, c)]
    block = BLOCKS[name]
    np.testing.assert_allclose(block.evaluate(*moved).g, block.evaluate(f, c).g, atol=1e-9)


def _frame(rng: np.random.Generator) -> np.ndarray:
    return random_rotations(1, rng)[0].T


def test_cross_matches_numpy() -> None:
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(2, 5, 4, 3))
    np.testing.assert_allclose(cross(a, b), np.cross(a, b), atol=1e-12)


@pytest.mark.parametrize("name", list(PARAMETRISATIONS))
def test_parametrisation_rotation_jacobian_and_cost(name: str) -> None:
    """R is a rotation, J_w is the angular velocity of R, the cost grows as angle**2."""
    p = PARAMETRISATIONS[name]
    rng = np.random.default_rng(1)
    rv = rng.normal(size=(6, 3))
    rv[0] = 0.0
    rv[1] *= 1e-6
    rho = p.from_rotvec(rv)
    R, Jw = p.evaluate(rho)
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape),
                               atol=1e-12)
    np.testing.assert_allclose(matrix_to_rotvec(R), matrix_to_rotvec(p.evaluate(
        p.from_rotvec(matrix_to_rotvec(R)))[0]), atol=1e-9)
    h = 1e-6
    for i in range(p.size):
        e = np.zeros(p.size)
        e[i] = h
        dR = (p.evaluate(rho + e)[0] - p.evaluate(rho - e)[0]) / (2 * h)
        np.testing.assert_allclose(dR @ np.swapaxes(R, 1, 2), skew(Jw[:, :, i]), atol=1e-6)
    small = p.from_rotvec(np.array([[1e-3, 0.0, 0.0]]))
    assert p.cost(small)[0][0] == pytest.approx(1e-6, rel=1e-3)
    np.testing.assert_allclose(p.evaluate(p.identity()[None])[0][0], np.eye(3), atol=1e-15)
    turns = rng.normal(size=(5, 3))
    np.testing.assert_allclose(p.evaluate(p.from_rotvec(turns))[0],
                               p.evaluate(p.from_rotvec(p.to_rotvec(p.from_rotvec(turns))))[0],
                               atol=1e-12)


def test_kabsch_recovers_a_rotation() -> None:
    rng = np.random.default_rng(2)
    R = random_rotations(1, rng)[0]
    v = rng.normal(size=(3, 3))
    np.testing.assert_allclose(kabsch(v, v @ R.T), R, atol=1e-12)


# --- the scalar fast path against the batched numpy code ------------------------------------


def _scalar(side: Side, i: int) -> ScalarSide:
    return ScalarSide(tuple(side.P[i]), tuple(side.L[i]), tuple(map(tuple, side.D[i])))


@pytest.mark.parametrize("name", list(BLOCKS))
def test_scalar_block_rows_and_residuals_match_the_batched_ones(name: str) -> None:
    rng = np.random.default_rng(8)
    N = 40
    D = random_rotations(2 * N, rng).transpose(0, 2, 1)
    P, L = rng.normal(size=(2, 2 * N, 3))
    f, c = Side(P[:N], L[:N], D[:N]), Side(P[N:], L[N:], D[N:])
    block = BLOCKS[name]
    rows = block.evaluate(f, c)
    lb = np.tile(rng.uniform(-0.5, 0.2, size=block.rows), (N, 1))
    ub = lb + rng.uniform(0.0, 0.5, size=block.rows)
    res = block.residual(f, c, rows.g, lb, ub)
    for i in range(N):
        out = block.scalar_rows(_scalar(f, i), _scalar(c, i))
        for k, (g, JU, JDf, JDc) in enumerate(out):
            np.testing.assert_allclose(
                [g, *JU, *JDf, *JDc],
                [rows.g[i, k], *rows.JU[i, k], *rows.JD_f[i, k], *rows.JD_c[i, k]],
                atol=1e-9,
            )
        r = block.scalar_residual(_scalar(f, i), _scalar(c, i), rows.g[i].tolist(),
                                  lb[i].tolist(), ub[i].tolist())
        assert r == pytest.approx(res[i], abs=1e-9)


@pytest.mark.parametrize("name", list(PARAMETRISATIONS))
def test_scalar_parametrisation_matches_the_batched_one(name: str) -> None:
    p = PARAMETRISATIONS[name]
    rng = np.random.default_rng(9)
    rho = p.from_rotvec(np.concatenate([rng.normal(size=(20, 3)) * 1.5,
                                        [[1e-6, 0, 0], [4.0, 0, 0], [0, 3.3, 1.0]]]))
    if name == "quaternions":
        rho = rho * rng.uniform(0.5, 1.5, size=(len(rho), 1))
        rho[3] *= -1
    R, J = p.evaluate(rho)
    cost, grad = p.cost(rho)
    for i in range(len(rho)):
        Rs, Js = p.scalar_evaluate(rho[i].tolist())
        cs, gs = p.scalar_cost(rho[i].tolist(), Js)
        np.testing.assert_allclose(Rs, R[i], atol=1e-12)
        np.testing.assert_allclose(Js, J[i], atol=1e-12)
        assert cs == pytest.approx(cost[i], abs=1e-12)
        np.testing.assert_allclose(gs, grad[i], atol=1e-12)


@pytest.mark.parametrize("pair, type_", PAIRS, ids=[f"{p}-{t}" for p, t in PAIRS])
@pytest.mark.parametrize("param", list(PARAMETRISATIONS))
def test_scalar_model_matches_the_batched_one(pair: str, type_: str, param: str) -> None:
    rng = np.random.default_rng(10)
    for style in ("value", "range"):
        spec = _spec(pair, type_, rng, bool(rng.integers(2)), style, height=True)
        model = Model(_two_moving(spec, rng), PARAMETRISATIONS[param],
                      reference={0: rng.normal(size=3), 1: rng.normal(size=3)})
        assert model.scalar
        x = model.x0 + rng.normal(size=model.size) * 0.5
        f, grad, G, J = model.evaluate_full(x)
        f_np, grad_np = model.distance(x)
        G_np, J_np = model.evaluate(x)
        assert f == pytest.approx(f_np, abs=1e-12)
        np.testing.assert_allclose(grad, grad_np, atol=1e-10)
        rows = model.row_constraint >= 0  # the pair's combined rows may sit at a half turn
        np.testing.assert_allclose(G[rows], G_np[rows], atol=1e-10)
        np.testing.assert_allclose(J[rows], J_np[rows], atol=1e-8)
        model.scalar = False
        batched = model.residuals(x)
        model.scalar = True
        scalar = model.residuals(x)
        np.testing.assert_allclose(scalar.values, batched.values, atol=1e-10)
        assert scalar.units == batched.units


def _moved(T: np.ndarray, r: np.ndarray, twist: np.ndarray) -> np.ndarray:
    """Pose ``T`` (4, 4) moved by a world twist ``(du, phi)`` of its reference point ``r``."""
    R, u = T[:3, :3], T[:3, :3] @ r + T[:3, 3]
    R2 = rotvec_to_matrix(twist[3:]) @ R
    out = np.eye(4)
    out[:3, :3] = R2
    out[:3, 3] = u + twist[:3] - R2 @ r
    return out


@pytest.mark.parametrize("pair, type_", PAIRS, ids=[f"{p}-{t}" for p, t in PAIRS])
@pytest.mark.parametrize("param", list(PARAMETRISATIONS))
def test_twist_rows_match_central_differences_over_world_twists(pair: str, type_: str,
                                                                 param: str) -> None:
    """``evaluate_twist`` at poses set by ``x_at``: columns are d g / d(du, phi) per object."""
    rng = np.random.default_rng(11)
    spec = _spec(pair, type_, rng, bool(rng.integers(2)), "range", height=True)
    ref = {0: rng.normal(size=3), 1: rng.normal(size=3)}
    model = Model(_two_moving(spec, rng), PARAMETRISATIONS[param], reference=ref)
    poses = {obj: random_pose(rng) for obj in model.moving}
    x = model.x_at(poses)
    back = model.poses(x)
    for obj in model.moving:
        np.testing.assert_allclose(back[obj], poses[obj], atol=1e-12)
    G, J = model.evaluate_twist(x)
    np.testing.assert_allclose(G, model.evaluate(x, False)[0], atol=1e-12)
    rows = model.row_constraint >= 0
    np.testing.assert_allclose(J[rows], model.twist_jacobian(x)[rows], atol=1e-10)
    h = 1e-7
    for k, obj in enumerate(model.moving):
        for i in range(6):
            e = np.zeros(6)
            e[i] = h
            plus = model.x_at({**poses, obj: _moved(poses[obj], ref[obj], e)})
            minus = model.x_at({**poses, obj: _moved(poses[obj], ref[obj], -e)})
            dg = (model.evaluate(plus, False)[0] - model.evaluate(minus, False)[0]) / (2 * h)
            scale = max(1.0, float(np.abs(dg[rows]).max()))
            assert np.abs(J[rows, 6 * k + i] - dg[rows]).max() <= 1e-5 * scale
