"""The iterative solver end to end: agreement with the exact solver, priorities, statuses, CLI.

Comparison metric: the exact projection is the nearest pose in
``angle(R, R0) + |T r - T0 r|`` with ``r`` its anchor point (see
:mod:`cstr.solver.exact`); it minimises both terms at once when the anchor's
manifold does not depend on the rotation, so it also minimises
``sqrt(|T r - T0 r|**2 + angle**2)``, which is what the iterative solver
minimises with ``r`` as its reference point. We compare the two solutions in
that Euclidean combination (:func:`_distance`): the sum has a kink where one
term is zero (a free translation, say), where the small stopping error of a
smooth optimiser would show up linearly rather than squared.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from random_features import random_feature, random_pose, seeds

from cstr.cli.main import main as cli
from cstr.schemas.loader import load_task
from cstr.schemas.result import Result
from cstr.solver.api import solve_task
from cstr.solver.errors import NoSolution
from cstr.solver.exact import object_manifold, solve_order
from cstr.solver.exact import solve as solve_exact
from cstr.solver.geometry.features import feature
from cstr.solver.geometry.rotations import pose_distance
from cstr.solver.iterative import solve
from cstr.solver.problem import ConstraintSpec, ObjectSpec, Problem, build_problem

TASKS = Path(__file__).resolve().parent.parent / "tasks"
SOLVERS = ("quaternions", "axis-angles")


# the single equality constraints the exact solver projects onto exactly (cf. tests/test_exact.py)
EXACT_CASES = [
    ("plane_plane", "coincident", None), ("plane_plane", "distance", "d"),
    ("plane_plane", "parallel", None), ("plane_plane", "perpendicular", None),
    ("plane_plane", "angle", "a"), ("line_line", "coincident", None),
    ("line_line", "parallel", None), ("line_line", "distance", "d"),
    ("line_line", "perpendicular", None), ("cylinder_cylinder", "concentric", None),
    ("circle_circle", "concentric", None), ("point_point", "coincident", None),
    ("point_point", "distance", "d"), ("line_point", "coincident", None),
    ("line_point", "distance", "d"), ("plane_point", "coincident", None),
    ("plane_point", "distance", "d"), ("sphere_point", "coincident", None),
    ("cylinder_point", "coincident", None), ("circle_point", "coincident", None),
    ("plane_line", "coincident", None), ("plane_line", "distance", "d"),
    ("plane_line", "parallel", None), ("plane_line", "perpendicular", None),
    ("frame_frame", "transform", None),
]


def _distance(T: np.ndarray, T0: np.ndarray, anchor: np.ndarray) -> float:
    """``sqrt(|T r - T0 r|**2 + angle(R, R0)**2)`` at the body point ``r = anchor``."""
    du = T[:3, :3] @ anchor + T[:3, 3] - T0[:3, :3] @ anchor - T0[:3, 3]
    angle = pose_distance(T, T0, 1.0, anchor) - np.linalg.norm(du)
    return float(np.hypot(np.linalg.norm(du), angle))


def _problem(specs, T_fixed, T0, params: dict[str, Any] | None = None) -> Problem:
    objs = {0: ObjectSpec(0, "a", T_fixed, True), 1: ObjectSpec(1, "b", T0, False)}
    return Problem(objs, tuple(specs), 0, "quaternions", params=params)


@pytest.mark.parametrize("case", EXACT_CASES, ids=lambda c: f"{c[0]}-{c[1]}")
@settings(max_examples=8, deadline=None)
@given(seed=seeds)
def test_single_constraint_agrees_with_the_exact_projection(case, seed: int) -> None:
    geometries, type_, bound = case
    rng = np.random.default_rng(seed)
    kf, kc = geometries.split("_")
    value = None
    if bound == "d":
        value = float(rng.uniform(-0.5, 0.5) if kf == "plane" else rng.uniform(0.05, 0.6))
    elif bound == "a":
        value = float(rng.uniform(0.1, np.pi - 0.1))
    target = random_pose(rng, 0.3) if type_ == "transform" else None
    flip = bool(rng.integers(2))
    f, c = random_feature(kf, rng), random_feature(kc, rng)
    spec = ConstraintSpec(0, "c0", geometries, type_, flip, f, c, 0, 1, value=value, target=target)
    T_fixed, T0 = random_pose(rng), random_pose(rng)
    # restarts guard against the occasional local minimum of a local optimiser
    problem = _problem([spec], T_fixed, T0, {"restarts": 3, "max-time": 0.5})
    exact = solve_exact(problem).objects[1].T_world_object
    anchor = object_manifold(1, [spec], {0: T_fixed}, T0).manifold.anchor
    for name in SOLVERS:
        sol = solve(problem, solver=name, seed=seed, reference={1: anchor})
        assert sol.status == "solved", sol.message
        assert sol.constraints[0].satisfied and sol.constraints[0].residual <= 1e-6
        np.testing.assert_array_equal(sol.objects[0].T_world_object, T_fixed)
        d_iter = _distance(sol.objects[1].T_world_object, T0, anchor)
        assert abs(d_iter - _distance(exact, T0, anchor)) <= 1e-4


def _anchors(problem: Problem) -> tuple[dict[int, np.ndarray], bool]:
    """The exact solver's anchor per moving object, and whether every manifold is invariant."""
    poses = {problem.fixed_id: problem.objects[problem.fixed_id].T_world_object}
    anchors, invariant = {}, True
    for obj, specs in solve_order(problem):
        om = object_manifold(obj, specs, poses, problem.objects[obj].T_world_object)
        anchors[obj] = om.manifold.anchor
        invariant &= om.manifold.rotation_invariant
        poses[obj] = om.T_solved
    return anchors, invariant


@pytest.mark.parametrize("name", sorted(p.name for p in TASKS.glob("*.json")))
@pytest.mark.parametrize("solver", SOLVERS)
def test_bundled_task_agrees_with_the_exact_solver(name: str, solver: str) -> None:
    """Constraints hold to constraint-tol; the distance matches the exact solution's.

    One moving object with an invariant manifold: the exact pose is the nearest, so the
    distances agree within 1e-4. Several objects: the exact solver places them one after
    the other, the iterative one jointly, so its own objective is at most the exact one's.
    """
    loaded = load_task(TASKS / name)
    problem = build_problem(loaded.task, loaded.path)
    # agreement, not speed: half turns of several objects may need more than 50 ms
    problem = problem._replace(params={**problem.params, "max-time": 1.0})
    ctol = problem.constraint_tol
    try:
        exact = solve_exact(problem)
    except NoSolution:
        sol = solve(problem, solver=solver)
        assert sol.status == "solved", sol.message
        return
    anchors, invariant = _anchors(problem)
    sol = solve(problem, solver=solver, reference=anchors)
    assert sol.status == "solved", sol.message
    assert all(c.satisfied and c.residual <= ctol for c in sol.constraints)
    assert sol.dof == exact.dof
    start = {o.id: o.T_world_object for o in problem.objects.values()}
    iterative = {o.id: o.T_world_object for o in sol.objects}
    exact_poses = {o.id: o.T_world_object for o in exact.objects}
    np.testing.assert_array_equal(iterative[problem.fixed_id], start[problem.fixed_id])
    if len(anchors) == 1 and invariant:
        (obj, anchor), = anchors.items()
        d_iter = _distance(iterative[obj], start[obj], anchor)
        assert abs(d_iter - _distance(exact_poses[obj], start[obj], anchor)) <= 1e-4
    else:
        def objective(poses):
            return sum(_distance(poses[o], start[o], r) ** 2 for o, r in anchors.items())

        exact_value = objective(exact_poses)
        assert objective(iterative) <= exact_value * (1 + 1e-6) + 1e-9


@pytest.mark.parametrize("name", ["point_welding.json", "plane_distance.json", "assembly.json"])
def test_cobyla_solves_bundled_tasks(name: str) -> None:
    loaded = load_task(TASKS / name)
    problem = build_problem(loaded.task, loaded.path)
    problem = problem._replace(params={**problem.params, "algorithm": "cobyla", "max-time": 1.0})
    anchors, _ = _anchors(problem)
    exact = solve_exact(problem)
    (obj, anchor), = anchors.items()
    T0 = problem.objects[obj].T_world_object
    d_exact = _distance(exact.objects[obj].T_world_object, T0, anchor)
    for solver in SOLVERS:
        sol = solve(problem, solver=solver, reference=anchors)
        assert sol.status == "solved" and all(c.satisfied for c in sol.constraints)
        d = _distance(next(o for o in sol.objects if o.id == obj).T_world_object, T0, anchor)
        assert abs(d - d_exact) <= 1e-3  # COBYLA stops less precisely than SLSQP


# --- priorities (Section 3.5.3, Algorithm 2) ------------------------------------------------


def _plane_and_point(priorities: tuple[int, int], rng: np.random.Generator) -> Problem:
    """Plane coincidence (object 1's face on z = 0) and a point distance it contradicts.

    The fixed point is at height 1 above the plane; object 1's origin, on its face, must be
    0.5 from it: impossible while the face is on the plane (the least distance is 1).
    """
    plane = ConstraintSpec(0, "face on table", "plane_plane", "coincident", False,
                           feature("plane", [0, 0, 0], [0, 0, 1.0]),
                           feature("plane", [0, 0, 0], [0, 0, -1.0]), 0, 1,
                           priority=priorities[0])
    near = ConstraintSpec(1, "near the lamp", "point_point", "distance", False,
                          feature("point", [0.2, -0.1, 1.0]), feature("point", [0, 0, 0]), 0, 1,
                          priority=priorities[1], value=0.5)
    return _problem([plane, near], np.eye(4), random_pose(rng, 0.5))


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_low_priority_contradiction_keeps_the_high_priority_constraint(
    solver: str, seed: int
) -> None:
    sol = solve(_plane_and_point((1, 2), np.random.default_rng(seed)), solver=solver)
    plane, near = sol.constraints
    assert sol.status == "solved"
    assert plane.satisfied and plane.residual <= 1e-6
    # the least violation: the origin right below the point, 1 m from it, 0.5 m too far
    assert not near.satisfied and near.residual == pytest.approx(0.5, abs=1e-5)
    # the violation reached is frozen with a margin of constraint-tol; since the distance is
    # stationary there, the margin leaves the origin a disk of radius ~sqrt(2 * tol) to move in
    np.testing.assert_allclose(sol.objects[1].T_world_object[:3, 3], [0.2, -0.1, 0.0], atol=2e-3)
    assert "near the lamp" in sol.message and "priority 2" in sol.message
    assert "minimised" in near.message


@pytest.mark.parametrize("solver", SOLVERS)
def test_swapped_priorities_sacrifice_the_plane(solver: str) -> None:
    """Distance first: the origin 0.5 m from the point, as low as possible: 0.5 above z = 0."""
    sol = solve(_plane_and_point((2, 1), np.random.default_rng(3)), solver=solver)
    plane, near = sol.constraints
    assert sol.status == "solved"
    assert near.satisfied and near.residual <= 1e-6
    assert not plane.satisfied and plane.residual == pytest.approx(0.5, abs=1e-5)
    np.testing.assert_allclose(sol.objects[1].T_world_object[:3, 3], [0.2, -0.1, 0.5], atol=2e-3)


def test_contradiction_at_the_top_level_is_infeasible_and_named() -> None:
    problem = _plane_and_point((1, 1), np.random.default_rng(4))
    sol = solve(problem)
    assert sol.status == "infeasible"
    assert "face on table" in sol.message or "near the lamp" in sol.message
    assert not all(c.satisfied for c in sol.constraints)


def test_three_levels_each_kept_as_far_as_possible() -> None:
    """Level 3 asks for the origin at x = 1 on the plane, far from the lamp; level 2 wins."""
    rng = np.random.default_rng(5)
    base = _plane_and_point((1, 2), rng)
    far = ConstraintSpec(2, "at x = 1", "point_point", "coincident", False,
                         feature("point", [1.0, 0, 0]), feature("point", [0, 0, 0]), 0, 1,
                         priority=3)
    sol = solve(base._replace(constraints=base.constraints + (far,)))
    plane, near, at = sol.constraints
    assert sol.status == "solved" and plane.satisfied
    assert near.residual == pytest.approx(0.5, abs=1e-5)
    assert not at.satisfied


# --- statuses, restarts, stopping ----------------------------------------------------------


def _weld(params: dict[str, Any]) -> Problem:
    loaded = load_task(TASKS / "point_welding.json")
    problem = build_problem(loaded.task, loaded.path)
    return problem._replace(params={**problem.params, **params})


def test_running_out_of_evaluations_is_not_converged_and_named() -> None:
    sol = solve(_weld({"max-evals": 1}))
    assert sol.status == "not_converged"
    assert "tip on spot" in sol.message and " m" in sol.message
    assert not sol.constraints[0].satisfied


def test_restarts_are_reproducible_and_never_worse() -> None:
    base = solve(_weld({}))
    a = solve(_weld({"restarts": 4}), seed=11)
    b = solve(_weld({"restarts": 4}), seed=11)
    np.testing.assert_array_equal(a.objects[1].T_world_object, b.objects[1].T_world_object)
    T0 = _weld({}).objects[1].T_world_object
    assert (pose_distance(a.objects[1].T_world_object, T0)
            <= pose_distance(base.objects[1].T_world_object, T0) + 1e-9)
    assert a.status == "solved"


def test_a_start_that_already_satisfies_stays_put() -> None:
    problem = _weld({})
    solved = solve(problem).objects[1].T_world_object
    objs = dict(problem.objects)
    objs[1] = objs[1]._replace(T_world_object=solved)
    again = solve(problem._replace(objects=objs))
    np.testing.assert_allclose(again.objects[1].T_world_object, solved, atol=1e-9)


def test_redundant_and_two_moving_objects() -> None:
    """A repeated constraint, and a constraint between two moving objects, solve jointly."""
    rng = np.random.default_rng(6)
    coinc = ConstraintSpec(0, "c0", "plane_plane", "coincident", False,
                           feature("plane", [0, 0, 0], [0, 0, 1.0]),
                           feature("plane", [0, 0, 0], [0, 0, -1.0]), 0, 1)
    chain = ConstraintSpec(2, "c2", "point_point", "coincident", False,
                           feature("point", [0.1, 0, 0]), feature("point", [0, 0, 0]), 1, 2)
    objs = {i: ObjectSpec(i, f"o{i}", np.eye(4) if i == 0 else random_pose(rng), i == 0)
            for i in range(3)}
    problem = Problem(objs, (coinc, coinc._replace(index=1, name="c1"), chain), 0, "quaternions")
    sol = solve(problem)
    assert sol.status == "solved" and all(c.satisfied for c in sol.constraints)
    assert sol.dof == 3 + 3  # object 1 slides and turns on the plane; object 2 only turns
    assert all(o.nullspace is None for o in sol.objects)


# --- API and CLI ----------------------------------------------------------------------------


def _write(tmp_path: Path, data: dict[str, Any]) -> Path:
    path = tmp_path / "task.json"
    path.write_text(json.dumps(data))
    return path


def _assembly() -> dict[str, Any]:
    return json.loads((TASKS / "assembly.json").read_text())


@pytest.mark.parametrize("solver", SOLVERS)
def test_api_and_cli_dispatch_to_the_iterative_solver(tmp_path: Path, solver: str) -> None:
    loaded = load_task(TASKS / "assembly.json")
    assert solve_task(loaded.task, loaded.path, solver=solver).solver == solver
    out = tmp_path / "result.json"
    result = CliRunner().invoke(cli, ["solve", str(TASKS / "assembly.json"), "--solver", solver,
                                      "-o", str(out)])
    assert result.exit_code == 0, result.output
    data = json.loads(out.read_text())
    Result.model_validate(data)  # objects without a nullspace manifold are valid
    assert data["solver"] == solver and data["nullspace"] == {"dof": 1}
    assert "nullspace" not in data["objects"][1]
    assert all(c["satisfied"] for c in data["constraints"])


def test_cli_priorities_and_not_converged(tmp_path: Path) -> None:
    data = _assembly()
    data["solver"] = "axis-angles"
    data["solver-params"] = {"max-evals": 1}
    result = CliRunner().invoke(cli, ["solve", str(_write(tmp_path, data)), "--json"])
    assert result.exit_code == 1
    assert json.loads(result.stdout)["status"] == "not_converged"
    assert "no solution (not_converged)" in result.stderr


@pytest.mark.parametrize(
    "params, path, expected",
    [
        ({"f-tol": -1}, "solver-params.f-tol", "at least 0"),
        ({"f-tol-abs": -1e-9}, "solver-params.f-tol-abs", "at least 0"),
        ({"x-tol-abs": -1}, "solver-params.x-tol-abs", "at least 0"),
        ({"constraint-tol": -1e-6}, "solver-params.constraint-tol", "at least 0"),
        ({"algorithm": "bfgs"}, "solver-params.algorithm", "'slsqp' or 'cobyla'"),
        ({"restarts": -1}, "solver-params.restarts", "at least 0"),
        ({"max-evals": 0}, "solver-params.max-evals", "at least 1"),
    ],
)
def test_bad_solver_params_exit_2_naming_the_path(
    tmp_path: Path, params: dict[str, Any], path: str, expected: str
) -> None:
    data = _assembly()
    data["solver"] = "quaternions"
    data["solver-params"] = params
    result = CliRunner().invoke(cli, ["solve", str(_write(tmp_path, data))])
    assert result.exit_code == 2
    assert path in result.stderr and expected in result.stderr
    assert "Traceback" not in result.output + result.stderr
