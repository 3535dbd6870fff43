"""The exact solver (Algorithm 1) on every equality constraint type, against independent checks.

Each case draws random features, a random pose of the fixed object (never
only the identity) and a random initial pose of the moving one, solves, and
checks with formulas written here (not the solver's own residuals) that the
constraint holds; that projecting the solution again changes nothing; that
no pose of the manifold is closer to the initial pose (anchor metric); and
that the nullspace DoF is the one of thesis Tables 2.3 and 3.1.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import pytest
from hypothesis import given, settings
from random_features import random_feature, random_pose, seeds

from cstr.solver.errors import InconsistentConstraints, UnorderableObjects
from cstr.solver.exact import object_manifold, solve
from cstr.solver.geometry.features import feature
from cstr.solver.geometry.rotations import (
    make_pose,
    normalize,
    pose_distance,
    random_rotations,
    rotvec_to_matrix,
)
from cstr.solver.problem import ConstraintSpec, ObjectSpec, Problem


class W(NamedTuple):
    """A feature in the world frame, computed here independently of the solver."""

    p: np.ndarray
    a: np.ndarray | None
    r: float | None
    T: np.ndarray | None


def _world(f, T: np.ndarray) -> W:
    R, t = T[:3, :3], T[:3, 3]
    Tf = None if f.kind != "frame" else T @ f.pose
    return W(R @ f.point + t, None if f.axis is None else R @ f.axis, f.radius, Tf)


def _off_line(p: np.ndarray, line: W) -> float:
    return float(np.linalg.norm(np.cross(p - line.p, line.a)))


def _ang(a: np.ndarray, b: np.ndarray) -> float:
    a, b = normalize(a), normalize(b)
    return float(np.arctan2(np.linalg.norm(np.cross(a, b)), np.dot(a, b)))


Check = Callable[[W, W, float | None, np.ndarray | None], float]


class Case(NamedTuple):
    geometries: str
    type: str
    dof: int
    check: Check
    bound: str | None = None  # "distance" or "angle": draw a value


CASES = [
    Case("plane_plane", "coincident", 3,
         lambda f, c, v, T: max(_ang(c.a, -f.a), abs(np.dot(f.a, c.p - f.p)))),
    Case("plane_plane", "distance", 3,
         lambda f, c, v, T: max(_ang(c.a, -f.a), abs(np.dot(f.a, c.p - f.p) - v)), "distance"),
    Case("plane_plane", "parallel", 4, lambda f, c, v, T: _ang(c.a, f.a)),
    Case("plane_plane", "perpendicular", 5, lambda f, c, v, T: abs(np.dot(c.a, f.a))),
    Case("plane_plane", "angle", 5, lambda f, c, v, T: abs(_ang(f.a, c.a) - v), "angle"),
    Case("line_line", "coincident", 2,
         lambda f, c, v, T: max(_ang(c.a, f.a), _off_line(c.p, f))),
    Case("line_line", "parallel", 4, lambda f, c, v, T: _ang(c.a, f.a)),
    Case("line_line", "distance", 3,
         lambda f, c, v, T: max(_ang(c.a, f.a), abs(_off_line(c.p, f) - v)), "distance"),
    Case("line_line", "perpendicular", 5, lambda f, c, v, T: abs(np.dot(c.a, f.a))),
    Case("cylinder_cylinder", "concentric", 2,
         lambda f, c, v, T: max(_ang(c.a, f.a), _off_line(c.p, f))),
    Case("circle_circle", "concentric", 1,
         lambda f, c, v, T: max(_ang(c.a, f.a), float(np.linalg.norm(c.p - f.p)))),
    Case("point_point", "coincident", 3, lambda f, c, v, T: float(np.linalg.norm(c.p - f.p))),
    Case("point_point", "distance", 5,
         lambda f, c, v, T: abs(float(np.linalg.norm(c.p - f.p)) - v), "distance"),
    Case("line_point", "coincident", 4, lambda f, c, v, T: _off_line(c.p, f)),
    Case("line_point", "distance", 5, lambda f, c, v, T: abs(_off_line(c.p, f) - v), "distance"),
    Case("plane_point", "coincident", 5, lambda f, c, v, T: abs(np.dot(f.a, c.p - f.p))),
    Case("plane_point", "distance", 5,
         lambda f, c, v, T: abs(np.dot(f.a, c.p - f.p) - v), "distance"),
    Case("sphere_point", "coincident", 5,
         lambda f, c, v, T: abs(float(np.linalg.norm(c.p - f.p)) - f.r)),
    Case("cylinder_point", "coincident", 5, lambda f, c, v, T: abs(_off_line(c.p, f) - f.r)),
    Case("circle_point", "coincident", 4,
         lambda f, c, v, T: max(abs(np.dot(f.a, c.p - f.p)),
                                abs(float(np.linalg.norm(c.p - f.p)) - f.r))),
    Case("plane_line", "coincident", 4,
         lambda f, c, v, T: max(abs(np.dot(f.a, c.a)), abs(np.dot(f.a, c.p - f.p)))),
    Case("plane_line", "distance", 4,
         lambda f, c, v, T: max(abs(np.dot(f.a, c.a)), abs(np.dot(f.a, c.p - f.p) - v)),
         "distance"),
    Case("plane_line", "parallel", 5, lambda f, c, v, T: abs(np.dot(f.a, c.a))),
    Case("plane_line", "perpendicular", 4, lambda f, c, v, T: _ang(c.a, f.a)),
    Case("frame_frame", "transform", 0,
         lambda f, c, v, T: float(np.abs(c.T - f.T @ T).max())),
]


def _spec(i: int, case: Case, f, c, value=None, target=None, fo=0, co=1, flip=False):
    return ConstraintSpec(
        i, f"c{i}", case.geometries, case.type, flip, f, c, fo, co, value=value, target=target
    )


def _draw(case: Case, rng: np.random.Generator):
    kf, kc = case.geometries.split("_")
    f, c = random_feature(kf, rng), random_feature(kc, rng)
    value = None
    if case.bound == "distance":
        value = float(rng.uniform(-0.5, 0.5) if "plane" in kf else rng.uniform(0.05, 0.6))
    elif case.bound == "angle":
        value = float(rng.uniform(0.1, np.pi - 0.1))
    target = random_pose(rng, 0.3) if case.type == "transform" else None
    return f, c, value, target


def _problem(specs, T_fixed, T_moving, fixed_id: int = 0) -> Problem:
    objs = {
        0: ObjectSpec(0, "a", T_fixed, fixed_id == 0),
        1: ObjectSpec(1, "b", T_moving, fixed_id == 1),
    }
    return Problem(objs, tuple(specs), fixed_id, "exact")


@pytest.mark.parametrize("case", CASES, ids=lambda c: f"{c.geometries}-{c.type}")
@settings(max_examples=12, deadline=None)
@given(seed=seeds)
def test_single_constraint_is_satisfied_idempotent_nearest_with_table_dof(
    case: Case, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    f, c, value, target = _draw(case, rng)
    T_fixed, T0 = random_pose(rng), random_pose(rng)
    spec = _spec(0, case, f, c, value, target)
    sol = solve(_problem([spec], T_fixed, T0))
    T = sol.objects[1].T_world_object
    np.testing.assert_allclose(sol.objects[0].T_world_object, T_fixed)  # fixed stays
    assert case.check(_world(f, T_fixed), _world(c, T), value, target) < 1e-9
    assert sol.objects[1].nullspace.dof == case.dof == sol.dof
    assert sol.constraints[0].satisfied and sol.constraints[0].residual < 1e-9
    # projecting the solution again changes nothing
    again = solve(_problem([spec], T_fixed, T)).objects[1].T_world_object
    np.testing.assert_allclose(again, T, atol=1e-9)
    # nearest: no pose of the manifold (random, and near the solution) is closer
    m = object_manifold(1, [spec], {0: T_fixed}, T0).manifold
    assert m.rotation_invariant and m.check_invariant()
    np.testing.assert_allclose(m.project(T0), T, atol=1e-12)
    near = m.project(T[None] @ make_pose(rotvec_to_matrix(rng.normal(size=(300, 3)) * 0.05),
                                         rng.normal(size=(300, 3)) * 0.05))
    far = m.sample(300, rng, extent=3.0)
    for weight in (0.3, 1.0, 3.0):
        d_sol = pose_distance(T, T0, weight, m.anchor)
        d_other = pose_distance(np.concatenate([near, far]), T0, weight, m.anchor)
        assert np.all(d_sol <= d_other + 1e-9)


@pytest.mark.parametrize("case", CASES, ids=lambda c: f"{c.geometries}-{c.type}")
@settings(max_examples=6, deadline=None)
@given(seed=seeds)
def test_constraint_on_the_fixed_objects_constrained_side(case: Case, seed: int) -> None:
    """Roles exchanged: the moving object carries the constraint's *fixed* feature."""
    rng = np.random.default_rng(seed)
    f, c, value, target = _draw(case, rng)
    T_a0, T_b = random_pose(rng), random_pose(rng)
    spec = _spec(0, case, f, c, value, target)
    sol = solve(_problem([spec], T_a0, T_b, fixed_id=1))  # object 1 (constrained side) fixed
    T_a = sol.objects[0].T_world_object
    np.testing.assert_allclose(sol.objects[1].T_world_object, T_b)
    assert case.check(_world(f, T_a), _world(c, T_b), value, target) < 1e-9
    assert sol.dof == case.dof
    again = solve(_problem([spec], T_a, T_b, fixed_id=1)).objects[0].T_world_object
    np.testing.assert_allclose(again, T_a, atol=1e-9)


def _assembly_specs():
    plane = Case("plane_plane", "coincident", 3, CASES[0].check)
    cyl = Case("cylinder_cylinder", "concentric", 2, CASES[9].check)
    return [
        _spec(0, plane, feature("plane", [0, 0, 0], [0, 0, -1.0]),
              feature("plane", [0, 0, 0], [0, 0, 1.0])),
        _spec(1, cyl, feature("cylinder", [0, 0, 0], [0, 0, 1.0], radius=0.02),
              feature("cylinder", [0, 0, 0.0], [0, 0, 1.0], radius=0.02)),
    ]


@settings(max_examples=20, deadline=None)
@given(seeds)
def test_assembly_leaves_one_rotation_about_the_axis(seed: int) -> None:
    """Thesis Fig. 3.7: plane coincident + cylinder concentric -> OneParallel x Point."""
    rng = np.random.default_rng(seed)
    T_fixed, T0 = random_pose(rng), random_pose(rng)
    sol = solve(_problem(_assembly_specs(), T_fixed, T0))
    ns = sol.objects[1].nullspace
    assert (ns.dof, ns.rotation.name, ns.translation.name) == (1, "OneParallel", "Point")
    T_rel = np.linalg.inv(T_fixed) @ sol.objects[1].T_world_object
    np.testing.assert_allclose(T_rel[:3, 3], 0, atol=1e-9)
    np.testing.assert_allclose(T_rel[:3, 2], [0, 0, 1], atol=1e-9)
    np.testing.assert_allclose(ns.rotation.params["axes"][0], -T_fixed[:3, 2], atol=1e-9)
    assert not any(c.redundant for c in sol.constraints)


def test_contradicting_planes_are_inconsistent_and_named() -> None:
    case = CASES[0]
    specs = [
        _spec(0, case, feature("plane", [0, 0, 0], [0, 0, 1.0]),
              feature("plane", [0, 0, 0], [0, 0, 1.0])),
        _spec(1, case, feature("plane", [0, 0, 0.1], [0, 0, 1.0]),
              feature("plane", [0, 0, 0], [0, 0, 1.0])),
    ]
    with pytest.raises(InconsistentConstraints) as err:
        solve(_problem(specs, np.eye(4), random_pose(np.random.default_rng(0))))
    assert {err.value.first, err.value.second} == {"c0", "c1"}
    assert err.value.status == "inconsistent"


def test_repeated_constraint_is_reported_redundant() -> None:
    specs = _assembly_specs()
    dup = specs[0]._replace(index=2, name="c2")
    sol = solve(_problem(specs + [dup], np.eye(4), random_pose(np.random.default_rng(1))))
    assert sol.dof == 1
    assert [c.redundant for c in sol.constraints] == [False, False, True]
    assert all(c.satisfied for c in sol.constraints)


def test_three_plane_coincidences_fix_therandom_pose() -> None:
    """Woodworking panel (Fig. 4.17): three mutually perpendicular planes -> 0 DoF."""
    rng = np.random.default_rng(7)
    T_fixed = random_pose(rng)
    case = CASES[0]
    axes = np.eye(3)
    specs = [
        _spec(i, case, feature("plane", [0, 0, 0], axes[i]), feature("plane", [0.1, 0.2, 0.3],
                                                                   -axes[i]))
        for i in range(3)
    ]
    sol = solve(_problem(specs, T_fixed, random_pose(rng)))
    assert sol.dof == 0
    ns = sol.objects[1].nullspace
    assert (ns.rotation.name, ns.translation.name) == ("TwoParallel", "Point")
    T_rel = np.linalg.inv(T_fixed) @ sol.objects[1].T_world_object
    np.testing.assert_allclose(T_rel[:3, :3], np.eye(3), atol=1e-9)
    np.testing.assert_allclose(T_rel[:3, 3], [-0.1, -0.2, -0.3], atol=1e-9)


def test_angle_mismatch_between_parallel_pairs_is_inconsistent() -> None:
    case = CASES[2]  # plane_plane parallel
    specs = [
        _spec(0, case, feature("plane", [0, 0, 0], [0, 0, 1.0]), feature("plane", [0, 0, 0],
                                                                        [0, 0, 1.0])),
        # fixed normals 90 degrees apart, constrained normals 45 degrees apart
        _spec(1, case, feature("plane", [0, 0, 0], [1.0, 0, 0]), feature("plane", [0, 0, 0],
                                                                        [1.0, 0, 1.0])),
    ]
    with pytest.raises(InconsistentConstraints):
        solve(_problem(specs, np.eye(4), np.eye(4)))


def test_chain_of_objects_is_solved_in_dependency_order() -> None:
    rng = np.random.default_rng(3)
    case = CASES[11]  # point_point coincident
    objs = {i: ObjectSpec(i, f"o{i}", random_pose(rng), i == 0) for i in range(3)}
    specs = (
        # object 2 is placed on object 1, which is placed on the fixed object 0
        ConstraintSpec(0, "c0", case.geometries, case.type, False, feature("point", [0, 0, 1.0]),
                       feature("point", [0, 0, 0.0]), 1, 2),
        ConstraintSpec(1, "c1", case.geometries, case.type, False, feature("point", [1.0, 0, 0]),
                       feature("point", [0, 0, 0.0]), 0, 1),
    )
    sol = solve(Problem(objs, specs, 0, "exact"))
    T1, T2 = sol.objects[1].T_world_object, sol.objects[2].T_world_object
    np.testing.assert_allclose(T1[:3, 3], objs[0].T_world_object[:3, :3] @ [1, 0, 0]
                               + objs[0].T_world_object[:3, 3], atol=1e-9)
    np.testing.assert_allclose(T2[:3, 3], T1[:3, :3] @ [0, 0, 1] + T1[:3, 3], atol=1e-9)
    assert sol.dof == 6 and all(c.satisfied for c in sol.constraints)


def test_group_not_connected_to_the_fixed_object_floats_freely() -> None:
    case = CASES[11]
    rng = np.random.default_rng(2)
    objs = {i: ObjectSpec(i, f"o{i}", random_pose(rng), i == 0) for i in range(3)}
    p = feature("point", [0, 0, 0.0])
    specs = (
        ConstraintSpec(0, "c0", case.geometries, case.type, False, p, p, 1, 2),
        ConstraintSpec(1, "c1", case.geometries, case.type, False, p, p, 2, 1),
    )
    sol = solve(Problem(objs, specs, 0, "exact"))
    np.testing.assert_array_equal(sol.objects[1].T_world_object, objs[1].T_world_object)
    np.testing.assert_allclose(sol.objects[2].T_world_object[:3, 3],
                               objs[1].T_world_object[:3, 3], atol=1e-12)
    assert sol.dof == 6 + 3
    assert [c.redundant for c in sol.constraints] == [False, True]


def test_loop_between_objects_is_reported_naming_them() -> None:
    case = CASES[11]
    objs = {i: ObjectSpec(i, f"o{i}", np.eye(4), i == 0) for i in range(4)}
    p = feature("point", [0, 0, 0.0])
    pairs = [(0, 1), (1, 2), (2, 3), (3, 1)]
    specs = tuple(
        ConstraintSpec(k, f"c{k}", case.geometries, case.type, False, p, p, a, b)
        for k, (a, b) in enumerate(pairs)
    )
    with pytest.raises(UnorderableObjects) as err:
        solve(Problem(objs, specs, 0, "exact"))
    assert set(err.value.objects) == {"o1", "o2", "o3"}


def _signed(f: W, c: W) -> float:
    return float(np.dot(f.a, c.p - f.p))


RANGE_CASES = [
    # (geometries, type, measured quantity, extra check, DoF, signed)
    ("plane_plane", "distance", _signed, lambda f, c: _ang(c.a, -f.a), 4, True),
    ("plane_point", "distance", _signed, lambda f, c: 0.0, 6, True),
    ("plane_line", "distance", _signed, lambda f, c: abs(np.dot(f.a, c.a)), 5, True),
    ("point_point", "distance", lambda f, c: float(np.linalg.norm(c.p - f.p)),
     lambda f, c: 0.0, 6, False),
    ("line_point", "distance", lambda f, c: _off_line(c.p, f), lambda f, c: 0.0, 6, False),
    ("line_line", "distance", lambda f, c: _off_line(c.p, f), lambda f, c: _ang(c.a, f.a), 4,
     False),
    ("plane_plane", "angle", lambda f, c: _ang(f.a, c.a), lambda f, c: 0.0, 6, None),
    ("line_line", "angle", lambda f, c: _ang(f.a, c.a), lambda f, c: 0.0, 6, None),
]


@pytest.mark.parametrize("geometries, type_, measure, extra, dof, signed", RANGE_CASES,
                         ids=[f"{c[0]}-{c[1]}-range" for c in RANGE_CASES])
@settings(max_examples=12, deadline=None)
@given(seed=seeds)
def test_min_max_constraint_keeps_the_quantity_in_its_band(
    geometries, type_, measure, extra, dof, signed, seed: int
) -> None:
    """Inequalities (Tables 2.4, 2.5): in the band, inside stays put, nearest, DoF counted."""
    rng = np.random.default_rng(seed)
    kf, kc = geometries.split("_")
    f, c = random_feature(kf, rng), random_feature(kc, rng)
    if signed is None:
        lo, hi = sorted(rng.uniform(0.2, np.pi - 0.2, size=2))
    elif signed:
        lo, hi = sorted(rng.uniform(-0.4, 0.4, size=2))
    else:
        lo, hi = sorted(rng.uniform(0.05, 0.6, size=2))
    spec = ConstraintSpec(0, "c0", geometries, type_, False, f, c, 0, 1, lower=lo, upper=hi)
    T_fixed, T0 = random_pose(rng), random_pose(rng)
    sol = solve(_problem([spec], T_fixed, T0))
    T = sol.objects[1].T_world_object
    fw, cw = _world(f, T_fixed), _world(c, T)
    assert lo - 1e-9 <= measure(fw, cw) <= hi + 1e-9
    assert extra(fw, cw) < 1e-9
    assert sol.dof == dof and sol.constraints[0].satisfied
    # a pose inside the band is left unchanged
    again = solve(_problem([spec], T_fixed, T)).objects[1].T_world_object
    np.testing.assert_allclose(again, T, atol=1e-9)
    m = object_manifold(1, [spec], {0: T_fixed}, T0).manifold
    near = m.project(T[None] @ make_pose(rotvec_to_matrix(rng.normal(size=(300, 3)) * 0.05),
                                         rng.normal(size=(300, 3)) * 0.05))
    others = np.concatenate([near, m.sample(300, rng, extent=2.0)])
    assert np.all(m.contains(others, 1e-7))
    for weight in (0.3, 1.0, 3.0):
        d_sol = pose_distance(T, T0, weight, m.anchor)
        assert np.all(d_sol <= pose_distance(others, T0, weight, m.anchor) + 1e-9)


def _slab(i: int, n, lo: float, hi: float, p=(0, 0, 0)) -> ConstraintSpec:
    """plane_plane distance band with constrained plane normal -n (tray grasp, Fig. 4.7)."""
    return ConstraintSpec(
        i, f"c{i}", "plane_plane", "distance", False, feature("plane", [0, 0, 0], n),
        feature("plane", p, -np.asarray(n, float)), 0, 1, lower=lo, upper=hi,
    )


@settings(max_examples=20, deadline=None)
@given(seeds)
def test_three_plane_bands_make_a_box(seed: int) -> None:
    """Tray grasp (Fig. 4.7, Fig. 3.5c): three perpendicular distance bands -> Box, 3 DoF."""
    rng = np.random.default_rng(seed)
    T_fixed, T0 = random_pose(rng), random_pose(rng)
    specs = [_slab(0, [1, 0, 0], -0.05, 0.05), _slab(1, [0, 1, 0], 0.0, 0.08),
             _slab(2, [0, 0, 1], 0.0, 0.3)]
    sol = solve(_problem(specs, T_fixed, T0))
    ns = sol.objects[1].nullspace
    assert (ns.rotation.name, ns.translation.name, ns.dof) == ("TwoParallel", "Box", 3)
    T_rel = np.linalg.inv(T_fixed) @ sol.objects[1].T_world_object
    np.testing.assert_allclose(T_rel[:3, :3], np.eye(3), atol=1e-9)
    assert np.all(T_rel[:3, 3] >= [-0.05 - 1e-9, -1e-9, -1e-9])
    assert np.all(T_rel[:3, 3] <= [0.05 + 1e-9, 0.08 + 1e-9, 0.3 + 1e-9])
    np.testing.assert_allclose(ns.translation.params["lengths"], [0.1, 0.08, 0.3], atol=1e-9)
    # the nearest point of a box is the clamped one (independent computation)
    R_rel = T_rel[:3, :3]
    T0_rel = np.linalg.inv(T_fixed) @ T0
    expected = np.clip(T0_rel[:3, 3], [-0.05, 0, 0], [0.05, 0.08, 0.3])
    anchor = sol.objects[1].nullspace.translation.params["anchor"]
    u0 = T0_rel[:3, :3] @ anchor + T0_rel[:3, 3]
    np.testing.assert_allclose(R_rel @ anchor + T_rel[:3, 3], np.clip(u0, [-0.05, 0, 0],
                                                                       [0.05, 0.08, 0.3]),
                               atol=1e-9)
    assert expected.shape == (3,)


def test_two_bands_make_an_infinite_parallelepiped_and_a_line_a_segment() -> None:
    specs = [_slab(0, [1, 0, 0], -0.1, 0.1), _slab(1, [0, 1, 1], 0.0, 0.2)]
    sol = solve(_problem(specs, np.eye(4), random_pose(np.random.default_rng(5))))
    assert sol.objects[1].nullspace.translation.name == "InfiniteParallelepiped"
    assert sol.dof == 0 + 3
    seg = [
        ConstraintSpec(0, "c0", "line_point", "coincident", False,
                       feature("line", [0, 0, 0], [1, 0, 0]), feature("point", [0, 0, 0]), 0, 1),
        ConstraintSpec(1, "c1", "plane_point", "distance", False,
                       feature("plane", [0, 0, 0], [1, 0, 0]), feature("point", [0, 0, 0]), 0, 1,
                       lower=0.2, upper=0.5),
    ]
    T0 = make_pose(np.eye(3), [2.0, 1.0, 0.0])
    sol = solve(_problem(seg, np.eye(4), T0))
    ns = sol.objects[1].nullspace.translation
    assert ns.name == "LineSegment" and sol.dof == 3 + 1
    np.testing.assert_allclose(sorted([ns.params["start"][0], ns.params["end"][0]]), [0.2, 0.5])
    np.testing.assert_allclose(sol.objects[1].T_world_object[:3, 3], [0.5, 0, 0], atol=1e-12)


def test_bands_that_do_not_overlap_are_inconsistent() -> None:
    specs = [_slab(0, [0, 0, 1], 0.0, 0.1), _slab(1, [0, 0, -1], 0.2, 0.3)]
    with pytest.raises(InconsistentConstraints):
        solve(_problem(specs, np.eye(4), np.eye(4)))


def test_angle_band_on_a_one_parallel_is_an_arc() -> None:
    """A OneParallel cut by an angle band (OneParallelArc): the angle stays in the band."""
    rng = np.random.default_rng(9)
    specs = [
        ConstraintSpec(0, "axis", "line_line", "parallel", False, feature("line", [0, 0, 0],
                       [0, 0, 1]), feature("line", [0, 0, 0], [0, 0, 1]), 0, 1),
        ConstraintSpec(1, "tilt", "line_line", "angle", False, feature("line", [0, 0, 0],
                       [1, 0, 0]), feature("line", [0, 0, 0], [1, 0, 0]), 0, 1,
                       lower=0.2, upper=0.5),
    ]
    for _ in range(20):
        T0 = random_pose(rng)
        sol = solve(_problem(specs, np.eye(4), T0))
        R = sol.objects[1].T_world_object[:3, :3]
        assert abs(R[2, 2] - 1) < 1e-9
        assert 0.2 - 1e-9 <= _ang([1, 0, 0], R @ [1, 0, 0]) <= 0.5 + 1e-9
        assert sol.objects[1].nullspace.rotation.name in ("OneParallelArc",)



def _case(geometries: str, type_: str) -> Case:
    return next(c for c in CASES if (c.geometries, c.type) == (geometries, type_))


COMBOS = [
    # (constraints as (geometries, type, fixed feature, constrained feature, value), DoF)
    pytest.param(
        [("plane_point", "coincident", ("plane", [0, 0, 0.1], [0, 0, 1]), ("point", [0.1, 0, 0]),
          None),
         ("point_point", "distance", ("point", [0.2, 0, 0]), ("point", [0.1, 0, 0]), 0.3)],
        3 + 1, id="plane-and-sphere-make-a-circle"),
    pytest.param(
        [("plane_point", "coincident", ("plane", [0, 0, 0.1], [0, 0, 1]), ("point", [0, 0, 0]),
          None),
         ("line_point", "distance", ("line", [0.3, 0, 0], [0, 0, 1]), ("point", [0, 0, 0]),
          0.2)],
        3 + 1, id="plane-and-perpendicular-cylinder-make-a-circle"),
    pytest.param(
        [("line_point", "coincident", ("line", [0, 0, 0], [1, 0, 0]), ("point", [0, 0.1, 0]),
          None),
         ("point_point", "distance", ("point", [0.1, 0.1, 0]), ("point", [0, 0.1, 0]), 0.4)],
        3 + 0, id="line-and-sphere-make-two-points"),
    pytest.param(
        [("plane_point", "coincident", ("plane", [0, 0, 0], n), ("point", [0.05, 0, 0]), None)
         for n in ([0, 0, 1], [0, 1, 1], [1, 0, 0])],
        3 + 0, id="three-planes-make-a-point"),
    pytest.param(
        [("plane_plane", "coincident", ("plane", [0, 0, 0], [0, 0, 1]),
          ("plane", [0, 0, 0], [0, 0, -1]), None),
         ("plane_plane", "angle", ("plane", [0, 0, 0], [1, 0, 0]),
          ("plane", [0, 0, 0], [1, 0, 0]), 0.6)],
        0 + 2, id="parallel-and-angle-make-two-rotations"),
    pytest.param(
        [("plane_line", "coincident", ("plane", [0, 0, 0], [0, 0, 1]),
          ("line", [0, 0, 0], [1, 0, 0]), None),
         ("plane_line", "perpendicular", ("plane", [0, 0, 0], [1, 0, 0]),
          ("line", [0, 0, 0], [1, 0, 0]), None)],
        1 + 2, id="line-in-plane-and-perpendicular-to-another"),
]


def _spec_from(i: int, item) -> ConstraintSpec:
    geometries, type_, f, c, value = item
    return ConstraintSpec(
        i, f"c{i}", geometries, type_, False, feature(f[0], *f[1:]), feature(c[0], *c[1:]),
        0, 1, value=value,
    )


@pytest.mark.parametrize("items, dof", COMBOS)
@settings(max_examples=15, deadline=None)
@given(seed=seeds)
def test_combination_rules(items, dof: int, seed: int) -> None:
    """Table 3.2: combined constraints all hold, DoF as expected, projection idempotent."""
    rng = np.random.default_rng(seed)
    T_fixed, T0 = random_pose(rng), random_pose(rng)
    specs = [_spec_from(i, it) for i, it in enumerate(items)]
    sol = solve(_problem(specs, T_fixed, T0))
    T = sol.objects[1].T_world_object
    for spec in specs:
        check = _case(spec.geometries, spec.type).check
        assert check(_world(spec.fixed, T_fixed), _world(spec.constrained, T), spec.value,
                     None) < 1e-9
    assert sol.dof == dof
    again = solve(_problem(specs, T_fixed, T)).objects[1].T_world_object
    np.testing.assert_allclose(again, T, atol=1e-9)
    # of the candidate solutions, the closest one is returned
    m = object_manifold(1, specs, {0: T_fixed}, T0).manifold
    others = m.sample(200, rng, extent=2.0)
    d = pose_distance(others, T0, 1.0, m.anchor)
    if m.rotation_invariant:
        assert pose_distance(T, T0, 1.0, m.anchor) <= d.min() + 1e-9


def test_two_points_on_a_line_farther_apart_than_the_sphere_is_inconsistent() -> None:
    items = [
        ("line_point", "coincident", ("line", [0, 0, 0], [1, 0, 0]), ("point", [0, 0, 0]), None),
        ("point_point", "distance", ("point", [0, 1.0, 0]), ("point", [0, 0, 0]), 0.5),
    ]
    with pytest.raises(InconsistentConstraints) as err:
        solve(_problem([_spec_from(i, it) for i, it in enumerate(items)], np.eye(4), np.eye(4)))
    assert {err.value.first, err.value.second} == {"c0", "c1"}


def _two_angle_members(w1, b1, t1, w2, b2, t2, n=4000):
    """Dense members of {angle(w1, R b1) = t1, angle(w2, R b2) = t2}, built independently."""
    out = []
    k0 = normalize(np.cross(w1, [0.3, -0.5, 0.8]))
    for psi in np.linspace(-np.pi, np.pi, n, endpoint=False):
        c = rotvec_to_matrix(psi * w1) @ rotvec_to_matrix(t1 * k0) @ w1  # on the cone of w1
        axis = np.cross(b1, c)
        ang = np.arctan2(np.linalg.norm(axis), b1 @ c)
        R0 = rotvec_to_matrix(normalize(axis) * ang)  # b1 -> c
        # turning about c keeps the first angle: solve w2 . R(phi) R0 b2 = cos(t2)
        v = R0 @ b2
        A = (w2 @ c) * (c @ v)
        vp = v - (c @ v) * c
        B, C = w2 @ vp, w2 @ np.cross(c, vp)
        rho = np.hypot(B, C)
        if rho < 1e-12 or abs((np.cos(t2) - A) / rho) > 1:
            continue
        base, d = np.arctan2(C, B), np.arccos((np.cos(t2) - A) / rho)
        out += [rotvec_to_matrix(phi * c) @ R0 for phi in (base + d, base - d)]
    return np.array(out)


@settings(max_examples=8, deadline=None)
@given(seeds)
def test_two_angle_constraints_make_a_two_angle_manifold(seed: int) -> None:
    """Table 2.5 TwoAngle: both angles hold, 1 DoF, and no member is closer to the input."""
    rng = np.random.default_rng(seed)
    d1, d2 = normalize(rng.normal(size=(2, 3)))
    R_true = random_rotations(1, rng)[0]  # makes the pair of angles feasible
    t1, t2 = _ang(d1, R_true @ d1), _ang(d2, R_true @ d2)
    specs = [
        ConstraintSpec(0, "a0", "line_line", "angle", False, feature("line", [0, 0, 0], d1),
                       feature("line", [0, 0, 0], d1), 0, 1, value=float(t1)),
        ConstraintSpec(1, "a1", "line_line", "angle", False, feature("line", [0, 0, 0], d2),
                       feature("line", [0, 0, 0], d2), 0, 1, value=float(t2)),
    ]
    T0 = random_pose(rng)
    sol = solve(_problem(specs, np.eye(4), T0))
    R = sol.objects[1].T_world_object[:3, :3]
    assert abs(_ang(d1, R @ d1) - t1) < 1e-9 and abs(_ang(d2, R @ d2) - t2) < 1e-9
    ns = sol.objects[1].nullspace.rotation
    assert (ns.name, ns.dof) == ("TwoAngle", 1)
    members = _two_angle_members(d1, d1, t1, d2, d2, t2)
    from cstr.solver.geometry.rotations import rotation_angle

    assert rotation_angle(R, T0[:3, :3]) <= rotation_angle(members, T0[:3, :3]).min() + 1e-6


def test_contradicting_angles_on_independent_axes_are_inconsistent() -> None:
    # body x must be 0.1 rad from world x, body y 0.1 rad from world x as well: impossible
    x, y = [1.0, 0, 0], [0, 1.0, 0]
    specs = [
        ConstraintSpec(0, "a0", "line_line", "angle", False, feature("line", [0, 0, 0], x),
                       feature("line", [0, 0, 0], x), 0, 1, value=0.1),
        ConstraintSpec(1, "a1", "line_line", "angle", False, feature("line", [0, 0, 0], x),
                       feature("line", [0, 0, 0], y), 0, 1, value=0.1),
    ]
    with pytest.raises(InconsistentConstraints) as err:
        solve(_problem(specs, np.eye(4), np.eye(4)))
    assert {err.value.first, err.value.second} == {"a0", "a1"}


def _line_line_distance(p1, a1, p2, a2) -> float:
    n = np.cross(a1, a2)
    if np.linalg.norm(n) < 1e-12:
        return float(np.linalg.norm(np.cross(p2 - p1, a1)))
    return float(abs((p2 - p1) @ n) / np.linalg.norm(n))


@settings(max_examples=6, deadline=None)
@given(seeds)
def test_line_tangent_to_a_cylinder_and_to_a_circle(seed: int) -> None:
    """Tangent (Fig. 2.2i/l): mixed manifolds; the line touches the cylinder / circle."""
    rng = np.random.default_rng(seed)
    T_fixed, T0 = random_pose(rng), random_pose(rng)
    cyl = feature("cylinder", rng.normal(size=3) * 0.2, rng.normal(size=3), radius=0.1)
    line = feature("line", rng.normal(size=3) * 0.2, rng.normal(size=3))
    spec = ConstraintSpec(0, "touch", "cylinder_line", "tangent", False, cyl, line, 0, 1)
    sol = solve(_problem([spec], T_fixed, T0))
    fw, cw = _world(cyl, T_fixed), _world(line, sol.objects[1].T_world_object)
    assert abs(_line_line_distance(fw.p, fw.a, cw.p, cw.a) - 0.1) < 1e-9
    assert sol.dof == 3 + 2 and sol.objects[1].nullspace.manifold.name == "Mixed"
    circ = feature("circle", rng.normal(size=3) * 0.2, rng.normal(size=3), radius=0.1)
    spec = ConstraintSpec(0, "rim", "circle_line", "tangent", False, circ, line, 0, 1)
    sol = solve(_problem([spec], T_fixed, T0))
    fw, cw = _world(circ, T_fixed), _world(line, sol.objects[1].T_world_object)
    assert abs(np.dot(fw.a, cw.a)) < 1e-9 and abs(np.dot(fw.a, cw.p - fw.p)) < 1e-9
    assert abs(float(np.linalg.norm(np.cross(cw.p - fw.p, cw.a))) - 0.1) < 1e-9
    assert sol.dof == 2 + 1 and all(c.satisfied for c in sol.constraints)


def test_every_catalogue_type_has_an_exact_decomposition() -> None:
    from cstr.solver.catalogue import CONSTRAINT_TYPES
    from cstr.solver.constraints import DECOMPOSITIONS

    listed = {(pair, t) for pair, types in CONSTRAINT_TYPES.items() for t in types}
    assert listed == set(DECOMPOSITIONS)


def test_coincident_circles_need_equal_radii() -> None:
    mk = lambda r: feature("circle", [0, 0, 0], [0, 0, 1.0], radius=r)  # noqa: E731
    spec = ConstraintSpec(0, "rims", "circle_circle", "coincident", False, mk(0.1), mk(0.1), 0, 1)
    sol = solve(_problem([spec], np.eye(4), random_pose(np.random.default_rng(4))))
    np.testing.assert_allclose(sol.objects[1].T_world_object[:3, 3], 0, atol=1e-12)
    assert sol.dof == 1
    with pytest.raises(InconsistentConstraints, match="rims"):
        solve(_problem([spec._replace(constrained=mk(0.2))], np.eye(4), np.eye(4)))


@pytest.mark.parametrize("flip, expected", [(False, np.pi / 2 - 0.3), (True, np.pi / 2 + 0.3)])
def test_plane_line_angle_follows_the_flip_rule(flip: bool, expected: float) -> None:
    """Spec: with flip the line-plane angle is measured to the negated line direction."""
    spec = ConstraintSpec(0, "tilt", "plane_line", "angle", flip,
                          feature("plane", [0, 0, 0], [0, 0, 1.0]),
                          feature("line", [0, 0, 0], [1.0, 0, 0]), 0, 1, value=0.3)
    sol = solve(_problem([spec], np.eye(4), random_pose(np.random.default_rng(8))))
    R = sol.objects[1].T_world_object[:3, :3]
    assert abs(_ang([0, 0, 1.0], R @ [1.0, 0, 0]) - expected) < 1e-9


def _cup_grasp(rng: np.random.Generator) -> tuple[Problem, np.ndarray]:
    """The cup grasp of thesis Fig. 4.5 (tasks/cup_grasp.json) with the cup at a random pose."""
    from pathlib import Path

    from cstr.schemas.loader import load_task
    from cstr.solver.problem import build_problem

    loaded = load_task(Path(__file__).resolve().parent.parent / "tasks" / "cup_grasp.json")
    base = build_problem(loaded.task, loaded.path)
    T_cup, T0 = random_pose(rng, 0.3), random_pose(rng, 0.3)
    objs = {0: base.objects[0]._replace(T_world_object=T_cup),
            1: base.objects[1]._replace(T_world_object=T0)}
    return base._replace(objects=objs), T_cup


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cup_grasp_band_family_matches_the_combined_translation_manifold(seed: int) -> None:
    """The vectorised anchor sets of the mixed cup grasp equal Table 3.2's combination."""
    from cstr.solver.exact import _compile, solve_order

    rng = np.random.default_rng(seed)
    problem, T_cup = _cup_grasp(rng)
    ((oid, specs),) = solve_order(problem)
    k = _compile(oid, specs, {0: T_cup})
    assert k.family is not None and not k.invariant
    R = k.rotation.sample(12, rng)
    for u0 in T_cup[:3, 3] + rng.normal(size=(4, 3)) * 0.1:
        batch = k.family.project(R, u0)
        one = np.stack([k.translation_at(Ri).project(u0) for Ri in R])
        np.testing.assert_allclose(batch, one, atol=1e-12)


@pytest.mark.parametrize("seed", [3, 4])
def test_cup_grasp_solution_is_the_nearest_pose_over_the_free_rotation(seed: int) -> None:
    """Mixed projection: no member rotation (dense scan) gives a smaller weighted distance."""
    from cstr.solver.exact import _compile, solve_order

    rng = np.random.default_rng(seed)
    problem, T_cup = _cup_grasp(rng)
    sol = solve(problem, reuse=False)
    ((oid, specs),) = solve_order(problem)
    k = _compile(oid, specs, {0: T_cup})
    T0 = problem.objects[1].T_world_object
    r, w = k.anchor, 0.1  # the documented weight (MIXED_ROTATION_WEIGHT, m/rad)
    u0 = T0[:3, :3] @ r + T0[:3, 3]
    T = sol.objects[1].T_world_object
    found = pose_distance(T, T0, w, r)
    scan = []
    for R in k.rotation.rotation_at(np.linspace(-np.pi, np.pi, 181)[:, None]):
        u = k.translation_at(R).project(u0)
        scan.append(pose_distance(make_pose(R, u - R @ r), T0, w, r))
    assert found <= min(scan) + 1e-9
    assert sol.objects[1].nullspace.manifold.name == "Mixed"
    assert all(c.residual < 1e-9 for c in sol.constraints)
