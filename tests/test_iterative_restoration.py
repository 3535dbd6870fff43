"""Feasibility restoration of the iterative solver (solver/iterative/restoration.py).

The restored poses are checked with the exact solver's residuals
(:func:`cstr.solver.constraints.residual`), not the iterative rows, and the
final solve against the restored start: SLSQP from there only gets nearer.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from cstr.schemas.loader import load_task
from cstr.solver.constraints import residual
from cstr.solver.exact import object_manifold, solve_order
from cstr.solver.exact import solve as solve_exact
from cstr.solver.geometry.rotations import (
    make_pose,
    pose_distance,
    random_rotations,
    rotvec_to_matrix,
)
from cstr.solver.iterative import solve
from cstr.solver.iterative.model import Model
from cstr.solver.iterative.parametrisation import PARAMETRISATIONS
from cstr.solver.iterative.reduction import select_rows
from cstr.solver.iterative.restoration import _least_norm_step, restore
from cstr.solver.iterative.solver import RESTORED_DAMPING, RESTORED_INSIDE
from cstr.solver.problem import Problem, build_problem

TASKS = Path(__file__).resolve().parent.parent / "tasks"
SOLVERS = ("quaternions", "axis-angles")


def _task(name: str) -> Problem:
    loaded = load_task(TASKS / name)
    return build_problem(loaded.task, loaded.path)


def _random_starts(problem: Problem, n: int, seed: int) -> list[Problem]:
    """The problem with its moving objects at random poses (translations in [-1, 1]^3 m)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        objects = {
            i: o if o.fixed else o._replace(
                T_world_object=make_pose(random_rotations(1, rng)[0], rng.uniform(-1, 1, 3))
            )
            for i, o in problem.objects.items()
        }
        out.append(problem._replace(objects=objects))
    return out


def _exact_residuals(problem: Problem, poses: dict[int, np.ndarray]) -> np.ndarray:
    return np.array([
        residual(
            spec,
            spec.fixed.transformed(poses[spec.fixed_object]),
            spec.constrained.transformed(poses[spec.constrained_object]),
        )
        for spec in problem.constraints
    ])


@pytest.mark.parametrize("solver", SOLVERS)
def test_cup_grasp_restored_from_random_poses(solver: str) -> None:
    """Table 4.5 D: every start reaches a pose within its four distance bands."""
    base = _task("cup_grasp.json")
    ctol = base.constraint_tol
    for problem in _random_starts(base, 25, seed=4):
        model = Model(problem, PARAMETRISATIONS[solver])
        sel = select_rows(model, range(len(problem.constraints)))
        assert sel.curved_bands
        restored = restore(model, sel, model.x0, ctol)
        assert restored.feasible
        assert 1 <= restored.evaluations <= 21
        res = _exact_residuals(problem, model.poses(restored.x))
        assert res.max() <= ctol
        # the solve starts from there and only gets nearer to the initial pose
        sol = solve(problem, solver=solver)
        assert sol.status == "solved", sol.message
        poses = {o.id: o.T_world_object for o in sol.objects}
        assert _exact_residuals(problem, poses).max() <= ctol
        d_restored = math.sqrt(model.evaluate_lists(restored.x, False, ())[0])
        d_solved = math.sqrt(model.evaluate_lists(model.x_at(poses), False, ())[0])
        assert d_solved <= d_restored + 1e-9


@pytest.mark.parametrize(
    ("name", "curved"),
    [("cup_grasp.json", True), ("tray_grasp.json", False), ("plane_distance.json", False)],
)
def test_only_bands_on_lengths_count_as_curved(name: str, curved: bool) -> None:
    """Distance bands between points/axes are curved; offset bands (plane distances) not."""
    problem = _task(name)
    model = Model(problem, PARAMETRISATIONS["quaternions"])
    assert select_rows(model, range(len(problem.constraints))).curved_bands is curved


def test_least_norm_step_is_the_damped_minimum_norm_solution() -> None:
    rng = np.random.default_rng(7)
    for (k, n), mu in itertools.product(((1, 6), (4, 7), (6, 6), (9, 14)), (1e-2, 3e-2)):
        A = rng.normal(size=(k, n))
        r = rng.normal(size=k)
        N = A @ A.T
        N += mu * np.trace(N) / k * np.eye(k)
        expected = A.T @ np.linalg.solve(N, r)
        step = _least_norm_step(A.tolist(), r.tolist(), mu)
        np.testing.assert_allclose(step, expected, atol=1e-12)


@pytest.mark.parametrize("solver", SOLVERS)
def test_canonical_parameters_are_the_same_rotation(solver: str) -> None:
    param = PARAMETRISATIONS[solver]
    rng = np.random.default_rng(3)
    for _ in range(50):
        rho = rng.normal(size=param.size) * (3.0 if solver == "axis-angles" else 1.5)
        if solver == "axis-angles":  # past a half turn, within the optimiser's box
            rho *= (math.pi + rng.uniform(0.0, 2.0)) / np.linalg.norm(rho)
        out = np.array(param.canonical(rho.tolist()))
        R0 = np.array(param.scalar_evaluate(rho.tolist())[0])
        R1 = np.array(param.scalar_evaluate(out.tolist())[0])
        np.testing.assert_allclose(R1, R0, atol=1e-12)
        if solver == "quaternions":
            assert np.linalg.norm(out) == pytest.approx(2.0)
        else:
            assert np.linalg.norm(out) <= math.pi + 1e-12
            np.testing.assert_allclose(rotvec_to_matrix(out[None])[0], R0, atol=1e-12)


def _distance(T: np.ndarray, T0: np.ndarray, anchor: np.ndarray) -> float:
    """``sqrt(|T r - T0 r|**2 + angle(R, R0)**2)`` at the body point ``r = anchor``."""
    du = T[:3, :3] @ anchor + T[:3, 3] - T0[:3, :3] @ anchor - T0[:3, 3]
    angle = pose_distance(T, T0, 1.0, anchor) - np.linalg.norm(du)
    return float(np.hypot(np.linalg.norm(du), angle))


@pytest.mark.parametrize("solver", SOLVERS)
def test_deeper_band_targets_keep_the_optima_of_the_cup_grasp(solver: str) -> None:
    """The first restoration's targets past the bands' middles: optima as near as the exact's.

    The exact solver's pose is measured at its anchor point; the iterative solve takes that
    point as its reference. No start may end farther from its initial pose than the exact
    pose by more than 1e-6 (the iterative pose may be nearer: the manifold is mixed).
    """
    base = _task("cup_grasp.json")
    ctol = base.constraint_tol
    for problem in _random_starts(base, 12, seed=11):
        ((obj, specs),) = solve_order(problem)
        T0 = problem.objects[obj].T_world_object
        poses = {problem.fixed_id: problem.objects[problem.fixed_id].T_world_object}
        om = object_manifold(obj, specs, poses, T0)
        anchor = om.manifold.anchor
        model = Model(problem, PARAMETRISATIONS[solver])
        sel = select_rows(model, range(len(problem.constraints)))
        deep = restore(model, sel, model.x0, ctol, 1.0, RESTORED_INSIDE, RESTORED_DAMPING)
        assert deep.feasible
        assert _exact_residuals(problem, model.poses(deep.x)).max() <= ctol
        sol = solve(problem, solver=solver, reference={obj: anchor})
        assert sol.status == "solved", sol.message
        T = next(o.T_world_object for o in sol.objects if o.id == obj)
        T_exact = next(o.T_world_object for o in solve_exact(problem).objects if o.id == obj)
        assert _distance(T, T0, anchor) <= _distance(T_exact, T0, anchor) + 1e-6


def test_restoration_stops_near_feasible_when_asked() -> None:
    """``near``: stops within that many row tolerances, no later than a full restoration."""
    base = _task("cup_grasp.json")
    ctol = base.constraint_tol
    for problem in _random_starts(base, 10, seed=7):
        model = Model(problem, PARAMETRISATIONS["quaternions"])
        sel = select_rows(model, range(len(problem.constraints)))
        full = restore(model, sel, model.x0, ctol)
        near = restore(model, sel, model.x0, ctol, near=1e3)
        assert near.feasible and full.feasible
        assert near.evaluations <= full.evaluations
        # every row within 1e3 of its NLopt tolerance (half of constraint-tol, in m/rad)
        res = _exact_residuals(problem, model.poses(near.x))
        assert res.max() <= 1e3 * ctol
