"""The application scenarios of thesis Tables 4.6 and 4.7 on our robots (tasks/robots/table4*).

Each scenario file loads and solves from its own start configuration; the
solution is checked independently of the solver: tool poses by a fresh robot
model's forward kinematics, each constraint's residual by
:func:`cstr.solver.constraints.residual` on the world features, collision
distances by a fresh :class:`cstr.solver.robot.collision.RobotCollision` with
the tools' shapes attached.

The Table 4.7 scenarios are also solved from seeded random start
configurations (the thesis' 'iterative' column): every answer reported
``solved`` must hold by the same independent checks; the convergence rate is
printed, not asserted. ``python tests/test_scenarios.py --starts 200`` prints
the rates and mean solve times for more starts.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cstr.schemas.loader import load_task
from cstr.solver.api import solve_task
from cstr.solver.constraints import residual
from cstr.solver.problem import build_problem
from cstr.solver.robot.collision import RobotCollision
from cstr.solver.robot.model import load_robot
from cstr.solver.robot.shapes import Obstacle, obstacle_geometry

ROBOT_TASKS = Path(__file__).resolve().parent.parent / "tasks" / "robots"
SCENARIOS = sorted(p.name for p in ROBOT_TASKS.glob("table4[67]_*.json"))
TOL = 1e-6  # the tasks' constraint-tol (m or rad)
RANDOM_STARTS = 20


def _table47() -> list[str]:
    return [n for n in SCENARIOS if "4.7" in load_task(ROBOT_TASKS / n).task.meta["tables"]]


def _poses(loaded: Any, q: np.ndarray) -> dict[int, np.ndarray]:
    """World pose (4, 4) of every object at the scene configuration ``q``, by fresh FK."""
    scene, task = loaded.scene, loaded.task
    poses = {o.id: np.asarray(o.transformation, dtype=float) for o in task.objects}
    start = {}
    for obj, mount in scene.bound.items():
        entry = scene.robots[mount.robot]
        robot = load_robot(entry.model_name, entry.robot.T_world_base)
        poses[obj] = robot.fk(q[entry.slice], mount.flange) @ mount.T_flange_tool
        start[obj] = robot.fk(entry.start, mount.flange) @ mount.T_flange_tool
    for o in task.objects:  # grasped: its file pose relative to the holder at the start
        if o.attached_to is not None:
            T_holder_obj = np.linalg.inv(start[o.attached_to]) @ poses[o.id]
            poses[o.id] = poses[o.attached_to] @ T_holder_obj
    return poses


def _residuals(loaded: Any, q: np.ndarray) -> list[tuple[int, float]]:
    """(priority, residual in m or rad) of every geometric constraint at ``q``."""
    problem = build_problem(loaded.task, loaded.path, loaded.scene)
    poses = _poses(loaded, q)
    out = []
    for spec in problem.constraints:
        f_world = spec.fixed.transformed(poses[spec.fixed_object])
        c_world = spec.constrained.transformed(poses[spec.constrained_object])
        out.append((spec.priority, residual(spec, f_world, c_world)))
    return out


def _fresh_collisions(loaded: Any) -> list[tuple[Any, slice, float]]:
    """(fresh RobotCollision with the tools attached, joints, d_min) per collision entry."""
    task, scene = loaded.task, loaded.scene
    out = []
    for env in task.environment:
        if env.type != "collision":
            continue
        entry = scene.robots[scene.robot_index(env.robot)]
        robot = load_robot(entry.model_name, entry.robot.T_world_base)
        obstacles = []
        for o in task.obstacles:
            if env.obstacles is not None and o.name not in env.obstacles:
                continue
            dims = {"box": lambda o: tuple(o.size), "sphere": lambda o: (o.radius,)}.get(
                o.shape, lambda o: (o.radius, o.length)
            )(o)
            obstacles.append(Obstacle(o.name, o.shape, dims, np.asarray(o.transformation)))
        check = RobotCollision(robot.model, robot.collision_model, obstacles)
        for mount in entry.mounts:
            for s, (shape, dims, T_shape) in enumerate(
                mount.tool.collision_shapes if mount.tool else ()
            ):
                geometry = obstacle_geometry(Obstacle("tool", shape, tuple(dims), np.eye(4)))
                T = mount.T_flange_tool @ np.asarray(T_shape, dtype=float)
                check.attach(mount.flange, geometry, T, f"tool{mount.object_id}_{s}")
        out.append((check, entry.slice, float(env.min)))
    return out


def _least_distances(loaded: Any, q: np.ndarray) -> list[tuple[float, float]]:
    """(least distance, min) in m of every collision entry, by a fresh distance query."""
    checks = _fresh_collisions(loaded)
    return [(check.min_distance(q[where]), d_min) for check, where, d_min in checks]


def _holds(loaded: Any, q: np.ndarray) -> None:
    """Assert the priority-1 constraints and the collision entries at ``q``."""
    for priority, res in _residuals(loaded, q):
        if priority == 1:
            assert res <= TOL
    for distance, minimum in _least_distances(loaded, q):
        assert distance >= minimum - 1e-6
    for entry in loaded.scene.robots:
        assert entry.robot.within_limits(q[entry.slice], 1e-9)


def _solve(loaded: Any, start: np.ndarray | None = None):
    """Solve the loaded task, from ``start`` (scene joint vector) instead of the file's."""
    if start is None:
        return solve_task(loaded.task, loaded.path, scene=loaded.scene)
    scene = loaded.scene._replace(
        robots=tuple(
            e._replace(start=np.asarray(start[e.slice], dtype=float)) for e in loaded.scene.robots
        )
    )
    return solve_task(loaded.task, loaded.path, scene=scene)


def _q(solution) -> np.ndarray:
    return np.concatenate([r.configuration for r in solution.robots])


@pytest.mark.parametrize("name", SCENARIOS)
def test_scenario_solves_from_its_start(name: str) -> None:
    loaded = load_task(ROBOT_TASKS / name)
    meta = loaded.task.meta
    solution = _solve(loaded)
    assert solution.status == "solved", solution.message
    assert solution.dof == meta["expectedDof"]
    q = _q(solution)
    _holds(loaded, q)
    # every constraint and entry reported satisfied; lower priorities too (they are satisfiable)
    assert all(c.satisfied for c in solution.constraints)
    assert all(e.satisfied for e in solution.environment)
    # the solver's residuals agree with the independent ones
    for (_, res), report in zip(_residuals(loaded, q), solution.constraints, strict=True):
        assert report.residual == pytest.approx(res, abs=1e-6)
    reports = [e for e in solution.environment if e.type == "collision"]
    for (distance, _), report in zip(_least_distances(loaded, q), reports, strict=True):
        assert report.value == pytest.approx(distance, abs=1e-6)
    levels = {c.priority for c in loaded.task.constraints}
    levels |= {e.priority for e in loaded.task.environment}
    assert len(levels) == meta["thesis"]["priorityLevels"]


def _random_starts(name: str, n: int, seed: int = 0) -> tuple[int, list[float]]:
    """Solve ``name`` from ``n`` seeded random starts: (number solved, solve times in ms).

    Every solution reported ``solved`` is checked independently.
    """
    loaded = load_task(ROBOT_TASKS / name)
    rng = np.random.default_rng(seed)
    solved, times = 0, []
    for _ in range(n):
        start = np.concatenate([e.robot.random_configuration(rng) for e in loaded.scene.robots])
        solution = _solve(loaded, start)
        times.append(solution.timing["solve_ms"])
        if solution.status == "solved":
            solved += 1
            _holds(loaded, _q(solution))
    return solved, times


@pytest.mark.parametrize("name", _table47())
def test_table47_random_starts(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    solved, times = _random_starts(name, RANDOM_STARTS, seed=47)
    with capsys.disabled():
        print(
            f"\n{name}: iterative solver converged from {solved}/{RANDOM_STARTS} random starts, "
            f"mean {np.mean(times):.1f} ms"
        )


HYBRID_STARTS = 200


@pytest.mark.parametrize("name", _table47())
def test_table47_hybrid_from_random_starts(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    """Hybrid from 200 seeded random starts: each result holds, or its status says why not."""
    from cstr.solver.robot.configuration import build_configuration_problem
    from cstr.solver.robot.hybrid import solve as solve_hybrid

    loaded = load_task(ROBOT_TASKS / name)
    scene = loaded.scene
    problem = build_problem(loaded.task, loaded.path, scene)
    cp = build_configuration_problem(
        problem, scene, loaded.task.environment, loaded.task.obstacles, loaded.path
    )
    rng = np.random.default_rng(470)
    solved, times = 0, []
    for k in range(HYBRID_STARTS):
        start = np.concatenate([e.robot.random_configuration(rng) for e in scene.robots])
        solution = solve_hybrid(cp._replace(start=start), seed_value=k)
        times.append(solution.timing["solve_ms"])
        if solution.status == "solved":
            solved += 1
            q = _q(solution)
            for priority, res in _residuals(loaded, q):  # independent FK and residuals
                assert priority != 1 or res <= TOL
            for entry in scene.robots:
                assert entry.robot.within_limits(q[entry.slice], 1e-9)
        else:
            assert solution.message, "an unsolved result says why"
    with capsys.disabled():
        print(
            f"\n{name}: hybrid converged from {solved}/{HYBRID_STARTS} random starts, "
            f"mean {np.mean(times):.1f} ms"
        )


def test_scenarios_cover_both_tables() -> None:
    names = {n.removesuffix(".json") for n in SCENARIOS}
    assert len(names) == 13 and len(_table47()) == 6
    for name in SCENARIOS:
        meta = load_task(ROBOT_TASKS / name).task.meta
        assert meta["tables"] and meta["description"]


def _main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--starts", type=int, default=RANDOM_STARTS)
    parser.add_argument("--seed", type=int, default=47)
    args = parser.parse_args()
    print(f"{'scenario':40} {'converged':>10} {'mean ms':>9} {'median ms':>10}")
    for name in _table47():
        solved, times = _random_starts(name, args.starts, args.seed)
        print(
            f"{name:40} {100 * solved / args.starts:9.1f}% {np.mean(times):9.1f} "
            f"{np.median(times):10.1f}"
        )


if __name__ == "__main__":
    _main()
