"""Feasibility restoration of the iterative solver (solver/iterative/restoration.py).

The restored poses are checked with the exact solver's residuals
(:func:`cstr.solver.constraints.residual`), not the iterative rows, and the
final solve against the restored start: SLSQP from there only gets nearer.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from cstr.schemas.loader import load_task
from cstr.solver.constraints import residual
from cstr.solver.geometry.rotations import make_pose, random_rotations, rotvec_to_matrix
from cstr.solver.iterative import solve
from cstr.solver.iterative.model import Model
from cstr.solver.iterative.parametrisation import PARAMETRISATIONS
from cstr.solver.iterative.reduction import select_rows
from cstr.solver.iterative.restoration import _least_norm_step, restore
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
    for k, n in ((1, 6), (4, 7), (6, 6), (9, 14)):
        A = rng.normal(size=(k, n))
        r = rng.normal(size=k)
        N = A @ A.T
        N += 1e-2 * np.trace(N) / k * np.eye(k)
        expected = A.T @ np.linalg.solve(N, r)
        np.testing.assert_allclose(_least_norm_step(A.tolist(), r.tolist()), expected, atol=1e-12)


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
