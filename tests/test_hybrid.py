"""The hybrid solver (thesis Section 3.6): exact seeds, then the iterative solver.

Solutions are checked by independent forward kinematics; the seed by the
exact manifold's own membership test on the tool pose it reaches.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner
from robot_tasks import gripper_task, plane

from cstr.cli.main import main
from cstr.schemas.loader import validate_task
from cstr.solver.api import solve_task
from cstr.solver.exact import solve as solve_exact
from cstr.solver.problem import build_problem
from cstr.solver.robot.configuration import build_configuration_problem
from cstr.solver.robot.configuration import solve as solve_iterative
from cstr.solver.robot.hybrid import seed
from cstr.solver.robot.hybrid import solve as solve_hybrid
from cstr.solver.robot.model import load_robot
from cstr.solver.robot.scene import build_scene
from cstr.solver.robot.tool import load_tool


def _objects_task() -> dict[str, Any]:
    return {
        "solver": "hybrid",
        "fixedPoseId": 0,
        "objectPoses": [
            {"id": 0},
            {
                "id": 1,
                "transformation": [[1, 0, 0, 0.1], [0, 1, 0, 0], [0, 0, 1, 0.5], [0, 0, 0, 1]],
            },
        ],
        "constraints": [
            {
                "geometries": "plane_plane",
                "type": "coincident",
                "fixed": plane(0, 0.0, [0, 0, 1]),
                "constrained": plane(1, 0.0, [0, 0, -1]),
            }
        ],
    }


def test_hybrid_without_robots_is_the_exact_solution() -> None:
    task = validate_task(_objects_task())
    hybrid = solve_task(task)
    exact = solve_exact(build_problem(task))
    assert hybrid.status == "solved" and hybrid.solver == "hybrid"
    np.testing.assert_allclose(hybrid.objects[1].T_world_object, exact.objects[1].T_world_object)
    assert hybrid.dof == exact.dof == 3


def test_hybrid_solves_a_loop_the_exact_solver_cannot_order() -> None:
    """Box 2 is 0.2 m above box 1 and 0.2 m above the floor: a loop of three objects."""
    data = _objects_task()
    data["objectPoses"].append(
        {"id": 2, "transformation": [[1, 0, 0, 0], [0, 1, 0, 0.2], [0, 0, 1, 1.0], [0, 0, 0, 1]]}
    )
    data["constraints"] += [
        {
            "geometries": "plane_plane",
            "type": "distance",
            "value": 0.2,
            "fixed": plane(1, 0.0, [0, 0, 1]),
            "constrained": plane(2, 0.0, [0, 0, -1]),
        },
        {
            "geometries": "plane_plane",
            "type": "distance",
            "value": 0.2,
            "fixed": plane(0, 0.0, [0, 0, 1]),
            "constrained": plane(2, 0.0, [0, 0, -1]),
        },
    ]
    task = validate_task(data)
    from cstr.solver.errors import UnorderableObjects

    with pytest.raises(UnorderableObjects):
        solve_exact(build_problem(task))
    solution = solve_task(task)
    assert solution.status == "solved" and solution.solver == "hybrid"
    assert all(c.satisfied for c in solution.constraints)
    assert "exact stage skipped" in (solution.message or "")
    z = {o.id: o.T_world_object[2, 3] for o in solution.objects}
    assert z[1] == pytest.approx(0.0, abs=1e-6) and z[2] == pytest.approx(0.2, abs=1e-6)


def _robot_task(height: float = 0.1) -> dict[str, Any]:
    task = gripper_task("hybrid", height)
    task["solver-params"] = {"samples": 20}
    return task


def _problem(data: dict[str, Any]):
    task = validate_task(data)
    scene = build_scene(task)
    problem = build_problem(task, None, scene)
    return build_configuration_problem(problem, scene, task.environment, task.obstacles)


def _tcp_height_and_axis(q: np.ndarray) -> tuple[float, float]:
    tool = load_tool("parallel_gripper")
    T = load_robot("ur5").fk(q, "tool0") @ np.asarray(tool.T_flange_tool)
    tcp = T[:3, :3] @ tool.features["tcp"].point + T[:3, 3]
    return float(tcp[2]), float(T[:3, 2] @ np.array([0.0, 0.0, -1.0]))


def test_seed_lies_on_the_manifold() -> None:
    cp = _problem(_robot_task())
    s = seed(cp, cp.scene.start, rng=np.random.default_rng(1))
    assert s.reached == (1,) and not s.unreached
    height, along = _tcp_height_and_axis(s.q)
    assert height == pytest.approx(0.1, abs=1e-5)
    assert along == pytest.approx(1.0, abs=1e-9)


def test_hybrid_converges_from_random_starts_where_the_solution_holds() -> None:
    cp = _problem(_robot_task())
    robot = cp.scene.robots[0].robot
    rng = np.random.default_rng(7)
    solved_hybrid = solved_iterative = 0
    for k in range(12):
        start = robot.random_configuration(rng)
        cpk = cp._replace(start=start)
        hybrid = solve_hybrid(cpk, seed_value=k)
        iterative = solve_iterative(cpk)
        for solution in (hybrid, iterative):
            if solution.status == "solved":
                height, along = _tcp_height_and_axis(solution.robots[0].configuration)
                assert height == pytest.approx(0.1, abs=1e-5)
                assert along == pytest.approx(1.0, abs=1e-6)
        solved_hybrid += hybrid.status == "solved"
        solved_iterative += iterative.status == "solved"
    assert solved_hybrid >= solved_iterative
    assert solved_hybrid >= 11


def test_hybrid_without_details_is_the_same_solution_without_dof_and_nullspaces() -> None:
    """``details=False`` (the controller's ticks, the benchmarks) changes only the reports."""
    cp = _problem(_robot_task())
    rng = np.random.default_rng(3)
    for k in range(4):
        cpk = cp._replace(start=cp.scene.robots[0].robot.random_configuration(rng))
        full = solve_hybrid(cpk, seed_value=k)
        lean = solve_hybrid(cpk, seed_value=k, details=False)
        assert lean.status == full.status == "solved"
        np.testing.assert_array_equal(lean.robots[0].configuration, full.robots[0].configuration)
        assert [c.residual for c in lean.constraints] == [c.residual for c in full.constraints]
        # the TCP height and the approach axis fix 3 of the tool's 6 pose DoF
        assert full.dof == 3 and lean.dof == 0
        assert full.objects[1].nullspace is not None and lean.objects[1].nullspace is None


@pytest.mark.parametrize(
    "name", ["table47_tray_grasp.json", "table47_tray_grasp_iiwa14.json", "table46_cup_grasp.json"]
)
def test_seed_residuals_are_the_rows_residuals(name: str) -> None:
    """The exact solver's residuals at the seed's FK poses equal the joint-space rows' ones."""
    from cstr.solver.bench.scenarios import load_robot_problem
    from cstr.solver.robot.hybrid import _seed_residuals

    _, cp = load_robot_problem(Path(__file__).parents[1] / "tasks" / "robots" / name)
    rng = np.random.default_rng(5)
    lo, hi = cp.limits
    for k in range(5):
        q = rng.uniform(lo, hi)
        s = seed(cp.advanced(q, {}), q, rng=k)
        got = _seed_residuals(cp, s)
        assert got is not None
        residuals, poses = got
        np.testing.assert_allclose(residuals, cp.geometry.residuals(s.q), rtol=0, atol=1e-12)
        for obj, T in cp.geometry.poses(s.q).items():
            np.testing.assert_allclose(poses[obj], T, rtol=0, atol=1e-12)


def test_seed_residuals_need_every_constraint_on_a_seeded_object() -> None:
    """An object the seed could not reach leaves its constraints to the rows (None)."""
    from cstr.solver.robot.hybrid import _seed_residuals

    reached = seed(_problem(_robot_task()), _problem(_robot_task()).scene.start, rng=1)
    assert reached.reached == (1,)
    assert _seed_residuals(_problem(_robot_task()), reached) is not None
    cp = _problem(_robot_task(height=5.0))  # out of reach
    far = seed(cp, cp.scene.start, samples=3, rng=1)
    assert far.unreached and _seed_residuals(cp, far) is None


def test_seed_draws_no_samples_past_its_deadline() -> None:
    """A controller tick's deadline ends the direct sampling (the iterative stage follows)."""
    import time

    cp = _problem(_robot_task(height=5.0))  # out of reach: every sample fails
    late = seed(cp, cp.scene.start, samples=20, rng=1, deadline=time.perf_counter())
    assert late.samples == 0 and "0 samples" in late.unreached[1]
    full = seed(cp, cp.scene.start, samples=20, rng=1)
    assert full.samples == 20


def test_dual_arm_seed_redraws_the_arm_that_set_the_shared_torso() -> None:
    """The second gripper out of reach from the torso the first one set: the first is redrawn."""
    from cstr.solver.bench.scenarios import load_robot_problem
    from cstr.solver.robot.hybrid import _seed_residuals

    path = Path(__file__).parents[1] / "tasks" / "robots" / "table46_tray_grasp_dual.json"
    _, cp = load_robot_problem(path)
    rng = np.random.default_rng(11)
    lo, hi = cp.limits
    both = 0
    for k in range(20):
        q = rng.uniform(lo, hi)
        s = seed(cp.advanced(q, {}), q, rng=k)
        if s.reached == (1, 2):
            both += 1
            residuals, _ = _seed_residuals(cp, s)
            assert residuals.max() <= 1e-6  # both grippers on their handles at the seed
    assert both >= 19  # one pass alone reaches both from about two starts in three


def test_unreachable_task_is_infeasible_after_the_samples(tmp_path: Path) -> None:
    data = copy.deepcopy(_robot_task(height=5.0))  # 5 m above the table: out of reach
    path = tmp_path / "far.json"
    path.write_text(json.dumps(data))
    result = CliRunner().invoke(main, ["solve", str(path), "--json"])
    assert result.exit_code == 1, result.output
    out = json.loads(result.stdout)
    assert out["status"] in ("infeasible", "not_converged")
    assert "20 samples" in out["message"]
    assert "Traceback" not in result.output


def test_exact_with_robots_is_the_ik_of_the_projected_pose() -> None:
    """``exact`` with a robot: the projection of the start pose, reached by IK (Table 4.8)."""
    data = _robot_task()
    data["solver"] = "exact"
    task = validate_task(data)
    solution = solve_task(task, None, scene=build_scene(task))
    assert solution.status == "solved" and solution.solver == "exact"
    q = solution.robots[0].configuration
    height, along = _tcp_height_and_axis(q)
    assert height == pytest.approx(0.1, abs=1e-5)
    assert along == pytest.approx(1.0, abs=1e-9)
    # the nearest pose: the TCP (the constrained point) moves straight down onto the plane
    tool = load_tool("parallel_gripper")
    tcp = tool.features["tcp"].point
    start = np.array(data["robots"][0]["start"])
    T0 = load_robot("ur5").fk(start, "tool0") @ np.asarray(tool.T_flange_tool)
    T1 = load_robot("ur5").fk(q, "tool0") @ np.asarray(tool.T_flange_tool)
    p0, p1 = T0[:3, :3] @ tcp + T0[:3, 3], T1[:3, :3] @ tcp + T1[:3, 3]
    np.testing.assert_allclose(p1[:2], p0[:2], atol=1e-5)
