"""Tasks with robots: the configuration-space solver and the task-file extension.

Solutions are checked by independent forward kinematics of the solved joint
values (not by the solver's own residuals), collision distances by a fresh
distance query, manipulability by the singular values of a fresh Jacobian.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner
from robot_tasks import START, gripper_task

from cstr.cli.main import main
from cstr.schemas.loader import validate_task
from cstr.solver.api import solve_task
from cstr.solver.robot.model import load_robot
from cstr.solver.robot.scene import build_scene
from cstr.solver.robot.tool import load_tool

TABLE_HEIGHT = 0.1


def _task(**extra: Any) -> dict[str, Any]:
    """UR5 with a parallel gripper: TCP 0.1 m above the table plane, approach pointing down."""
    task = gripper_task("quaternions", TABLE_HEIGHT, approach="plane_line")
    task.update(extra)
    return task


def _solve(data: dict[str, Any], **kwargs: Any):
    task = validate_task(data)
    scene = build_scene(task)
    return solve_task(task, None, scene=scene, **kwargs)


def _tool_pose(q: np.ndarray) -> np.ndarray:
    """Independent FK: UR5 flange pose times the gripper's mount transform."""
    robot = load_robot("ur5")
    tool = load_tool("parallel_gripper")
    return robot.fk(q, "tool0") @ np.asarray(tool.T_flange_tool)


def _tcp(T_world_tool: np.ndarray) -> np.ndarray:
    tcp = load_tool("parallel_gripper").features["tcp"].point
    return T_world_tool[:3, :3] @ tcp + T_world_tool[:3, 3]


def test_tool_feature_constraints_hold_by_independent_fk() -> None:
    solution = _solve(_task())
    assert solution.status == "solved"
    q = solution.robots[0].configuration
    robot = load_robot("ur5")
    assert robot.within_limits(q, 1e-9)
    T = _tool_pose(q)
    assert _tcp(T)[2] == pytest.approx(TABLE_HEIGHT, abs=1e-6)
    assert T[:3, 2] @ np.array([0.0, 0.0, -1.0]) == pytest.approx(1.0, abs=1e-9)
    # the reported tool object pose is the FK pose
    gripper = next(o for o in solution.objects if o.id == 1)
    np.testing.assert_allclose(gripper.T_world_object, T, atol=1e-9)
    # 6 joints, 2 equality rows (plane distance, 2-row direction): 3 free DoF
    assert solution.dof == 3


def test_closest_configuration_is_the_default_goal() -> None:
    """From a start already on the plane, the solver stays put (eq. 3.8)."""
    first = _solve(_task())
    q1 = first.robots[0].configuration
    again = _task()
    again["robots"][0]["start"] = q1.tolist()
    second = _solve(again)
    np.testing.assert_allclose(second.robots[0].configuration, q1, atol=1e-5)


def test_collision_distance_is_kept() -> None:
    free = _solve(_task())
    q_free = free.robots[0].configuration
    robot = load_robot("ur5")
    # an obstacle where the forearm is in the unconstrained solution
    elbow = robot.fk(q_free, "wrist_1_link")[:3, 3]
    forearm = 0.5 * (elbow + robot.fk(q_free, "forearm_link")[:3, 3])
    T = np.eye(4)
    T[:3, 3] = forearm + np.array([0.0, 0.0, 0.09])
    obstacle = {"name": "ball", "shape": "sphere", "radius": 0.05, "transformation": T.tolist()}
    d_min = 0.03
    data = _task(
        obstacles=[obstacle], environment=[{"type": "collision", "min": d_min, "name": "keep"}]
    )
    from cstr.solver.robot.collision import RobotCollision
    from cstr.solver.robot.shapes import Obstacle

    check = RobotCollision(
        robot.model, robot.collision_model, [Obstacle("ball", "sphere", (0.05,), T)]
    )
    assert check.min_distance(q_free) < d_min  # the obstacle matters
    solution = _solve(data)
    assert solution.status == "solved"
    q = solution.robots[0].configuration
    assert check.min_distance(q) >= d_min - 1e-6
    assert _tcp(_tool_pose(q))[2] == pytest.approx(TABLE_HEIGHT, abs=1e-6)
    report = solution.environment[0]
    assert report.name == "keep" and report.satisfied
    assert report.value == pytest.approx(check.min_distance(q), abs=1e-9)


def _yoshikawa(q: np.ndarray) -> float:
    J = load_robot("ur5").jacobian(q, "tool0")
    return float(np.prod(np.linalg.svd(J, compute_uv=False)))


def test_manipulability_goal_raises_yoshikawa_measure() -> None:
    stretched = [0.0, -0.4, 0.25, -1.4, -1.57, 0.0]  # the nearest solution is near-singular
    plain_task = _task()
    plain_task["robots"][0]["start"] = stretched
    best_task = _task(environment=[{"type": "manipulability", "priority": 2}])
    best_task["robots"][0]["start"] = stretched
    plain, best = _solve(plain_task), _solve(best_task)
    assert best.status == "solved"
    q_plain, q_best = plain.robots[0].configuration, best.robots[0].configuration
    assert _yoshikawa(q_best) > _yoshikawa(q_plain) * 1.5
    assert _tcp(_tool_pose(q_best))[2] == pytest.approx(TABLE_HEIGHT, abs=1e-6)


def test_lower_priority_contradiction_does_not_break_higher() -> None:
    data = _task()
    contradicting = copy.deepcopy(data["constraints"][0])
    contradicting.update(value=0.3, priority=2, name="too_high")
    data["constraints"].append(contradicting)
    solution = _solve(data)
    assert solution.status == "solved"
    q = solution.robots[0].configuration
    assert _tcp(_tool_pose(q))[2] == pytest.approx(TABLE_HEIGHT, abs=1e-6)
    report = solution.constraints[2]
    assert not report.satisfied
    assert report.residual == pytest.approx(0.2, abs=1e-4)


def test_joint_velocity_limit_bounds_the_step() -> None:
    period, speed = 0.1, 0.5
    data = _task(environment=[{"type": "jointVelocity", "period": period, "max": [speed] * 6}])
    solution = _solve(data)
    q = solution.robots[0].configuration
    assert np.all(np.abs(q - np.array(START)) <= speed * period + 1e-9)
    # the plane is out of reach within one period: no solution, and the result says so
    assert solution.status != "solved"
    assert "c0" in (solution.message or "")


def test_grasped_object_moves_with_the_tool() -> None:
    """A box held by the gripper: its bottom face is placed on the table."""
    T_box = np.eye(4)
    T_box[:3, 3] = [0.5, 0.1, 0.4]
    data = _task()
    data["objectPoses"].append(
        {"id": 2, "name": "box", "attachedTo": 1, "transformation": T_box.tolist()}
    )
    data["constraints"] = [
        {
            "geometries": "plane_plane",
            "type": "coincident",
            "fixed": {"poseIndex": 0, "point": [0, 0, 0], "normal": [0, 0, 1]},
            "constrained": {"poseIndex": 2, "point": [0, 0, -0.05], "normal": [0, 0, -1]},
        }
    ]
    task = validate_task(data)
    scene = build_scene(task)
    T_tool_box = np.linalg.inv(_tool_pose(np.array(START))) @ T_box
    solution = solve_task(task, None, scene=scene)
    assert solution.status == "solved"
    q = solution.robots[0].configuration
    T_solved = _tool_pose(q) @ T_tool_box
    bottom = T_solved[:3, :3] @ np.array([0, 0, -0.05]) + T_solved[:3, 3]
    assert bottom[2] == pytest.approx(0.0, abs=1e-6)
    assert T_solved[:3, 2] @ np.array([0.0, 0.0, 1.0]) == pytest.approx(1.0, abs=1e-6)
    box = next(o for o in solution.objects if o.id == 2)
    np.testing.assert_allclose(box.T_world_object, T_solved, atol=1e-9)


# --- bad input -------------------------------------------------------------------------------


def _run_cli(tmp_path: Path, data: dict[str, Any]) -> tuple[int, str]:
    path = tmp_path / "task.json"
    path.write_text(json.dumps(data))
    result = CliRunner().invoke(main, ["solve", str(path)])
    return result.exit_code, result.output + (result.stderr if result.stderr_bytes else "")


def _broken(change) -> dict[str, Any]:
    data = _task()
    change(data)
    return data


@pytest.mark.parametrize(
    ("change", "path", "words"),
    [
        (lambda d: d["robots"][0].update(model="ur55"), "robots[0].model", "unknown robot"),
        (lambda d: d["robots"][0].update(start=[0.0] * 5), "robots[0].start", "expected 6"),
        (
            lambda d: d["robots"][0]["start"].__setitem__(1, 9.0),
            "robots[0].start[1]",
            "outside its limits",
        ),
        (
            lambda d: d["robots"][0]["tools"][0].update(tool="hammer"),
            "robots[0].tools[0].tool",
            "unknown tool",
        ),
        (
            lambda d: d["robots"][0]["tools"][0].update(flange="nose"),
            "robots[0].tools[0].flange",
            "unknown frame",
        ),
        (
            lambda d: d["robots"][0]["tools"][0].update(parameters={"finger_lenght": 0.1}),
            "robots[0].tools[0].parameters",
            "finger_lenght",
        ),
        (
            lambda d: d["constraints"][0]["constrained"].update(feature="nozzle"),
            "constraints[0].constrained.feature",
            "no feature 'nozzle'",
        ),
        (
            lambda d: d["constraints"][0]["constrained"].update(feature="approach"),
            "constraints[0].constrained.feature",
            "needs a point",
        ),
        (
            lambda d: d.update(environment=[{"type": "manipulability", "frame": "hand"}]),
            "environment[0].frame",
            "unknown frame",
        ),
        (
            lambda d: d.update(environment=[{"type": "collision"}]),
            "environment[0].min",
            "missing key 'min'",
        ),
        (
            lambda d: d.update(environment=[{"type": "collision", "min": 0.1, "robot": "b"}]),
            "environment[0].robot",
            "no robot 'b'",
        ),
        (
            lambda d: d["objectPoses"][1].update(transformation=np.eye(4).tolist()),
            "objectPoses[1].transformation",
            "robot's tool",
        ),
    ],
)
def test_bad_robot_input_exits_2_naming_the_field(
    tmp_path: Path, change, path: str, words: str
) -> None:
    code, output = _run_cli(tmp_path, _broken(change))
    assert code == 2, output
    assert path in output and words in output
    assert "Traceback" not in output


ROBOT_TASKS = Path(__file__).resolve().parent.parent / "tasks" / "robots"


def _readme_dof() -> dict[str, int]:
    import re

    rows = {}
    for line in (ROBOT_TASKS / "README.md").read_text().splitlines():
        m = re.match(r"\|\s*`([\w.]+\.json)`\s*\|.*\|\s*(\d+)\s*\|\s*$", line)
        if m:
            rows[m.group(1)] = int(m.group(2))
    return rows


def test_every_robot_task_has_a_readme_line() -> None:
    assert {p.name for p in ROBOT_TASKS.glob("*.json")} == set(_readme_dof())


@pytest.mark.parametrize("name", sorted(_readme_dof()))
def test_bundled_robot_task_solves(name: str) -> None:
    from cstr.schemas.loader import load_task

    loaded = load_task(ROBOT_TASKS / name)
    solution = solve_task(loaded.task, loaded.path, scene=loaded.scene)
    assert solution.status == "solved"
    assert solution.dof == _readme_dof()[name] == loaded.task.meta["expectedDof"]
    assert all(c.satisfied for c in solution.constraints)
    assert all(e.satisfied for e in solution.environment)
    for robot, entry in zip(solution.robots, loaded.scene.robots, strict=True):
        assert entry.robot.within_limits(robot.configuration, 1e-9)
    # every tool-bound object sits where independent FK puts it
    for obj, mount in loaded.scene.bound.items():
        entry = loaded.scene.robots[mount.robot]
        q = solution.robots[mount.robot].configuration
        T = load_robot(entry.model_name, entry.robot.T_world_base).fk(q, mount.flange)
        pose = next(o.T_world_object for o in solution.objects if o.id == obj)
        np.testing.assert_allclose(pose, T @ mount.T_flange_tool, atol=1e-9)


def test_cartesian_speed_limit_bounds_the_tool_motion() -> None:
    """A tool speed limit over one period: the tool moves at most v dt, towards the plane."""
    period, speed = 0.1, 0.5
    data = _task(
        environment=[{"type": "cartesianVelocity", "period": period, "max": speed, "priority": 1}]
    )
    # the plane is farther than v dt: priority 2 for the plane, so the speed limit wins
    for c in data["constraints"]:
        c["priority"] = 2
    solution = _solve(data)
    q = solution.robots[0].configuration
    start = _tool_pose(np.array(START))
    moved = np.linalg.norm(_tool_pose(q)[:3, 3] - start[:3, 3])
    assert moved <= speed * period + 1e-6
    assert moved > 0.5 * speed * period  # it did move towards the plane
    assert solution.environment[0].satisfied
    assert not solution.constraints[0].satisfied  # the plane is out of reach this period


def test_zone_speed_limit_applies_inside_the_zone() -> None:
    """Every link origin starts inside a slow zone: none moves more than its limit allows."""
    period, slow = 0.1, 0.2
    zone = {"shape": "sphere", "radius": 3.0, "max": slow, "name": "cell"}
    data = _task(environment=[{"type": "zones", "period": period, "zones": [zone], "max": 5.0}])
    for c in data["constraints"]:
        c["priority"] = 2
    solution = _solve(data)
    q = solution.robots[0].configuration
    robot = load_robot("ur5")
    import pinocchio as pin

    bodies = [
        f.name for f in robot.model.frames if f.type == pin.FrameType.BODY and f.parentJoint > 0
    ]
    q0 = np.array(START)
    for name in bodies:
        step = np.linalg.norm(robot.fk(q, name)[:3, 3] - robot.fk(q0, name)[:3, 3])
        assert step <= slow * period + 1e-6, name
    assert solution.environment[0].satisfied


def test_grasped_mesh_keeps_clear_of_an_obstacle(tmp_path: Path) -> None:
    """A grasped box mesh collides as its hull: it stays d_min from a ball near its goal."""
    import trimesh

    trimesh.creation.box(extents=(0.06, 0.06, 0.1)).export(tmp_path / "box.stl")
    free = _task()
    T_box = _tool_pose(np.array(START))
    T_box[:3, 3] = _tcp(T_box)
    free["objectPoses"].append(
        {
            "id": 2,
            "name": "box",
            "attachedTo": 1,
            "file": "box.stl",
            "transformation": T_box.tolist(),
        }
    )
    (tmp_path / "free.json").write_text(json.dumps(free))
    from cstr.schemas.loader import load_task

    loaded = load_task(tmp_path / "free.json")
    q_free = solve_task(loaded.task, loaded.path, scene=loaded.scene).robots[0].configuration
    T_tool_box = np.linalg.inv(_tool_pose(np.array(START))) @ T_box
    box_free = _tool_pose(q_free) @ T_tool_box
    ball = np.eye(4)
    ball[:3, 3] = box_free[:3, 3] + np.array([0.0, 0.0, -0.1])  # just below the held box
    radius, d_min = 0.04, 0.02
    blocked = copy.deepcopy(free)
    blocked["obstacles"] = [
        {"name": "ball", "shape": "sphere", "radius": radius, "transformation": ball.tolist()}
    ]
    blocked["environment"] = [{"type": "collision", "min": d_min}]
    (tmp_path / "blocked.json").write_text(json.dumps(blocked))
    loaded = load_task(tmp_path / "blocked.json")
    solution = solve_task(loaded.task, loaded.path, scene=loaded.scene)
    assert solution.status == "solved"
    mesh = trimesh.load(tmp_path / "box.stl")

    def gap(T: np.ndarray) -> float:
        moved = mesh.copy()
        moved.apply_transform(T)
        closest, distance, _ = trimesh.proximity.closest_point(moved, ball[None, :3, 3])
        inside = moved.contains(ball[None, :3, 3])[0]
        return (-1.0 if inside else 1.0) * float(distance[0]) - radius

    assert gap(box_free) < d_min  # without the constraint the box comes too close
    q = solution.robots[0].configuration
    assert gap(_tool_pose(q) @ T_tool_box) >= d_min - 1e-6


@pytest.mark.parametrize(
    "name", ["ur5_plane_distance.json", "ur5_cup_grasp_collision.json", "panda_cylinder_grasp.json"]
)
def test_row_jacobians_match_central_differences(name: str) -> None:
    """dg/dq of every row (geometric through FK, collision, ...) against eq. (3.7) differences."""
    from cstr.schemas.loader import load_task
    from cstr.solver.problem import build_problem
    from cstr.solver.robot.configuration import build_configuration_problem

    loaded = load_task(ROBOT_TASKS / name)
    problem = build_problem(loaded.task, loaded.path, loaded.scene)
    cp = build_configuration_problem(
        problem, loaded.scene, loaded.task.environment, loaded.task.obstacles, loaded.path
    )
    rng = np.random.default_rng(3)
    robot = loaded.scene.robots[0].robot
    for _ in range(3):
        q = robot.random_configuration(rng)
        for row in cp.rows:
            # GJK distances carry ~1e-11 m of noise: a larger step keeps it below atol
            contact = row.type in ("collision", "selfCollision")
            step, atol = (1e-5, 1e-5) if contact else (1e-7, 2e-6)
            J = np.array(row.term.jacobian(q))
            numeric = np.empty_like(J)
            for i in range(len(q)):
                dq = np.zeros(len(q))
                dq[i] = step
                numeric[:, i] = (row.term.value(q + dq) - row.term.value(q - dq)) / (2 * step)
            if contact:  # pairs beyond the cutoff report a bound: constant rows, no gradient
                exact = row.term.exact(q)
                assert not J[~exact].any()
                J, numeric = J[exact], numeric[exact]
            np.testing.assert_allclose(J, numeric, atol=atol, err_msg=row.name)


def test_moving_an_obstacle_refreshes_the_distances() -> None:
    from cstr.solver.problem import build_problem
    from cstr.solver.robot.configuration import build_configuration_problem

    T = np.eye(4)
    T[:3, 3] = [2.0, 2.0, 2.0]
    data = _task(
        obstacles=[
            {"name": "ball", "shape": "sphere", "radius": 0.05, "transformation": T.tolist()}
        ],
        environment=[{"type": "collision", "min": 0.02}],
    )
    task = validate_task(data)
    scene = build_scene(task)
    cp = build_configuration_problem(
        build_problem(task, None, scene), scene, task.environment, task.obstacles
    )
    q = scene.start
    far = cp.rows[-1].term.closest(q)[0]
    value_far = cp.rows[-1].term.value(q).min()
    near = load_robot("ur5").fk(q, "wrist_1_link")
    near[:3, 3] += [0.0, 0.0, 0.2]
    cp = cp.advanced(q, {"ball": near})
    assert cp.rows[-1].term.value(q).min() < value_far
    assert cp.rows[-1].term.closest(q)[0] < far - 1.0
