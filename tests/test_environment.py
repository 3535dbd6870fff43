"""Robot/environment terms (thesis Table 2.6, Section 2.5, eqs. 2.4 and 3.8) on UR5 and Panda."""

from __future__ import annotations

import importlib.metadata

import numpy as np
import pinocchio as pin
import pytest

from cstr.solver.errors import InputError, UnknownFrame
from cstr.solver.robot.environment import (
    BoxZone,
    CartesianVelocityLimit,
    ClosestConfiguration,
    JointLimits,
    JointVelocityLimits,
    Kinematics,
    ManipulabilityObjective,
    MinManipulability,
    MonitoredPoint,
    SmallestCartesianMotion,
    SphereZone,
    WeightedSum,
    WholeBodyZones,
    body_origins,
    manipulability,
)

STEP = 1e-7  # central-difference step (rad)
TOL = 2e-6  # agreement of analytic and central-difference derivatives


def _robots_dir():
    dist = importlib.metadata.distribution("example-robot-data")
    return dist.locate_file("cmeel.prefix/share/example-robot-data/robots")


def _ur5() -> pin.Model:
    return pin.buildModelFromUrdf(str(_robots_dir() / "ur_description/urdf/ur5_robot.urdf"))


def _panda() -> pin.Model:
    full = pin.buildModelFromUrdf(str(_robots_dir() / "panda_description/urdf/panda.urdf"))
    fingers = [full.getJointId(f"panda_finger_joint{k}") for k in (1, 2)]
    return pin.buildReducedModel(full, fingers, pin.neutral(full))


MODELS = {"ur5": (_ur5(), "tool0"), "panda": (_panda(), "panda_hand_tcp")}


@pytest.fixture(params=sorted(MODELS))
def robot(request):
    model, tool = MODELS[request.param]
    return Kinematics(model), tool


def _random_q(kin: Kinematics, rng: np.random.Generator) -> np.ndarray:
    lo = np.maximum(kin.model.lowerPositionLimit, -np.pi)
    hi = np.minimum(kin.model.upperPositionLimit, np.pi)
    return rng.uniform(lo, hi)


def _central(f, q: np.ndarray) -> np.ndarray:
    """Central differences of f at q: (..., n) with the last axis over joints."""
    cols = []
    for i in range(q.size):
        e = np.zeros_like(q)
        e[i] = STEP
        cols.append((np.asarray(f(q + e)) - np.asarray(f(q - e))) / (2 * STEP))
    return np.stack(cols, axis=-1)


def _check_term(term, q: np.ndarray) -> None:
    jac = term.jacobian(q)
    assert jac.shape == (term.size, q.size)
    assert term.value(q).shape == (term.size,)
    assert term.lower.shape == term.upper.shape == (term.size,)
    np.testing.assert_allclose(jac, _central(term.value, q), atol=TOL, rtol=TOL)


def _check_objective(objective, q: np.ndarray) -> None:
    np.testing.assert_allclose(
        objective.gradient(q), _central(objective.value, q), atol=TOL, rtol=TOL
    )


# --- kinematics cache -----------------------------------------------------------------


def test_jacobian_derivative_matches_central_differences(robot):
    kin, tool = robot
    rng = np.random.default_rng(1)
    frames = [kin.frame_id(tool), kin.frame_id(kin.model.frames[-3].name)]
    for _ in range(5):
        q = _random_q(kin, rng)
        for frame in frames:
            numeric = _central(lambda x, f=frame: kin.jacobian(x, f).copy(), q)
            np.testing.assert_allclose(kin.jacobian_derivative(q, frame), numeric, atol=TOL)


def test_jacobian_matches_central_differences_of_the_pose(robot):
    kin, tool = robot
    frame = kin.frame_id(tool)
    q = _random_q(kin, np.random.default_rng(2))
    position = _central(lambda x: kin.placement(x, frame)[1].copy(), q)
    np.testing.assert_allclose(kin.jacobian(q, frame)[:3], position, atol=TOL)
    rotation = kin.placement(q, frame)[0].copy()
    angular = _central(lambda x: rotation @ pin.log3(rotation.T @ kin.placement(x, frame)[0]), q)
    np.testing.assert_allclose(kin.jacobian(q, frame)[3:], angular, atol=TOL)


def test_terms_at_one_configuration_share_one_forward_kinematics(robot):
    kin, tool = robot
    rng = np.random.default_rng(3)
    q_prev = _random_q(kin, rng)
    terms = [
        CartesianVelocityLimit(kin, tool, q_prev, 0.01, linear=1.0, angular=1.0),
        MinManipulability(kin, tool, 0.01),
        WholeBodyZones(kin, body_origins(kin), [], 1.0, q_prev, 0.01),
    ]
    q = q_prev + 0.01
    before = kin.evaluations
    for term in terms:
        term.value(q)
        term.jacobian(q.copy())
    assert kin.evaluations == before + 1
    kin.update(q + 1e-3)
    assert kin.evaluations == before + 2


def test_cached_arrays_are_read_only_and_input_is_checked(robot):
    kin, tool = robot
    q = np.zeros(kin.n)
    with pytest.raises(ValueError):
        kin.jacobian(q, kin.frame_id(tool))[0, 0] = 1.0
    with pytest.raises(InputError):
        kin.update(np.zeros(kin.n + 1))
    with pytest.raises(UnknownFrame) as error:
        kin.frame_id("no_such_frame")
    assert tool in error.value.available


def test_models_with_multi_dof_joints_are_refused():
    path = _robots_dir() / "ur_description/urdf/ur5_robot.urdf"
    with pytest.raises(InputError, match="one-DoF"):
        Kinematics(pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer()))


# --- joint limits and joint velocity limits -----------------------------------------------


def test_joint_limits_report_violations(robot):
    kin, _ = robot
    limits = JointLimits(kin)
    lo, hi = limits.bounds()
    np.testing.assert_array_equal(lo, kin.model.lowerPositionLimit)
    q = (lo + hi) / 2
    assert limits.satisfied(q)
    q[0] = hi[0] + 0.25
    np.testing.assert_allclose(limits.violation(q), np.eye(kin.n)[0] * 0.25)
    _check_term(limits, (lo + hi) / 2)


def test_joint_velocity_bounds_contain_q_prev_and_shrink_with_dt(robot):
    kin, _ = robot
    rng = np.random.default_rng(4)
    q_prev = _random_q(kin, rng)
    widths = []
    for dt in (0.1, 0.01, 0.001):
        term = JointVelocityLimits(kin, q_prev, dt)
        lo, hi = term.bounds()
        assert np.all(lo <= q_prev) and np.all(q_prev <= hi)
        assert np.all(hi - lo <= 2 * kin.model.velocityLimit * dt + 1e-12)
        widths.append(hi - lo)
    assert np.all(widths[0] >= widths[1]) and np.all(widths[1] > widths[2])
    np.testing.assert_allclose(widths[2], 2 * kin.model.velocityLimit * 0.001)
    _check_term(term, q_prev)


def test_joint_velocity_bounds_stay_within_joint_limits(robot):
    kin, _ = robot
    q_prev = kin.model.upperPositionLimit - 1e-3
    term = JointVelocityLimits(kin, q_prev, 0.1, velocity=1.0)
    np.testing.assert_array_equal(term.upper, kin.model.upperPositionLimit)
    np.testing.assert_allclose(term.lower, q_prev - 0.1)
    term.set_previous(q_prev - 0.5)
    np.testing.assert_allclose(term.upper, q_prev - 0.4)
    with pytest.raises(InputError):
        term.set_previous(kin.model.upperPositionLimit + 1.0)
    with pytest.raises(InputError):
        JointVelocityLimits(kin, q_prev, 0.0)


# --- Cartesian velocity and whole-body zones -------------------------------------------------


def test_cartesian_velocity_gradients_and_values(robot):
    kin, tool = robot
    rng = np.random.default_rng(5)
    frame = kin.frame_id(tool)
    for _ in range(5):
        q_prev = _random_q(kin, rng)
        q = q_prev + rng.normal(scale=0.2, size=kin.n)
        term = CartesianVelocityLimit(kin, tool, q_prev, dt=0.05, linear=0.5, angular=1.0)
        _check_term(term, q)
        r0, p0 = (a.copy() for a in kin.placement(q_prev, frame))
        r1, p1 = kin.placement(q, frame)
        angle = np.arccos(np.clip((np.trace(r0.T @ r1) - 1) / 2, -1, 1))
        np.testing.assert_allclose(term.value(q), [np.sum((p1 - p0) ** 2), angle**2], atol=1e-12)
        np.testing.assert_allclose(term.upper, [(0.5 * 0.05) ** 2, (1.0 * 0.05) ** 2])
    # At q_prev both rows are 0 with a zero gradient (the squared form is smooth there).
    np.testing.assert_allclose(term.value(q_prev), 0.0, atol=1e-20)
    np.testing.assert_allclose(term.jacobian(q_prev), 0.0, atol=1e-12)
    linear_only = CartesianVelocityLimit(kin, tool, q_prev, dt=0.05, linear=0.5)
    assert linear_only.size == 1
    _check_term(linear_only, q)


def test_whole_body_zone_gradients_with_point_offsets(robot):
    kin, tool = robot
    rng = np.random.default_rng(6)
    points = body_origins(kin) + [
        MonitoredPoint(tool, (0.0, 0.0, 0.1)),
        MonitoredPoint(kin.model.frames[-3].name, (0.05, -0.02, 0.03)),
    ]
    zones = [SphereZone([0.3, 0.0, 0.5], 0.4, 0.25), BoxZone(np.eye(4), [1, 1, 0.3], 0.1)]
    for _ in range(3):
        q_prev = _random_q(kin, rng)
        term = WholeBodyZones(kin, points, zones, 1.0, q_prev, 0.02)
        _check_term(term, q_prev + rng.normal(scale=0.2, size=kin.n))


def test_zone_membership_at_q_prev_gives_the_zone_limit(robot):
    kin, tool = robot
    q_prev = _random_q(kin, np.random.default_rng(7))
    frame = kin.frame_id(tool)
    p_tool = kin.placement(q_prev, frame)[1].copy()
    points = [MonitoredPoint(tool)]
    sphere = SphereZone(p_tool + [0.05, 0, 0], 0.1, 0.25, name="interaction")
    far = SphereZone(p_tool + [1.0, 0, 0], 0.1, 0.05)
    term = WholeBodyZones(kin, points, [far, sphere], 1.5, q_prev, 0.01)
    assert term.zone_index.tolist() == [1]
    np.testing.assert_allclose(term.limits, [0.25])
    np.testing.assert_allclose(term.upper, [(0.25 * 0.01) ** 2])
    # A tighter overlapping box wins; a rotated box that misses the point does not count.
    box = BoxZone(np.eye(4), np.abs(p_tool) + 0.01, 0.1)
    pose = np.eye(4)
    pose[:3, :3] = pin.exp3(np.array([0.0, 0.0, np.pi / 4]))
    pose[:3, 3] = p_tool + [0.2, 0.0, 0.0]
    missing = BoxZone(pose, [0.1, 0.1, 0.1], 0.01)
    assert not missing.contains(p_tool[None])[0]
    term = WholeBodyZones(kin, points, [sphere, box, missing], 1.5, q_prev, 0.01)
    np.testing.assert_allclose(term.limits, [0.1])
    assert term.zone_index.tolist() == [1]
    # The zone moves away: at the next period the point has the global limit.
    sphere.center = p_tool + [1.0, 1.0, 1.0]
    term = WholeBodyZones(kin, points, [sphere], 1.5, q_prev, 0.01)
    np.testing.assert_allclose(term.limits, [1.5])
    assert term.zone_index.tolist() == [-1]
    # Membership is held within a period: moving q does not change the bounds.
    sphere.center = p_tool
    term.set_previous(q_prev)
    upper = term.upper.copy()
    term.value(q_prev + 0.5)
    np.testing.assert_array_equal(term.upper, upper)
    np.testing.assert_allclose(term.limits, [0.25])


# --- manipulability -----------------------------------------------------------------------


def test_manipulability_is_the_volume_of_the_velocity_ellipsoid(robot):
    kin, tool = robot
    rng = np.random.default_rng(8)
    frame = kin.frame_id(tool)
    full = ManipulabilityObjective(kin, tool)
    position = MinManipulability(kin, tool, 0.0, part="position")
    for _ in range(5):
        q = _random_q(kin, rng)
        jac = kin.jacobian(q, frame)
        np.testing.assert_allclose(full.measure(q), np.sqrt(np.linalg.det(jac @ jac.T)))
        np.testing.assert_allclose(
            position.value(q)[0], np.sqrt(np.linalg.det(jac[:3] @ jac[:3].T)), rtol=1e-10
        )
        np.testing.assert_allclose(
            manipulability(jac), np.prod(np.linalg.eigvalsh(jac @ jac.T)) ** 0.5, rtol=1e-8
        )


def test_manipulability_gradients(robot):
    kin, tool = robot
    rng = np.random.default_rng(9)
    terms = [MinManipulability(kin, tool, 0.01, part=p) for p in ("full", "position")]
    objectives = [
        ManipulabilityObjective(kin, tool, form=f) for f in ("inverse", "negative", "log")
    ]
    objectives.append(ManipulabilityObjective(kin, tool, part="position", form="log"))
    for _ in range(4):
        q = _random_q(kin, rng)
        for term in terms:
            _check_term(term, q)
        for objective in objectives:
            _check_objective(objective, q)


def test_ur5_wrist_singularity_has_zero_manipulability():
    kin = Kinematics(MODELS["ur5"][0])
    term = MinManipulability(kin, "tool0", 1e-3)
    rng = np.random.default_rng(10)
    for _ in range(3):
        q = rng.uniform(-np.pi, np.pi, kin.n)
        q[4] = 0.0  # wrist_2 = 0: the wrist_1 and wrist_3 axes are parallel
        assert term.value(q)[0] < 1e-12
        assert not term.satisfied(q)
        # UR5 structure: det J = a2 a3 sin(q3) sin(q5) (...), so w / |sin q5| is constant
        # along q5, and w vanishes with the arm stretched (q3 = 0).
        ratios = []
        for angle in (0.3, 1.0, 2.0, -2.5):
            q[4] = angle
            ratios.append(term.value(q)[0] / abs(np.sin(angle)))
        np.testing.assert_allclose(ratios, ratios[0], rtol=1e-9)
        assert ratios[0] > 1e-4
        stretched = q.copy()
        stretched[2] = 0.0
        assert term.value(stretched)[0] < 1e-12
    q[4] = 0.5
    # The gradient stays finite at the singularity and points out of it.
    grad = term.jacobian(q - np.eye(kin.n)[4] * 0.5)[0]
    assert np.all(np.isfinite(grad))
    assert abs(grad[4]) > 1e-3


# --- objectives ---------------------------------------------------------------------------


def test_objectives_vanish_at_the_reference(robot):
    kin, tool = robot
    rng = np.random.default_rng(11)
    q_ref = _random_q(kin, rng)
    closest = ClosestConfiguration(q_ref, weights=rng.uniform(0.5, 2.0, kin.n))
    motion = SmallestCartesianMotion(
        kin, tool, kin.pose(q_ref, kin.frame_id(tool)), rotation_weight=0.3
    )
    for objective in (closest, motion):
        assert objective.value(q_ref) == pytest.approx(0.0, abs=1e-20)
        np.testing.assert_allclose(objective.gradient(q_ref), 0.0, atol=1e-12)
    q = q_ref + rng.normal(scale=0.3, size=kin.n)
    assert closest.value(q) > 0 and motion.value(q) > 0
    _check_objective(closest, q)
    _check_objective(motion, q)
    both = WeightedSum([closest, motion], [2.0, 0.5])
    assert both.value(q) == pytest.approx(2.0 * closest.value(q) + 0.5 * motion.value(q))
    _check_objective(both, q)


def test_closest_configuration_is_the_weighted_half_square():
    q_ref = np.array([0.1, -0.2, 0.3])
    objective = ClosestConfiguration(q_ref, weights=[1.0, 2.0, 0.0])
    q = np.array([0.6, 0.8, 5.0])
    assert objective.value(q) == pytest.approx(0.5 * (0.25 + 2.0 * 1.0))
    with pytest.raises(InputError):
        ClosestConfiguration(q_ref, weights=[1.0, -1.0, 1.0])


def test_smallest_motion_position_part_is_half_squared_distance(robot):
    kin, tool = robot
    q = _random_q(kin, np.random.default_rng(12))
    reference = kin.pose(q, kin.frame_id(tool))
    reference[:3, 3] += [0.3, 0.0, -0.4]
    objective = SmallestCartesianMotion(kin, tool, reference)
    assert objective.value(q) == pytest.approx(0.5 * 0.25)


# --- in an NLopt SLSQP step ---------------------------------------------------------------


def test_terms_drive_one_slsqp_control_step():
    """One control period on the Panda: raise manipulability within every speed limit."""
    nlopt = pytest.importorskip("nlopt")
    model, tool = MODELS["panda"]
    kin = Kinematics(model)
    q0 = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.7])
    dt = 0.2
    joints = JointVelocityLimits(kin, q0, dt)
    constraints = [
        CartesianVelocityLimit(kin, tool, q0, dt, linear=0.25, angular=1.0),
        WholeBodyZones(kin, body_origins(kin), [SphereZone([0.3, 0, 0.5], 0.3, 0.1)], 0.5, q0, dt),
    ]
    objective = ManipulabilityObjective(kin, tool, form="log")
    opt = nlopt.opt(nlopt.LD_SLSQP, kin.n)
    lower, upper = joints.bounds()
    opt.set_lower_bounds(lower)
    opt.set_upper_bounds(upper)

    def cost(x, grad):
        if grad.size:
            grad[:] = objective.gradient(x)
        return objective.value(x)

    opt.set_min_objective(cost)
    for term in constraints:

        def rows(result, x, grad, term=term):
            if grad.size:
                grad[:] = term.jacobian(x)
            result[:] = term.value(x) - term.upper

        opt.add_inequality_mconstraint(rows, np.full(term.size, 1e-12))
    opt.set_xtol_rel(1e-8)
    opt.set_maxeval(200)
    q = opt.optimize(q0)
    assert objective.measure(q) > objective.measure(q0) * 1.01
    assert joints.satisfied(q)
    for term in constraints:
        assert term.satisfied(q, tolerance=1e-10)
    # Zones at q_prev: the points in the sphere got its limit, the others the global one.
    assert set(constraints[1].limits.tolist()) == {0.1, 0.5}
