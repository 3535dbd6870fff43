"""The real-time constraint controller (``cstr control``), timelines and moving obstacles.

Runs are checked against independent computations: distances by a fresh
collision query of the recorded configurations, the task constraints by
forward kinematics of a freshly loaded robot, joint speeds against the
model's limits, obstacle poses against the timeline written in the test.
No timing is asserted: each NLopt run gets a generous time limit so the
results do not depend on the machine's load.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner
from test_scenarios import _fresh_collisions, _residuals  # fresh FK and distance queries

from cstr.cli.main import main
from cstr.schemas.loader import load_task, validate_task
from cstr.solver.robot.collision import RobotCollision
from cstr.solver.robot.controller import build_controller, run_controller
from cstr.solver.robot.model import load_robot
from cstr.solver.robot.shapes import Obstacle
from cstr.solver.robot.timeline import PoseTimeline
from cstr.solver.robot.tool import load_tool

CONTROL_TASKS = Path(__file__).resolve().parent.parent / "tasks" / "control"
MOVING = CONTROL_TASKS / "ur5_moving_obstacle.json"
MAX_TIME = 0.1  # s per NLopt run: far above the solve times, so load does not change results
DIST_TOL = 1e-5  # m: distances below d_min by at most the solver's constraint tolerance
TCP_TOL = 1e-5  # m


def _rz(angle: float, t: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = t
    return T


# --- timelines and moving obstacles ---------------------------------------------------------


def test_timeline_is_linear_in_translation_and_slerp_in_rotation() -> None:
    from scipy.spatial.transform import Rotation, Slerp

    rng = np.random.default_rng(3)
    R = Rotation.random(3, random_state=rng)
    times = np.array([0.5, 1.0, 2.5])
    poses = np.stack([np.eye(4)] * 3)
    poses[:, :3, :3] = R.as_matrix()
    poses[:, :3, 3] = rng.normal(size=(3, 3))
    tl = PoseTimeline(times, poses)
    ts = rng.uniform(0.5, 2.5, size=20)
    reference = Slerp(times, R)(ts).as_matrix()
    for t, R_ref in zip(ts, reference, strict=True):
        T = tl.pose(float(t))
        k = int(np.searchsorted(times, t, side="right")) - 1
        k = min(k, 1)
        s = (t - times[k]) / (times[k + 1] - times[k])
        np.testing.assert_allclose(T[:3, 3], (1 - s) * poses[k, :3, 3] + s * poses[k + 1, :3, 3])
        np.testing.assert_allclose(T[:3, :3], R_ref, atol=1e-9)
    np.testing.assert_allclose(tl.pose(0.0), poses[0])  # before the first key: the first pose
    np.testing.assert_allclose(tl.pose(9.0), poses[-1])  # after the last: the last
    np.testing.assert_allclose(tl.poses_at(times), poses, atol=1e-12)


def test_moved_obstacle_gives_the_distances_of_a_fresh_query() -> None:
    robot = load_robot("ur5")
    rng = np.random.default_rng(5)
    T0, T1 = _rz(0.3, (0.5, 0.0, 0.4)), _rz(-1.0, (0.3, 0.3, 0.5))
    moved = RobotCollision(
        robot.model, robot.collision_model, [Obstacle("box", "box", (0.1, 0.2, 0.3), T0)]
    )
    assert moved.move_obstacle("box", T1)
    assert not moved.move_obstacle("nothing", T1)
    fresh = RobotCollision(
        robot.model, robot.collision_model, [Obstacle("box", "box", (0.1, 0.2, 0.3), T1)]
    )
    for q in robot.random_configuration(rng, 5):
        np.testing.assert_allclose(
            moved.distances(q).distance, fresh.distances(q).distance, atol=1e-9
        )
        a, b = moved.distances(q, cutoff=0.2), fresh.distances(q, cutoff=0.2)
        np.testing.assert_array_equal(a.exact, b.exact)
        np.testing.assert_allclose(a.distance[a.exact], b.distance[b.exact], atol=1e-9)


# --- a run on the UR5 with a ball crossing the forearm --------------------------------------


@pytest.fixture(scope="module")
def ur5_run() -> Any:
    loaded = load_task(MOVING)
    return loaded, run_controller(loaded, max_time=MAX_TIME)


def _ball_pose(t: float) -> np.ndarray:
    """The timeline of tasks/control/ur5_moving_obstacle.json, written out."""
    T = np.eye(4)
    T[:3, 3] = [0.46, -0.6 + 1.2 * min(max(t / 2.0, 0.0), 1.0), 0.42]
    return T


def test_run_keeps_clear_of_the_moving_ball(ur5_run: Any) -> None:
    loaded, run = ur5_run
    d_min = loaded.task.environment[0].min
    robot = load_robot("ur5")
    assert len(run.times) == 201 and run.times[-1] == pytest.approx(2.0)
    for k, t in enumerate(run.times):
        np.testing.assert_allclose(run.obstacle_poses[k, 0], _ball_pose(float(t)), atol=1e-12)
    check = RobotCollision(
        robot.model, robot.collision_model, [Obstacle("ball", "sphere", (0.05,), _ball_pose(0.0))]
    )
    # the ball would hit the arm if it stood still at its start
    still = []
    for t in run.times:
        check.move_obstacle("ball", _ball_pose(float(t)))
        still.append(check.min_distance(run.initial))
    assert min(still) < 0.0
    # every link keeps d_min from the ball at every tick
    links = []
    for k, t in enumerate(run.times):
        check.move_obstacle("ball", _ball_pose(float(t)))
        links.append(check.min_distance(run.configurations[k]))
    assert min(links) >= d_min - DIST_TOL
    for k in range(0, len(run.times), 50):  # and a query built from scratch agrees
        ball = [Obstacle("ball", "sphere", (0.05,), _ball_pose(float(run.times[k])))]
        fresh = RobotCollision(robot.model, robot.collision_model, ball)
        assert fresh.min_distance(run.configurations[k]) == pytest.approx(links[k], abs=1e-9)
    assert run.report.min_distance >= d_min - DIST_TOL
    assert run.report.min_distance <= min(links) + 1e-9  # the gripper counts too


def test_run_holds_the_task_at_every_tick(ur5_run: Any) -> None:
    _, run = ur5_run
    robot = load_robot("ur5")
    tool = load_tool("parallel_gripper")
    tcp = np.asarray(tool.features["tcp"].point)
    for q in run.configurations:
        T = robot.fk(q, "tool0") @ np.asarray(tool.T_flange_tool)
        assert abs((T[:3, :3] @ tcp + T[:3, 3])[2] - 0.1) <= TCP_TOL
        assert T[:3, 2] @ [0.0, 0.0, -1.0] >= 1.0 - 1e-9
        assert robot.within_limits(q, 1e-9)
    assert set(run.statuses) == {"solved"}
    assert run.report.violated_ticks == {1: 0}
    assert run.satisfied.all()
    # the recorded tool poses are FK poses
    np.testing.assert_allclose(
        run.tool_poses[:, 0], [robot.fk(q, "tool0") for q in run.configurations], atol=1e-9
    )


def test_run_keeps_joint_speeds_within_the_model_limits(ur5_run: Any) -> None:
    _, run = ur5_run
    v_max = load_robot("ur5").velocity
    # each tick moves from the previous configuration (the first from run.initial) in 10 ms
    speed = np.abs(np.diff(np.vstack([run.initial, run.configurations]), axis=0)) * 100.0
    assert np.all(speed <= v_max * (1 + 1e-9) + 1e-12)
    assert speed.max() / v_max.max() > 0.3  # the ball makes the arm move
    np.testing.assert_allclose(run.velocity_limits, v_max)


def test_joint_velocity_entry_scales_the_step() -> None:
    loaded = load_task(MOVING)
    data = json.loads(MOVING.read_text())
    data["environment"].append({"type": "jointVelocity", "period": 0.5, "scale": 0.25})
    scaled = loaded._replace(task=validate_task(data))
    # the box bounds hold whatever NLopt reaches: a short time limit keeps the test fast
    run = run_controller(scaled, duration=1.2, max_time=0.01)
    v_max = 0.25 * load_robot("ur5").velocity  # per control period, not the entry's 0.5 s
    np.testing.assert_allclose(run.velocity_limits, v_max)
    steps = np.abs(np.diff(np.vstack([run.initial, run.configurations]), axis=0)) * 100.0
    assert np.all(steps <= v_max * (1 + 1e-9) + 1e-12)
    assert run.report.max_velocity_share <= 1.0 + 1e-9


def test_reference_is_followed_below_the_task() -> None:
    loaded = load_task(CONTROL_TASKS / "ur5_reference_moving_obstacle.json")
    run = run_controller(loaded, duration=0.5, max_time=MAX_TIME)
    assert run.reference_error is not None and run.reference_poses is not None
    # the ball is far in the first half second: the tool follows the line closely
    assert run.reference_error[:, 0].max() < 5e-3
    moved = run.tool_poses[-1, 0, :3, 3] - run.tool_poses[0, 0, :3, 3]
    assert moved[1] == pytest.approx(0.05, abs=5e-3)  # 0.2 m in 2 s along y
    assert run.satisfied.all()


# --- the command ---------------------------------------------------------------------------


def test_cli_writes_mcap_and_json_with_one_message_per_tick(tmp_path: Path) -> None:
    from mcap.reader import make_reader

    out_json, out_mcap = tmp_path / "run.json", tmp_path / "run.mcap"
    result = CliRunner().invoke(
        main,
        [
            "control",
            str(MOVING),
            "--duration",
            "0.2",
            "--max-time",
            str(MAX_TIME),
            "-o",
            str(out_json),
            "-o",
            str(out_mcap),
        ],
    )
    assert result.exit_code == 0, result.output
    assert "deadline misses" in result.output and "minimum distance" in result.output
    data = json.loads(out_json.read_text())
    assert len(data["ticks"]) == 21 == data["report"]["ticks"]
    assert data["joints"][0] == "arm/shoulder_pan_joint"
    with out_mcap.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        channels = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        counts = {
            summary.channels[i].topic: n
            for i, n in summary.statistics.channel_message_counts.items()
        }
        messages = {}
        frames_posed: set[str] = set()
        tf = []
        for _, channel, message in reader.iter_messages():
            body = json.loads(message.data)
            messages.setdefault(channel.topic, []).append(body)
            if channel.topic == "/tf":
                tf.append(body)
                frames_posed |= {t["child_frame_id"] for t in body["transforms"]}
    assert channels == {
        "/tf": "foxglove.FrameTransforms",
        "/cstr/robot": "foxglove.SceneUpdate",
        "/cstr/obstacles": "foxglove.SceneUpdate",
        "/cstr/control": "cstr.ControlTick",
        "/cstr/nullspace": "foxglove.SceneUpdate",
        "/cstr/status": "foxglove.SceneUpdate",
    }
    assert counts["/tf"] == 21 == counts["/cstr/control"]
    entities = messages["/cstr/robot"][0]["entities"]
    meshes = [m for e in entities for m in e["models"]]
    assert len(meshes) == 7  # the UR5's seven visual meshes, embedded
    assert all(m["media_type"] == "model/vnd.collada+xml" and m["data"] for m in meshes)
    frames = {e["frame_id"] for e in entities}
    frames |= {e["frame_id"] for e in messages["/cstr/obstacles"][0]["entities"]}
    assert frames <= frames_posed and "obstacle/ball" in frames
    # the tool frame's transform at each tick is the recorded tool pose
    for k, body in enumerate(tf):
        T = next(t for t in body["transforms"] if t["child_frame_id"] == "arm/tool1")
        p = data["ticks"][k]["tools"]["arm/tool1"]
        assert [T["translation"][a] for a in "xyz"] == pytest.approx(
            [r[3] for r in p[:3]], abs=1e-9
        )
    ticks = messages["/cstr/control"]
    assert [m["tick"] for m in ticks] == list(range(21))
    assert ticks[3]["min_distance"] == pytest.approx(data["ticks"][3]["min_distance"])


def _bad(tmp_path: Path, edit: Any) -> Any:
    data = json.loads(MOVING.read_text())
    edit(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    return CliRunner().invoke(main, ["control", str(path), "--duration", "0.01"])


def _swap_times(d: dict) -> None:
    d["obstacles"][0]["timeline"][1]["t"] = 0.0


@pytest.mark.parametrize(
    ("edit", "where"),
    [
        (lambda d: d["control"].update(rate=-5), "control.rate"),
        (lambda d: d["control"].update(solver="exact"), "control.solver"),
        (lambda d: d["control"].update(speed=1), "control.speed"),
        (_swap_times, "obstacles[0].timeline[1].t"),
        (
            lambda d: d["obstacles"][0]["timeline"][0].pop("transformation"),
            "obstacles[0].timeline[0].transformation",
        ),
        (
            lambda d: d["control"].update(
                reference={
                    "robot": "other",
                    "waypoints": [{"t": 0, "transformation": np.eye(4).tolist()}],
                }
            ),
            "control.reference.robot",
        ),
        (
            lambda d: d["control"].update(
                reference={
                    "frame": "elbow",
                    "waypoints": [{"t": 0, "transformation": np.eye(4).tolist()}],
                }
            ),
            "control.reference.frame",
        ),
        (lambda d: d["control"].update(reference={"waypoints": []}), "control.reference.waypoints"),
    ],
)
def test_bad_control_input_exits_2_naming_the_path(tmp_path: Path, edit: Any, where: str) -> None:
    result = _bad(tmp_path, edit)
    assert result.exit_code == 2, result.output
    assert where in result.output


def test_every_control_task_is_listed_and_prepares() -> None:
    listed = set(
        re.findall(r"^\|\s*`([\w.]+\.json)`", (CONTROL_TASKS / "README.md").read_text(), re.M)
    )
    files = {p.name for p in CONTROL_TASKS.glob("*.json")}
    assert listed == files
    for name in sorted(files):
        loaded = load_task(CONTROL_TASKS / name)
        ctl = build_controller(loaded)
        assert ctl.rate == 100.0 and ctl.duration > 0
        assert ctl.obstacles  # every example has a moving obstacle


def test_solve_scene_draws_the_robot(tmp_path: Path) -> None:
    from mcap.reader import make_reader

    out, out_json = tmp_path / "scene.mcap", tmp_path / "result.json"
    task = CONTROL_TASKS.parent / "robots" / "ur5_plane_distance.json"
    result = CliRunner().invoke(main, ["solve", str(task), "-o", str(out), "-o", str(out_json)])
    assert result.exit_code == 0, result.output
    with out.open("rb") as f:
        bodies = {}
        for _, channel, message in make_reader(f).iter_messages():
            bodies.setdefault(channel.topic, []).append(json.loads(message.data))
    entities = bodies["/cstr/robot"][0]["entities"]
    frames = {e["frame_id"] for e in entities}
    posed = {t["child_frame_id"]: t for t in bodies["/cstr/robot_tf"][0]["transforms"]}
    assert frames <= set(posed)
    assert "arm/tool1" in posed and "start/arm/tool1" in posed
    solved = json.loads(out_json.read_text())
    gripper = next(o for o in solved["objects"] if o["name"] == "gripper")["transformation"]
    T = posed["arm/tool1"]
    assert [T["translation"][a] for a in "xyz"] == pytest.approx(
        [r[3] for r in gripper[:3]], abs=1e-6
    )


# --- every collision scenario: clearance, task and joint speeds, checked independently -----

ROBOT_TASKS = CONTROL_TASKS.parent / "robots"
COLLISION_SCENARIOS = sorted(
    [CONTROL_TASKS / p.name for p in CONTROL_TASKS.glob("*.json")]
    + list(ROBOT_TASKS.glob("table46_*collision*.json"))
)
SHORT_RATE = 20.0  # Hz: the whole timeline in few ticks; the velocity box scales with the period
GEOMETRY_TOL = 1e-6  # m or rad: the tasks' constraint-tol


def _check_run(loaded: Any, run: Any) -> list[float]:
    """Assert the task and the speeds at every tick; the least distance per entry (m)."""
    timelines = {
        o.name: PoseTimeline.from_keys(o.timeline) for o in loaded.task.obstacles if o.timeline
    }
    checks = _fresh_collisions(loaded)
    least = [np.inf] * len(checks)
    for k, t in enumerate(run.times):
        q = run.configurations[k]
        for priority, res in _residuals(loaded, q):
            if priority == 1:
                assert res <= GEOMETRY_TOL, (k, res)
        for c, (check, where, _) in enumerate(checks):
            for name, tl in timelines.items():
                check.move_obstacle(name, tl.pose(float(t)))
            least[c] = min(least[c], check.min_distance(q[where]))
        for entry in loaded.scene.robots:
            assert entry.robot.within_limits(q[entry.slice], 1e-9)
    v_max = np.concatenate([load_robot(e.model_name).velocity for e in loaded.scene.robots])
    speed = np.abs(np.diff(np.vstack([run.initial, run.configurations]), axis=0)) * run.report.rate
    assert np.all(speed <= v_max * (1 + 1e-9) + 1e-12)
    return least


@pytest.mark.parametrize("path", COLLISION_SCENARIOS, ids=lambda p: p.stem)
def test_collision_scenario_keeps_clear_and_holds_the_task(path: Path) -> None:
    loaded = load_task(path)
    run = run_controller(loaded, rate=SHORT_RATE, max_time=MAX_TIME)
    least = _check_run(loaded, run)
    for d, (_, _, d_min) in zip(least, _fresh_collisions(loaded), strict=True):
        assert d >= d_min - DIST_TOL
    assert run.report.violated_ticks[1] == 0 and set(run.statuses) == {"solved"}
    # the report's least distance is the fresh query's (over the recorded ticks)
    assert run.report.min_distance == pytest.approx(min(least), abs=1e-6)


def test_reactive_run_of_the_cylinder_grasp_reports_its_infeasible_ticks() -> None:
    """Without look-ahead the 1-DoF grasp dodges to the dead-end side and says so."""
    path = ROBOT_TASKS / "table46_cylinder_collision.json"
    loaded = load_task(path)
    run = run_controller(loaded, rate=SHORT_RATE, max_time=MAX_TIME, lookahead=False)
    ((check, where, d_min),) = _fresh_collisions(loaded)
    ball = PoseTimeline.from_keys(loaded.task.obstacles[0].timeline)
    fresh = []
    for k, t in enumerate(run.times):
        check.move_obstacle("ball", ball.pose(float(t)))
        fresh.append(check.min_distance(run.configurations[k][where]))
    fresh = np.array(fresh)
    too_close = fresh < d_min - DIST_TOL
    assert too_close.any()  # the reactive step alone cannot keep the ball away
    report = run.report
    assert report.min_distance == pytest.approx(fresh.min(), abs=1e-6)
    # every tick closer than d_min is reported violated and not solved
    violated = ~run.satisfied.all(axis=1)
    assert np.all(violated[too_close])
    assert report.violated_ticks[1] == int(violated.sum()) >= int(too_close.sum())
    assert report.worst_violation[1] >= d_min - fresh.min() - 1e-6
    assert sum(n for s, n in report.statuses.items() if s != "solved") == report.violated_ticks[1]
    # with the default (look-ahead for a 1-DoF task) the same run keeps clear
    assert any(
        "look-ahead" in note
        for note in run_controller(
            loaded, rate=SHORT_RATE, duration=0.1, max_time=MAX_TIME
        ).report.notes
    )


def test_report_counts_misses_and_solve_times_of_the_recorded_ticks() -> None:
    loaded = load_task(MOVING)
    run = run_controller(loaded, duration=0.3, max_time=MAX_TIME)
    r = run.report
    times = run.solve_times
    assert r.ticks == len(times) == 31
    assert r.deadline_misses == int(np.sum(times > 0.01))
    assert r.median_solve_time == pytest.approx(float(np.median(times)))
    assert r.worst_solve_time == pytest.approx(float(times.max()))
    assert r.median_solve_time <= r.p95_solve_time <= r.worst_solve_time
    assert r.min_distance == pytest.approx(float(run.min_distance.min()))
