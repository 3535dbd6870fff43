"""Closed-form IK: structure detection, FK round trips, completeness, limits, unreachable poses.

Every solution is checked by independent forward kinematics (a fresh
``pin.Data``). Completeness on the UR5 is checked against a dense numerical
search (the numerical IK alone, from many seeds).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from cstr.solver.robot.analytic_ik import analytic_ik, chain_geometry
from cstr.solver.robot.ik import IKSolver
from cstr.solver.robot.ik_targets import PoseTarget
from cstr.solver.robot.model import load_robot

TOL = 1e-9
TWO_PI = 2.0 * math.pi


def _fk(model: pin.Model, q: np.ndarray, frame: int | str) -> np.ndarray:
    data = model.createData()
    pin.forwardKinematics(model, data, q)
    fid = model.getFrameId(frame) if isinstance(frame, str) else frame
    return pin.updateFramePlacement(model, data, fid).homogeneous.copy()


def _matches(model, q, T, frame) -> bool:
    T_q = _fk(model, q, frame)
    dp = np.linalg.norm(T_q[:3, 3] - T[:3, 3])
    dr = np.linalg.norm(pin.log3(T_q[:3, :3].T @ T[:3, :3]))
    return dp <= TOL and dr <= TOL


def _same_angles(a: np.ndarray, b: np.ndarray, tol: float = 1e-6) -> bool:
    """Whether two configurations are equal modulo 2 pi per joint."""
    d = np.mod(a - b + math.pi, TWO_PI) - math.pi
    return bool(np.abs(d).max() <= tol)


@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5")


@pytest.fixture(scope="module")
def iiwa():
    return load_robot("iiwa14")


def test_structure_is_found_from_the_geometry(ur5, iiwa):
    assert analytic_ik(ur5.model, "tool0").kind == "ur6"
    assert analytic_ik(iiwa.model, "iiwa_link_ee").kind == "srs7"
    panda = load_robot("panda")  # its wrist axes do not meet: not SRS
    assert analytic_ik(panda.model, "panda_link8") is None
    gantry = load_robot("gantry")  # prismatic joints
    assert analytic_ik(gantry.model, "gantry_flange") is None
    dual = load_robot("dual_ur5")  # torso + arm: 7 joints, not SRS
    assert analytic_ik(dual.model, "left_tool0", dual.lower, dual.upper) is None
    g = chain_geometry(ur5.model, "tool0")
    assert g.joints.tolist() == list(range(6))
    assert np.allclose(np.linalg.norm(g.axes, axis=1), 1.0)


def test_ur5_round_trip_and_the_generating_configuration_is_among_the_solutions(ur5):
    rng = np.random.default_rng(1)
    ik = analytic_ik(ur5.model, "tool0", ur5.lower, ur5.upper)
    for q in ur5.random_configuration(rng, 200):
        T = _fk(ur5.model, q, "tool0")
        seed = ur5.random_configuration(rng)
        res = ik.solve(T, seed)
        assert res.q.shape[0] >= 1
        for s in res.q:
            assert _matches(ur5.model, s, T, "tool0")
            assert ur5.within_limits(s)
        assert any(_same_angles(s, q) for s in res.q)
        # nearest the seed first
        d = np.sum((res.q - seed) ** 2, axis=1)
        assert np.all(np.diff(d) >= -1e-12)


def test_ur5_all_solutions_against_a_dense_numerical_search(ur5):
    rng = np.random.default_rng(2)
    ik = analytic_ik(ur5.model, "tool0", ur5.lower, ur5.upper)
    numerical = IKSolver(ur5.model, "tool0", ur5.lower, ur5.upper, analytic=False)
    for q in ur5.random_configuration(rng, 3):
        T = _fk(ur5.model, q, "tool0")
        closed = ik.solve(T, q).q
        found: list[np.ndarray] = []
        for seed in ur5.random_configuration(rng, 300):
            r = numerical.solve(T, seed, budget=1.0, max_attempts=1, rng=rng)
            if r.success and not any(_same_angles(r.q, f, 1e-4) for f in found):
                found.append(r.q)
        # every numerical solution is a closed-form one, and the search finds them all
        for f in found:
            assert any(_same_angles(f, c, 1e-4) for c in closed)
        distinct = [
            c for i, c in enumerate(closed) if not any(_same_angles(c, d) for d in closed[:i])
        ]
        assert len(found) == len(distinct)


def test_limits_are_respected_and_wide_joints_move_towards_the_seed(ur5):
    rng = np.random.default_rng(3)
    for _ in range(50):
        q = ur5.random_configuration(rng)
        half = rng.uniform(0.3, 1.5, 6)
        lo = np.maximum(q - half, ur5.lower)
        hi = np.minimum(q + half, ur5.upper)
        ik = analytic_ik(ur5.model, "tool0", lo, hi)
        T = _fk(ur5.model, q, "tool0")
        res = ik.solve(T, ur5.random_configuration(rng))
        assert all(np.all(s >= lo) and np.all(s <= hi) for s in res.q)
        assert any(np.abs(s - q).max() <= 1e-6 for s in res.q)
    ik = analytic_ik(ur5.model, "tool0", ur5.lower, ur5.upper)  # ranges of 4 pi (2 pi: elbow)
    for q in ur5.random_configuration(rng, 50):
        seed = ur5.random_configuration(rng)
        for s in ik.solve(_fk(ur5.model, q, "tool0"), seed).q:
            for i in range(6):  # no other representative in the limits is nearer the seed
                for c in (s[i] - TWO_PI, s[i] + TWO_PI):
                    if ur5.lower[i] <= c <= ur5.upper[i]:
                        assert abs(c - seed[i]) >= abs(s[i] - seed[i]) - 1e-12


def test_unreachable_pose_has_no_solution(ur5, iiwa):
    T = np.eye(4)
    T[:3, 3] = [5.0, 0.0, 0.5]
    for robot in (ur5, iiwa):
        frame = robot.flanges[0]
        res = analytic_ik(robot.model, frame).solve(T, robot.home)
        assert res.q.shape[0] == 0 and res.certain
        r = IKSolver(robot.model, frame, robot.lower, robot.upper).solve(T, robot.home)
        assert not r.success and r.attempts == 1
    # the iiwa14's elbow angle is fixed by the shoulder-wrist distance: outside its limits
    q = iiwa.home.copy()
    q[3] = -1.5
    lo, hi = iiwa.lower.copy(), iiwa.upper.copy()
    lo[3], hi[3] = 0.5, 1.0
    res = analytic_ik(iiwa.model, "iiwa_link_ee", lo, hi).solve(
        _fk(iiwa.model, q, "iiwa_link_ee"), q
    )
    assert res.q.shape[0] == 0 and res.certain


def test_iiwa_round_trip_and_arm_angle(iiwa):
    rng = np.random.default_rng(4)
    frame = "iiwa_link_ee"
    ik = analytic_ik(iiwa.model, frame, iiwa.lower, iiwa.upper)
    found = 0
    for q in iiwa.random_configuration(rng, 200):
        T = _fk(iiwa.model, q, frame)
        res = ik.solve(T, iiwa.random_configuration(rng))
        found += res.q.shape[0] > 0
        for s in res.q:
            assert _matches(iiwa.model, s, T, frame) and iiwa.within_limits(s)
        # at q's own arm angle, q is one of the (up to 8) solutions
        at_psi = ik.solve_arm_angles(T, [ik.arm_angle(q)], q)
        assert any(np.abs(s - q).max() <= 1e-6 for s in at_psi.q)
        # seeded with q itself, the nearest solution is q
        assert np.abs(ik.solve(T, q, limit=1).q[0] - q).max() <= 1e-6
    assert found >= 196  # a random seed's arm angle, else a ring of others


def test_tool_frame_after_the_flange(ur5):
    model = pin.Model(ur5.model)
    flange = model.frames[model.getFrameId("tool0")]
    offset = pin.SE3(pin.utils.rpyToMatrix(0.3, -0.2, 1.0), np.array([0.02, -0.05, 0.15]))
    model.addFrame(
        pin.Frame(
            "tool_test",
            flange.parentJoint,
            model.getFrameId("tool0"),
            flange.placement * offset,
            pin.FrameType.OP_FRAME,
        )
    )
    ik = analytic_ik(model, "tool_test")
    rng = np.random.default_rng(5)
    for q in ur5.random_configuration(rng, 30):
        T = _fk(model, q, "tool_test")
        res = ik.solve(T, q)
        assert np.abs(res.q[0] - q).max() <= 1e-6 and _matches(model, res.q[0], T, "tool_test")


def test_dual_arm_with_the_torso_locked(ur5):
    dual = load_robot("dual_ur5")
    rng = np.random.default_rng(6)
    q = dual.random_configuration(rng)
    lo, hi = dual.lower.copy(), dual.upper.copy()
    lo[0] = hi[0] = q[0]  # torso locked, as the hybrid seed does after the first arm
    for flange in ("left_tool0", "right_tool0"):
        solver = IKSolver(dual.model, flange, lo, hi)
        assert solver.analytic is not None and solver.analytic.kind == "ur6"
        T = _fk(dual.model, q, flange)
        r = solver.solve(T, dual.random_configuration(rng))
        assert r.success and r.solver == "analytic" and r.q[0] == q[0]
        assert _matches(dual.model, r.q, T, flange)


def test_ik_solver_uses_the_closed_form_for_full_poses_only(iiwa):
    rng = np.random.default_rng(7)
    frame = "iiwa_link_ee"
    q = iiwa.random_configuration(rng)
    T = _fk(iiwa.model, q, frame)
    seed = iiwa.random_configuration(rng)
    r = IKSolver(iiwa.model, frame, iiwa.lower, iiwa.upper).solve(T, seed)
    assert r.success and r.solver == "analytic" and r.attempts == 1
    assert r.position_error <= TOL and r.rotation_error <= TOL
    solver = IKSolver(iiwa.model, frame, iiwa.lower, iiwa.upper, analytic=False)
    assert solver.analytic is None
    assert solver.solve(T, seed, budget=1.0, max_attempts=30).solver in ("lm", "slsqp")
    partial = IKSolver(iiwa.model, frame).solve(PoseTarget(T, rotation="none"), seed, budget=1.0)
    assert partial.success and partial.solver in ("lm", "slsqp")


@pytest.mark.parametrize(("name", "joint"), [("ur5", 4), ("iiwa14", 3), ("iiwa14", 1)])
def test_singular_configurations(name, joint):
    """Wrist singular UR5 (q5 = 0), stretched and shoulder-singular iiwa14: still solved.

    At a singularity the closed form's branches meet; what misses the 1e-9 FK
    check by round-off is refined by the numerical solver (``solver="lm"``).
    """
    robot = load_robot(name)
    frame = robot.flanges[0]
    solver = IKSolver(robot.model, frame, robot.lower, robot.upper)
    rng = np.random.default_rng(8)
    for k in range(40):
        q = robot.random_configuration(rng)
        q[joint] = 0.0
        T = _fk(robot.model, q, frame)
        r = solver.solve(T, robot.random_configuration(rng), budget=1.0, max_attempts=20, rng=k)
        assert r.success and robot.within_limits(r.q)
        assert r.solver in ("analytic", "lm", "slsqp")
        tol = TOL if r.solver == "analytic" else 1e-6
        assert r.position_error <= tol and r.rotation_error <= tol


@pytest.mark.parametrize("name", ["ur5", "iiwa14"])
def test_nearest_is_the_first_solution_of_solve(name):
    """``nearest`` (branch and bound) returns exactly ``solve(limit=1)``'s first row.

    Random reachable targets, some at the wrist singularity, with the robot's
    limits and with limits narrowed to +-2 rad (fewer branches, some targets
    without a solution); seeds anywhere in the limits or near the target's
    configuration. ``IKSolver.closed_form`` is the same as ``solve``'s
    closed-form result without a fallback.
    """
    robot = load_robot(name)
    frame = robot.flanges[0]
    rng = np.random.default_rng(11)
    narrow = (np.maximum(robot.lower, -2.0), np.minimum(robot.upper, 2.0))
    for lower, upper in ((robot.lower, robot.upper), narrow):
        ik = analytic_ik(robot.model, frame, lower, upper)
        solver = IKSolver(robot.model, frame, lower, upper)
        empty = 0
        for k in range(150):
            q = robot.random_configuration(rng)
            if k % 10 == 0:
                q[4 if name == "ur5" else 5] = 0.0  # the wrist singularity
            T = _fk(robot.model, q, frame)
            seed = np.clip(robot.random_configuration(rng), lower, upper)
            if k % 3 == 0:
                seed = np.clip(q + rng.normal(0.0, 0.05, q.size), lower, upper)
            first = ik.solve(T, seed, limit=1).q
            got = ik.nearest(T, seed)
            if first.shape[0] == 0:
                empty += 1
                assert got is None
                continue
            np.testing.assert_array_equal(got, first[0])
            np.testing.assert_array_equal(solver.closed_form(T, seed), first[0])
            r = solver.solve(T, seed, fallback=False)
            assert r.success and np.array_equal(r.q, got)
        if lower is narrow[0]:
            assert empty > 0  # some targets out of the narrowed limits


def test_fk_check_accepts_within_the_tolerance_only(ur5):
    """The closed form's FK check against an independent one, on both sides of 1e-9."""
    ik = analytic_ik(ur5.model, "tool0")
    rng = np.random.default_rng(12)
    for k in range(300):
        q = ur5.random_configuration(rng)
        T = _fk(ur5.model, q, "tool0")
        scale = (0.5, 2.0)[k % 2] * TOL
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        if k % 4 < 2:
            T[:3, :3] = pin.exp3(scale * axis) @ T[:3, :3]
        else:
            T[:3, 3] += scale * axis
        assert ik._verify(q, T) == _matches(ur5.model, q, T, "tool0")
