"""Robot models: registry, limits, FK against an independent URDF chain product, Jacobians."""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from cstr.cli.main import main
from cstr.robots import ROBOTS_DIR
from cstr.robots import generate_dual_ur5 as gen
from cstr.solver.errors import InputError, UnknownFrame, UnknownRobot
from cstr.solver.geometry.rotations import matrix_to_rotvec, random_rotations
from cstr.solver.robot.model import (
    Robot,
    describe_robot,
    example_robot_data_dir,
    load_robot,
    robot_names,
    robot_spec,
)

DOF = {"ur5": 6, "panda": 7, "iiwa14": 7, "dual_ur5": 13, "gantry": 6}
NAMES = tuple(DOF)


@pytest.fixture(scope="module")
def robots() -> dict[str, Robot]:
    return {name: load_robot(name) for name in NAMES}


# --- an independent forward kinematics: the product of the URDF's joint transforms ---


def _rpy(r: float, p: float, y: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def _axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues' formula, written out (not the library's)."""
    k = axis / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


class _Chain:
    """Parses a URDF's joints and multiplies origin and motion transforms from the root."""

    def __init__(self, urdf: Path) -> None:
        root = ET.parse(urdf).getroot()
        self.joints = {}
        for j in root.findall("joint"):
            origin = j.find("origin")
            xyz = (
                [0.0] * 3
                if origin is None
                else [float(v) for v in origin.get("xyz", "0 0 0").split()]
            )
            rpy = (
                [0.0] * 3
                if origin is None
                else [float(v) for v in origin.get("rpy", "0 0 0").split()]
            )
            axis = j.find("axis")
            T = np.eye(4)
            T[:3, :3] = _rpy(*rpy)
            T[:3, 3] = xyz
            self.joints[j.find("child").get("link")] = (
                j.get("name"),
                j.get("type"),
                j.find("parent").get("link"),
                T,
                np.array([1.0, 0, 0])
                if axis is None
                else np.array([float(v) for v in axis.get("xyz").split()]),
                j.find("limit"),
            )

    def limits(self) -> dict[str, tuple[float, float, float]]:
        return {
            name: (float(lim.get("lower")), float(lim.get("upper")), float(lim.get("velocity")))
            for name, kind, _, _, _, lim in self.joints.values()
            if kind in ("revolute", "prismatic")
        }

    def fk(self, link: str, q: dict[str, float]) -> np.ndarray:
        T = np.eye(4)
        while link in self.joints:
            name, kind, parent, T_origin, axis, _ = self.joints[link]
            M = np.eye(4)
            if kind == "revolute":
                M[:3, :3] = _axis_rotation(axis, q[name])
            elif kind == "prismatic":
                M[:3, 3] = axis / np.linalg.norm(axis) * q[name]
            T = T_origin @ M @ T
            link = parent
        return T


def _flange_link(chain: _Chain, frame: str) -> str:
    if frame in chain.joints:
        return frame
    # a fixed joint's name: its child link
    for child, (name, *_rest) in chain.joints.items():
        if name == frame:
            return child
    raise KeyError(frame)


# --- registry and loading ---


def test_registry_names_every_robot() -> None:
    assert robot_names() == NAMES


@pytest.mark.parametrize("name", NAMES)
def test_robot_loads_with_its_dof_limits_and_geometry(robots: dict[str, Robot], name: str) -> None:
    robot = robots[name]
    assert robot.nq == DOF[name] == robot.model.nq == robot.model.nv
    assert len(robot.joint_names) == len(robot.joint_kinds) == robot.nq
    assert robot.lower.shape == robot.upper.shape == robot.velocity.shape == (robot.nq,)
    assert np.all(np.isfinite(robot.lower)) and np.all(robot.lower < robot.upper)
    assert np.all(robot.velocity > 0)
    assert robot.within_limits(robot.home)
    assert robot.collision_model.ngeoms > 0 and robot.visual_model.ngeoms > 0
    assert robot.srdf is not None and robot.srdf.is_file()
    for flange in robot.flanges:
        robot.frame_id(flange)  # exists
    chain = _Chain(robot_spec(name).urdf)
    limits = chain.limits()
    for i, joint in enumerate(robot.joint_names):
        lower, upper, velocity = limits[joint]
        assert robot.lower[i] == pytest.approx(lower)
        assert robot.upper[i] == pytest.approx(upper)
        assert robot.velocity[i] == pytest.approx(velocity)


@pytest.mark.parametrize("name", NAMES)
def test_listing_without_meshes_agrees_with_the_loaded_robot(
    robots: dict[str, Robot], name: str
) -> None:
    info, robot = describe_robot(name), robots[name]
    assert info.dof == robot.nq and info.joint_names == robot.joint_names
    assert info.joint_kinds == robot.joint_kinds and info.frames == robot.frame_names()
    for a, b in (
        (info.lower, robot.lower),
        (info.upper, robot.upper),
        (info.velocity, robot.velocity),
    ):
        np.testing.assert_array_equal(a, b)


def test_ur5_joints_are_revolute_with_limits(robots: dict[str, Robot]) -> None:
    robot = robots["ur5"]
    assert robot.joint_kinds == ("revolute",) * 6
    assert [j.shortname() for j in list(robot.model.joints)[1:]] == [
        "JointModelRZ",
        "JointModelRY",
        "JointModelRY",
        "JointModelRY",
        "JointModelRZ",
        "JointModelRY",
    ]


def test_panda_fingers_are_locked_but_keep_their_geometry(robots: dict[str, Robot]) -> None:
    robot = robots["panda"]
    assert robot.joint_names == tuple(f"panda_joint{i}" for i in range(1, 8))
    names = [g.name for g in robot.collision_model.geometryObjects]
    assert any("leftfinger" in n for n in names) and any("hand" in n for n in names)


def test_iiwa14_matches_the_data_sheet(robots: dict[str, Robot]) -> None:
    robot = robots["iiwa14"]
    deg = np.radians
    np.testing.assert_allclose(robot.upper, deg([170, 120, 170, 120, 170, 120, 175]))
    np.testing.assert_allclose(robot.lower, -robot.upper)
    np.testing.assert_allclose(robot.velocity, deg([85, 85, 100, 75, 130, 135, 135]))
    # stretched upright: the flange is 0.36 + 0.42 + 0.4 + 0.126 m above the base
    T = robot.fk(np.zeros(7))
    np.testing.assert_allclose(T[:3, 3], [0, 0, 1.306], atol=1e-12)
    # joints 2, 4 and 6 sit at 0.36, 0.78 and 1.18 m
    for joint, z in (("iiwa_joint_2", 0.36), ("iiwa_joint_4", 0.78), ("iiwa_joint_6", 1.18)):
        assert robot.fk(np.zeros(7), joint)[2, 3] == pytest.approx(z)


def test_gantry_axes_move_the_flange_along_x_y_and_down(robots: dict[str, Robot]) -> None:
    robot = robots["gantry"]
    assert robot.joint_kinds == ("prismatic",) * 3 + ("revolute",) * 3
    np.testing.assert_allclose(robot.lower[:3], [-1.5, -1.0, 0.0])
    np.testing.assert_allclose(robot.upper[:3], [1.5, 1.0, 1.0])
    q = np.zeros(6)
    p0 = robot.fk(q)[:3, 3]
    p1 = robot.fk(q + [1.2, -0.7, 0.4, 0, 0, 0])[:3, 3]
    np.testing.assert_allclose(p1 - p0, [1.2, -0.7, -0.4], atol=1e-12)
    np.testing.assert_allclose(robot.fk(q)[:3, 2], [0, 0, -1], atol=1e-12)  # flange z points down


@pytest.mark.parametrize("name", NAMES)
def test_fk_matches_the_urdf_joint_product(robots: dict[str, Robot], name: str) -> None:
    robot = robots[name]
    chain = _Chain(robot_spec(name).urdf)
    rng = np.random.default_rng(1)
    for q in robot.random_configuration(rng, 5):
        values = dict(zip(robot.joint_names, q, strict=True))
        for flange in robot.flanges:
            expected = chain.fk(_flange_link(chain, flange), values)
            np.testing.assert_allclose(robot.fk(q, flange), expected, atol=1e-12)
    # by index and by default
    q = robot.home
    np.testing.assert_array_equal(robot.fk(q), robot.fk(q, robot.frame_id(robot.flanges[0])))


def _fd_jacobian(robot: Robot, q: np.ndarray, frame: str, h: float = 1e-6) -> np.ndarray:
    J = np.zeros((6, robot.nq))
    for i in range(robot.nq):
        dq = np.zeros(robot.nq)
        dq[i] = h
        Tp, Tm = robot.fk(q + dq, frame), robot.fk(q - dq, frame)
        J[:3, i] = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
        # world angular velocity: R' R^T = [w]; log of the relative rotation over 2h
        J[3:, i] = matrix_to_rotvec(Tp[:3, :3] @ Tm[:3, :3].T) / (2 * h)
    return J


@pytest.mark.parametrize("name", NAMES)
def test_jacobian_matches_finite_differences(robots: dict[str, Robot], name: str) -> None:
    robot = robots[name]
    rng = np.random.default_rng(2)
    for q in robot.random_configuration(rng, 3):
        for flange in robot.flanges:
            J = robot.jacobian(q, flange)
            assert J.shape == (6, robot.nq)
            np.testing.assert_allclose(J, _fd_jacobian(robot, q, flange), atol=1e-7)


def test_random_configurations_are_within_limits_and_seeded(robots: dict[str, Robot]) -> None:
    for robot in robots.values():
        Q = robot.random_configuration(np.random.default_rng(3), 500)
        assert Q.shape == (500, robot.nq)
        assert np.all(Q >= robot.lower) and np.all(Q <= robot.upper)
        assert all(robot.within_limits(q) for q in Q[:20])
        one = robot.random_configuration(np.random.default_rng(3))
        np.testing.assert_array_equal(one, Q[0])
        outside = robot.home.copy()
        outside[0] = robot.upper[0] + 1e-3
        assert not robot.within_limits(outside)
        assert robot.within_limits(outside, tol=2e-3)


@pytest.mark.parametrize("name", ["ur5", "dual_ur5", "gantry"])
def test_base_transform_is_applied_to_frames_jacobians_and_geometry(name: str) -> None:
    import pinocchio as pin

    rng = np.random.default_rng(4)
    T = np.eye(4)
    T[:3, :3] = random_rotations(1, rng)[0]
    T[:3, 3] = [0.5, -1.0, 0.3]
    plain, moved = load_robot(name), load_robot(name, T)
    np.testing.assert_array_equal(moved.T_world_base, T)
    q = plain.random_configuration(rng)
    for frame in (*plain.flanges, plain.model.frames[1].name):
        np.testing.assert_allclose(moved.fk(q, frame), T @ plain.fk(q, frame), atol=1e-12)
    R6 = np.kron(np.eye(2), T[:3, :3])
    np.testing.assert_allclose(moved.jacobian(q), R6 @ plain.jacobian(q), atol=1e-12)
    g0, g1 = pin.GeometryData(plain.collision_model), pin.GeometryData(moved.collision_model)
    pin.updateGeometryPlacements(plain.model, plain.data, plain.collision_model, g0, q)
    pin.updateGeometryPlacements(moved.model, moved.data, moved.collision_model, g1, q)
    for a, b in zip(g0.oMg, g1.oMg, strict=True):
        np.testing.assert_allclose(b.homogeneous, T @ a.homogeneous, atol=1e-12)


def test_loaded_robots_are_independent() -> None:
    a, b = load_robot("iiwa14"), load_robot("iiwa14", np.diag([1.0, 1, 1, 1]))
    assert a.model is not b.model and a.data is not b.data
    q = a.home
    T = a.fk(q)
    b.model.jointPlacements[1].translation = np.array([0.0, 0.0, 5.0])
    np.testing.assert_array_equal(load_robot("iiwa14").fk(q), T)
    with pytest.raises(ValueError):
        a.home[0] = 1.0  # read-only


def test_unknown_names_and_bad_input_list_what_is_valid(robots: dict[str, Robot]) -> None:
    with pytest.raises(UnknownRobot) as err:
        load_robot("nosuch")
    assert err.value.available == NAMES and "ur5" in str(err.value)
    robot = robots["ur5"]
    with pytest.raises(UnknownFrame) as err:
        robot.fk(robot.home, "tool9")
    assert "tool0" in err.value.available and "tool0" in str(err.value)
    with pytest.raises(UnknownFrame):
        robot.jacobian(robot.home, 10_000)
    with pytest.raises(InputError, match="6 joint values"):
        robot.fk(np.zeros(5))
    with pytest.raises(InputError, match="rigid"):
        load_robot("ur5", np.diag([2.0, 1, 1, 1]))


@pytest.mark.parametrize("name", NAMES)
def test_home_is_free_of_self_collision(robots: dict[str, Robot], name: str) -> None:
    import pinocchio as pin

    robot = robots[name]
    geometry = robot.collision_model.copy()
    geometry.addAllCollisionPairs()
    pin.removeCollisionPairs(robot.model, geometry, str(robot.srdf))
    data = pin.GeometryData(geometry)
    assert not pin.computeCollisions(robot.model, robot.data, geometry, data, robot.home, False)


def test_dual_ur5_files_are_what_the_generator_writes() -> None:
    ur = example_robot_data_dir() / "example-robot-data" / "robots" / "ur_description"
    urdf = (ROBOTS_DIR / "dual_ur5" / "dual_ur5.urdf").read_text()
    srdf = (ROBOTS_DIR / "dual_ur5" / "dual_ur5.srdf").read_text()
    assert urdf == gen.dual_ur5_urdf(ur / "urdf" / "ur5_robot.urdf")
    assert srdf == gen.dual_ur5_srdf(ur / "srdf" / "ur5.srdf")


def test_meshes_resolve_inside_example_robot_data(robots: dict[str, Robot]) -> None:
    share = example_robot_data_dir()
    for name in ("ur5", "panda", "dual_ur5"):
        geometry = [*robots[name].collision_model.geometryObjects]
        geometry += [*robots[name].visual_model.geometryObjects]
        files = {g.meshPath for g in geometry if g.meshPath.endswith((".stl", ".dae"))}
        assert files and all(Path(f).is_file() and Path(f).is_relative_to(share) for f in files)


# --- the command line ---


def test_cli_lists_robots() -> None:
    result = CliRunner().invoke(main, ["robots"])
    assert result.exit_code == 0, result.output
    for name in NAMES:
        assert name in result.output
    assert "left_tool0" in result.output


def test_cli_shows_one_robot_as_json() -> None:
    result = CliRunner().invoke(main, ["robots", "ur5", "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert data["name"] == "ur5" and data["dof"] == 6 and data["flanges"] == ["tool0"]
    joints = data["joints"]
    assert [j["name"] for j in joints] == list(load_robot("ur5").joint_names)
    assert joints[2]["lower"] == pytest.approx(-math.pi) and joints[2]["type"] == "revolute"
    assert "tool0" in data["frames"]


def test_cli_lists_every_robot_as_json() -> None:
    result = CliRunner().invoke(main, ["robots", "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert [r["name"] for r in data["robots"]] == list(NAMES)
    assert {r["name"]: r["dof"] for r in data["robots"]} == DOF


def test_cli_shows_one_robot() -> None:
    result = CliRunner().invoke(main, ["robots", "gantry"])
    assert result.exit_code == 0, result.output
    assert "gantry_x" in result.output and "prismatic" in result.output
    assert "gantry_flange" in result.output


def test_cli_unknown_robot_exits_2_with_the_names() -> None:
    result = CliRunner().invoke(main, ["robots", "nosuch"])
    assert result.exit_code == 2
    assert "nosuch" in result.output and "iiwa14" in result.output
