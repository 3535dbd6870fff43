"""Collision distance speed: full-robot queries on convex hulls (issue 5, thesis eq. 2.3).

Run with ``.venv/bin/pytest benchmarks/test_bench_collision.py --benchmark-only``.
Target of issue 5 on the 2-core reference machine: <= 0.1 ms per full-robot
query (forward kinematics, geometry placements and every pair, with witness
points and normals). Each call below uses the next of 64 random configurations.
Figures go in the closing notes, not in assertions.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from cstr.solver.robot.collision import RobotCollision
from cstr.solver.robot.model import load_robot
from cstr.solver.robot.shapes import Obstacle

ROBOTS = ["ur5", "panda"]


def _checker(name: str, self_collision: bool) -> tuple[RobotCollision, itertools.cycle]:
    robot = load_robot(name)
    T = np.eye(4)
    T[:3, 3] = (0.5, 0.1, 0.3)
    box = Obstacle("box", "box", (0.3, 0.4, 0.2), T)
    checker = RobotCollision(
        robot.model, robot.collision_model, [box], srdf=robot.srdf, self_collision=self_collision
    )
    rng = np.random.default_rng(0)
    qs = [rng.uniform(robot.lower, robot.upper) for _ in range(64)]
    return checker, itertools.cycle(qs)


@pytest.mark.parametrize("cutoff", [None, 0.2], ids=["exact", "cutoff=0.2"])
@pytest.mark.parametrize("self_collision", [False, True], ids=["box", "box+self"])
@pytest.mark.parametrize("name", ROBOTS)
def test_distances(benchmark, name: str, self_collision: bool, cutoff: float | None) -> None:
    """Full query with exact witness points, every pair or those within 0.2 m (bounding spheres).

    ``distances(q)`` and ``distances(q, cutoff=0.2)``.
    """
    checker, qs = _checker(name, self_collision)
    where = "" if cutoff is None else f", cutoff={cutoff:g}"
    benchmark.group = f"full-robot distances(q{where})"
    benchmark.extra_info["pairs"] = len(checker.pairs)
    benchmark(lambda: checker.distances(next(qs), cutoff=cutoff))


@pytest.mark.parametrize("self_collision", [False, True], ids=["box", "box+self"])
@pytest.mark.parametrize("name", ROBOTS)
def test_min_distance(benchmark, name: str, self_collision: bool) -> None:
    """Smallest distance only (no witness points read back)."""
    checker, qs = _checker(name, self_collision)
    benchmark.group = "full-robot min_distance(q)"
    benchmark(lambda: checker.min_distance(next(qs)))


@pytest.mark.parametrize("name", ROBOTS)
def test_distances_and_gradient(benchmark, name: str) -> None:
    """Distances and their (P, n) gradient, robot against the box and itself."""
    checker, qs = _checker(name, True)
    benchmark.group = "full-robot distances(q) + gradient"

    def run():
        q = next(qs)
        return checker.gradient(q, checker.distances(q))

    benchmark(run)


@pytest.mark.parametrize("cutoff", [None, 0.2], ids=["exact", "cutoff=0.2"])
def test_cluttered_scene(benchmark, cutoff: float | None) -> None:
    """UR5 among 20 boxes and spheres scattered in a 3 m cube (160 pairs): where the cutoff pays."""
    robot = load_robot("ur5")
    rng = np.random.default_rng(1)
    obstacles = []
    for k in range(20):
        T = np.eye(4)
        T[:3, 3] = rng.uniform(-1.5, 1.5, 3)
        if k % 2:
            obstacles.append(Obstacle(f"box{k}", "box", tuple(rng.uniform(0.05, 0.3, 3)), T))
        else:
            obstacles.append(Obstacle(f"ball{k}", "sphere", (rng.uniform(0.05, 0.2),), T))
    checker = RobotCollision(robot.model, robot.collision_model, obstacles)
    qs = itertools.cycle([rng.uniform(robot.lower, robot.upper) for _ in range(64)])
    benchmark.group = "UR5 in a cluttered scene (20 obstacles)"
    benchmark.extra_info["pairs"] = len(checker.pairs)
    benchmark(lambda: checker.distances(next(qs), cutoff=cutoff))
