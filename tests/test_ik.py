"""Inverse kinematics: random reachable poses, partial targets, failures and ``cstr ik``.

Solutions are checked by independent forward kinematics (a fresh ``pin.Data``,
``pin.log3`` of the relative rotation). The solves use a generous time budget
with a cap on the attempts, so the success rates measured here do not depend
on the machine's speed or load (benchmarks/test_bench_ik.py measures the 5 ms
budget).
"""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin
import pytest
from click.testing import CliRunner

from cstr.cli.main import main
from cstr.solver.errors import InputError, UnknownFrame
from cstr.solver.robot.ik import IKResult, IKSolver, solve_ik
from cstr.solver.robot.ik_targets import PoseTarget
from cstr.solver.robot.model import load_robot

TOL = 1e-6
ROBOTS = ("ur5", "panda", "iiwa14")
SAMPLES = 1000
ATTEMPTS = 30  # cap per solve (about 30 x 0.3 ms of work)


def _fk(robot, q: np.ndarray, frame: str) -> np.ndarray:
    """Independent FK: a fresh data, forward kinematics and the frame placement."""
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, q)
    fid = robot.model.getFrameId(frame)
    return pin.updateFramePlacement(robot.model, data, fid).homogeneous.copy()


def _angle(R_a: np.ndarray, R_b: np.ndarray) -> float:
    return float(np.linalg.norm(pin.log3(R_a.T @ R_b)))


def _within(robot, q: np.ndarray) -> bool:
    return bool(np.all(q >= robot.lower) and np.all(q <= robot.upper))


@pytest.fixture(scope="module", params=ROBOTS)
def robot(request):
    return load_robot(request.param)


def test_random_reachable_poses(robot):
    """>= 99% of FK poses of random configurations solved to 1e-6 m / 1e-6 rad in limits."""
    rng = np.random.default_rng(20261213)
    frame = robot.flanges[0]
    # the numerical solver alone (the closed forms are tested in tests/test_analytic_ik.py)
    solver = IKSolver(robot.model, frame, robot.lower, robot.upper, analytic=False)
    targets = robot.random_configuration(rng, SAMPLES)
    seeds = robot.random_configuration(rng, SAMPLES)
    solved = 0
    for q_target, seed in zip(targets, seeds, strict=True):
        T = _fk(robot, q_target, frame)
        result = solver.solve(T, seed, budget=1.0, max_attempts=ATTEMPTS, rng=rng)
        if not result.success:
            continue
        solved += 1
        T_q = _fk(robot, result.q, frame)
        assert np.linalg.norm(T_q[:3, 3] - T[:3, 3]) <= TOL
        assert _angle(T_q[:3, :3], T[:3, :3]) <= TOL
        assert _within(robot, result.q)
        assert result.solver in ("lm", "slsqp")
        assert result.position_error <= TOL and result.rotation_error <= TOL
    assert solved >= 0.99 * SAMPLES


def test_seed_at_solution_is_returned(robot):
    rng = np.random.default_rng(5)
    q = robot.random_configuration(rng)
    frame = robot.flanges[0]
    result = solve_ik(robot.model, frame, _fk(robot, q, frame), q, rng=rng)
    assert result.success and result.attempts == 1
    np.testing.assert_allclose(result.q, q, atol=1e-9)


def test_closest_mode_is_no_farther_than_first(robot):
    """``closest`` keeps the solution nearest the seed: never farther than ``first``'s."""
    rng = np.random.default_rng(11)
    frame = robot.flanges[0]
    solver = IKSolver(robot.model, frame, robot.lower, robot.upper)
    for _ in range(5):
        T = _fk(robot, robot.random_configuration(rng), frame)
        seed = robot.random_configuration(rng)
        first = solver.solve(T, seed, budget=1.0, max_attempts=ATTEMPTS, rng=1)
        closest = solver.solve(T, seed, mode="closest", budget=1.0, max_attempts=ATTEMPTS, rng=1)
        assert first.success and closest.success
        assert closest.attempts >= first.attempts
        assert np.linalg.norm(closest.q - seed) <= np.linalg.norm(first.q - seed) + 1e-12
        T_q = _fk(robot, closest.q, frame)
        assert np.linalg.norm(T_q[:3, 3] - T[:3, 3]) <= TOL


def _partial_cases(robot, rotation: str, position: bool, n: int = 40):
    rng = np.random.default_rng(3)
    frame = robot.flanges[0]
    solver = IKSolver(robot.model, frame, robot.lower, robot.upper)
    out = []
    for _ in range(n):
        T = _fk(robot, robot.random_configuration(rng), frame)
        # a different target rotation: only the constrained part must be met
        target = PoseTarget(T, position=position, rotation=rotation, axis="z")
        result = solver.solve(
            target, robot.random_configuration(rng), budget=1.0, max_attempts=ATTEMPTS, rng=rng
        )
        assert result.success
        assert _within(robot, result.q)
        out.append((T, _fk(robot, result.q, frame), result))
    return out


def test_position_only_leaves_rotation_free(robot):
    cases = _partial_cases(robot, "none", True)
    free = []
    for T, T_q, result in cases:
        assert np.linalg.norm(T_q[:3, 3] - T[:3, 3]) <= TOL
        assert result.rotation_error == 0.0
        free.append(_angle(T_q[:3, :3], T[:3, :3]))
    assert max(free) > 0.1  # the orientation was not driven to the pose's


def test_axis_target_leaves_rotation_about_axis_free(robot):
    cases = _partial_cases(robot, "axis", True)
    about = []
    for T, T_q, result in cases:
        assert np.linalg.norm(T_q[:3, 3] - T[:3, 3]) <= TOL
        z, z_target = T_q[:3, 2], T[:3, 2]
        angle = np.arctan2(np.linalg.norm(np.cross(z, z_target)), z @ z_target)
        assert angle <= TOL
        assert result.rotation_error <= TOL
        about.append(_angle(T_q[:3, :3], T[:3, :3]))
    assert max(about) > 0.1


def test_orientation_only(robot):
    cases = _partial_cases(robot, "full", False, n=20)
    for T, T_q, result in cases:
        assert _angle(T_q[:3, :3], T[:3, :3]) <= TOL
        assert result.position_error == 0.0


@pytest.mark.parametrize(
    ("name", "frame"), [("dual_ur5", "left_tool0"), ("dual_ur5", "right_tool0"), ("gantry", None)]
)
def test_other_robots(name, frame):
    """The 13-DoF dual arm (one arm's frame, torso shared) and the prismatic gantry."""
    robot = load_robot(name)
    frame = frame or robot.flanges[0]
    solver = IKSolver(robot.model, frame, robot.lower, robot.upper)
    rng = np.random.default_rng(2)
    for _ in range(50):
        T = _fk(robot, robot.random_configuration(rng), frame)
        result = solver.solve(
            T, robot.random_configuration(rng), budget=1.0, max_attempts=ATTEMPTS, rng=rng
        )
        assert result.success and _within(robot, result.q)
        T_q = _fk(robot, result.q, frame)
        assert np.linalg.norm(T_q[:3, 3] - T[:3, 3]) <= TOL
        assert _angle(T_q[:3, :3], T[:3, :3]) <= TOL


def test_unreachable_target_reports_best_error():
    robot = load_robot("ur5")
    T = np.eye(4)
    T[:3, 3] = [5.0, 0.0, 0.5]  # the UR5 reaches about 0.85 m
    result = solve_ik(robot.model, "tool0", T, budget=0.003, rng=0)
    assert isinstance(result, IKResult)
    assert not result.success and result.solver == ""
    assert result.attempts >= 1
    assert _within(robot, result.q)
    T_q = _fk(robot, result.q, "tool0")
    assert result.position_error == pytest.approx(np.linalg.norm(T_q[:3, 3] - T[:3, 3]))
    assert 3.5 < result.position_error < 5.0


def test_bad_input():
    robot = load_robot("ur5")
    with pytest.raises(UnknownFrame):
        IKSolver(robot.model, "no_such_frame")
    solver = IKSolver(robot.model, "tool0")
    with pytest.raises(InputError):
        solver.solve(np.eye(4), np.zeros(5))
    with pytest.raises(InputError):
        solver.solve(np.eye(4), mode="fastest")
    with pytest.raises(InputError):
        PoseTarget(np.eye(4), position=False, rotation="none")
    with pytest.raises(InputError):
        PoseTarget(np.eye(4), rotation="axis", axis="w")
    with pytest.raises(InputError):
        PoseTarget(np.ones((4, 4)))


def _pose_args(T: np.ndarray) -> list[str]:
    quat = pin.Quaternion(T[:3, :3])  # x, y, z, w
    values = [*T[:3, 3], quat.x, quat.y, quat.z, quat.w]
    return ["--pose", *(f"{v:.12f}" for v in values)]


def test_cli_ik_json():
    robot = load_robot("panda")
    rng = np.random.default_rng(8)
    q = robot.random_configuration(rng)
    T = _fk(robot, q, "panda_link8")
    result = CliRunner().invoke(
        main, ["ik", "panda", *_pose_args(T), "--seed", "3", "--budget", "0.5", "--json"]
    )
    assert result.exit_code == 0, result.output
    out = json.loads(result.output)
    assert out["success"] is True and out["frame"] == "panda_link8"
    T_q = _fk(robot, np.array(out["q"]), "panda_link8")
    assert np.linalg.norm(T_q[:3, 3] - T[:3, 3]) <= 1e-6
    assert _angle(T_q[:3, :3], T[:3, :3]) <= 1e-6


def test_cli_ik_text_and_position_only():
    robot = load_robot("ur5")
    T = _fk(robot, robot.home, "tool0")
    result = CliRunner().invoke(main, ["ik", "ur5", *_pose_args(T), "--position-only"])
    assert result.exit_code == 0, result.output
    assert "q " in result.output and "position error" in result.output


def test_cli_ik_exit_codes():
    runner = CliRunner()
    far = ["--pose", "5", "0", "0", "0", "0", "0", "1"]
    result = runner.invoke(main, ["ik", "ur5", *far, "--budget", "0.002"])
    assert result.exit_code == 1
    assert "not found" in result.output
    pose = ["--pose", "0.3", "0.1", "0.4", "0", "0", "0", "1"]
    cases = [
        (["ik", "no_robot", *pose], "robot"),
        (["ik", "ur5", *pose, "--frame", "nope"], "--frame"),
        (["ik", "ur5", *pose, "--start", "0,0,0"], "--start"),
        (["ik", "ur5", *pose, "--start", "0,0,9,0,0,0"], "--start"),
        (["ik", "ur5", "--pose", "0", "0", "0", "0", "0", "0", "0"], "--pose"),
        (["ik", "ur5", *pose, "--budget", "-1"], "--budget"),
    ]
    for args, name in cases:
        result = runner.invoke(main, args)
        assert result.exit_code == 2, (args, result.output)
        assert name in result.output, (args, result.output)
