"""Exact solver speed: per-solve time on the bundled tasks, batched projection throughput.

Run with ``make bench`` (``pytest benchmarks --benchmark-only``). Targets of
issue 2 on the 2-core reference machine: median <= 0.1 ms per solve for 1-3
constraints (thesis C++: 0.05-0.06 ms), >= 1e6 points or rotations per second
for batched projection. Figures go in the closing notes, not in assertions.
"""

from __future__ import annotations

import numpy as np
import pytest

from cstr.schemas.loader import load_task
from cstr.solver.bench.scenarios import TABLE_4_5_FILES, TASKS_DIR, random_starts
from cstr.solver.exact import object_manifold, solve
from cstr.solver.geometry.rotations import make_pose, normalize, random_rotations
from cstr.solver.manifolds.rotation import (
    SO3,
    FixedRotation,
    OneAngle,
    OneAngleMinMax,
    OneParallel,
    OneParallelArc,
)
from cstr.solver.manifolds.translation import (
    R3,
    Circle,
    Cylinder,
    Line,
    Plane,
    Point,
    PointSet,
    Sphere,
    Union,
)
from cstr.solver.problem import build_problem

TASKS = TASKS_DIR
N = 100_000


@pytest.mark.parametrize("name", sorted(p.name for p in TASKS.glob("*.json")))
def test_exact_solve(benchmark, name: str) -> None:
    loaded = load_task(TASKS / name)
    problem = build_problem(loaded.task, loaded.path)
    benchmark.group = "exact solve (per task)"
    sol = benchmark(lambda: solve(problem, reuse=False))
    assert sol.status == "solved"


@pytest.mark.parametrize("scenario", list(TABLE_4_5_FILES))
def test_table_4_5_exact(benchmark, scenario: str) -> None:
    """Median per exact solve from random initial poses (thesis: 0.05-0.17 ms in C++)."""
    problems = random_starts(TASKS / TABLE_4_5_FILES[scenario], 100)
    benchmark.group = "Table 4.5 exact: 100 solves from random initial poses (divide by 100)"
    benchmark(lambda: [solve(p, reuse=False) for p in problems])


@pytest.mark.parametrize("scenario", list(TABLE_4_5_FILES))
def test_table_4_5_exact_reused(benchmark, scenario: str) -> None:
    """As above, re-using the combined constraints between solves (``solve(reuse=True)``)."""
    problems = random_starts(TASKS / TABLE_4_5_FILES[scenario], 100)
    benchmark.group = "Table 4.5 exact, combined constraints reused: 100 solves (divide by 100)"
    benchmark(lambda: [solve(p) for p in problems])


def _translation():
    rng = np.random.default_rng(0)
    p, a = rng.normal(size=3), normalize(rng.normal(size=3))
    return {
        "R3": R3(),
        "Point": Point(p),
        "Line": Line(p, a),
        "Plane": Plane(p, a),
        "Circle": Circle(p, a, 0.3),
        "Sphere": Sphere(p, 0.3),
        "Cylinder": Cylinder(p, a, 0.3),
        "Cylinder(h)": Cylinder(p, a, 0.3, h=0.5),
        "PointSet": PointSet(rng.normal(size=(4, 3))),
        "Union": Union([Point(p), Line(p + 1.0, a)]),
    }


def _rotation():
    rng = np.random.default_rng(1)
    w, b = normalize(rng.normal(size=(2, 3)))
    return {
        "SO3": SO3(),
        "OneParallel": OneParallel(w, b),
        "OneAngle": OneAngle(w, b, 0.7),
        "OneAngleMinMax": OneAngleMinMax(w, b, 0.5, 0.9),
        "TwoParallel": FixedRotation(random_rotations(1, rng)[0]),
        "OneParallelArc": OneParallelArc(OneParallel(w, b), [(-2.0, -1.0), (0.5, 1.5)]),
    }


@pytest.mark.parametrize("name", list(_translation()))
def test_project_points(benchmark, name: str) -> None:
    m = _translation()[name]
    u = np.random.default_rng(2).normal(size=(N, 3))
    benchmark.group = f"project {N} points"
    benchmark.extra_info["per_second"] = "see ops: N / mean"
    benchmark(m.project, u)


@pytest.mark.parametrize("name", list(_rotation()))
def test_project_rotations(benchmark, name: str) -> None:
    m = _rotation()[name]
    R = random_rotations(N, np.random.default_rng(3))
    benchmark.group = f"project {N} rotations"
    benchmark(m.project, R)


def test_project_poses_assembly(benchmark) -> None:
    loaded = load_task(TASKS / "assembly.json")
    problem = build_problem(loaded.task, loaded.path)
    T0 = problem.objects[1].T_world_object
    m = object_manifold(1, list(problem.constraints), {0: np.eye(4)}, T0).manifold
    rng = np.random.default_rng(4)
    T = make_pose(random_rotations(N, rng), rng.normal(size=(N, 3)))
    benchmark.group = f"project {N} poses"
    benchmark(m.project, T)


def _bounded():
    from cstr.solver.geometry.rotations import perpendicular_basis
    from cstr.solver.manifolds.bounded import (
        Annulus,
        CylinderIntersection,
        Ellipse,
        Polytope,
        Shell,
        ThickCylinder,
    )

    rng = np.random.default_rng(5)
    p, a = rng.normal(size=3), normalize(rng.normal(size=3))
    Nn = normalize(random_rotations(1, rng)[0] + 0.4 * rng.normal(size=(3, 3)))
    lo = rng.uniform(-0.5, 0, 3)
    hi = lo + rng.uniform(0.1, 0.8, 3)
    e1, e2 = perpendicular_basis(a)
    none = np.zeros((0, 3))
    return {
        "Slab": Polytope(none, p, Nn[:1], lo[:1], hi[:1]),
        "InfiniteParallelepiped": Polytope(none, p, Nn[:2], lo[:2], hi[:2]),
        "Parallelepiped": Polytope(none, p, Nn, lo, hi),
        "Box": Polytope(none, p, np.eye(3), lo, hi),
        "HalfSpace": Polytope(none, p, Nn[:1], [-np.inf], hi[:1]),
        "LineSegment": Polytope(np.stack([e1, e2]), p, Nn[:1], lo[:1], hi[:1]),
        "Strip": Polytope(a[None], p, normalize(np.cross(a, Nn[0]))[None], lo[:1], hi[:1]),
        "Parallelogram": Polytope(a[None], p, Nn[:2], lo[:2], hi[:2]),
        "ThickCylinder": ThickCylinder(p, a, 0.2, 0.5, -0.3, 0.3),
        "CylinderIntersection": CylinderIntersection(
            a, np.stack([p, p + 0.1 * e1, p + 0.1 * e2]), [0.1, 0.1, 0.0], [0.4, 0.5, 0.45]
        ),
        "Ellipse": Ellipse(p, a, Nn[0], 0.5, 0.3),
        "Shell": Shell(p, 0.2, 0.5),
        "Annulus": Annulus(p, a, 0.2, 0.5),
    }


@pytest.mark.parametrize("name", list(_bounded()))
def test_project_points_bounded(benchmark, name: str) -> None:
    m = _bounded()[name]
    u = np.random.default_rng(6).normal(size=(N, 3))
    benchmark.group = f"project {N} points (bounded)"
    benchmark(m.project, u)


def _angle_sets():
    from cstr.solver.manifolds.angles import AngleSet

    rng = np.random.default_rng(7)
    w, b = normalize(rng.normal(size=(3, 3))), normalize(rng.normal(size=(3, 3)))
    R = random_rotations(1, rng)[0]
    t = [float(np.arccos(np.clip(w[i] @ R @ b[i], -1, 1))) for i in range(3)]
    return {
        "TwoAngle": AngleSet([(w[i], b[i], t[i], t[i]) for i in range(2)]),
        "TwoAngleMinMax": AngleSet([(w[i], b[i], t[i] - 0.2, t[i] + 0.2) for i in range(2)]),
        "ThreeAngle": AngleSet([(w[i], b[i], t[i], t[i]) for i in range(3)]),
        "ThreeAngleMinMax": AngleSet([(w[i], b[i], t[i] - 0.2, t[i] + 0.2) for i in range(3)]),
    }


@pytest.mark.parametrize("name", list(_angle_sets()))
def test_project_rotations_angle_sets(benchmark, name: str) -> None:
    """AngleSet projections (the input-independent curve tables are built before timing)."""
    m = _angle_sets()[name]
    m.project(random_rotations(1000, np.random.default_rng(8)))  # builds the cached tables
    R = random_rotations(N, np.random.default_rng(9))
    benchmark.group = f"project {N} rotations (AngleSet)"
    benchmark(m.project, R)


def test_project_poses_mixed_cup_grasp(benchmark) -> None:
    """The mixed cup grasp manifold (Table 4.5 D): 100 poses (rate = 100 / time)."""
    loaded = load_task(TASKS / "cup_grasp.json")
    problem = build_problem(loaded.task, loaded.path)
    T0 = problem.objects[1].T_world_object
    m = object_manifold(1, list(problem.constraints), {0: problem.objects[0].T_world_object}, T0)
    rng = np.random.default_rng(10)
    T = make_pose(random_rotations(100, rng), rng.normal(size=(100, 3)) * 0.2)
    benchmark.group = "project 100 poses (mixed)"
    benchmark(m.manifold.project, T)
