"""Submanifolds of Tables 2.4 and 2.5: membership, idempotent and nearest projection."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cstr.solver.geometry.rotations import (
    normalize,
    perpendicular_basis,
    random_rotations,
    rotation_angle,
)
from cstr.solver.manifolds.bounded import Annulus, Ellipse, Polytope, Shell, ThickCylinder
from cstr.solver.manifolds.rotation import (
    SO3,
    FixedRotation,
    OneAngle,
    OneAngleMinMax,
    OneParallel,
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
)

seeds = st.integers(min_value=0, max_value=2**32 - 1)


def _translation_manifolds(rng: np.random.Generator):
    p = rng.normal(size=3)
    a = normalize(rng.normal(size=3))
    r = float(rng.uniform(0.1, 2.0))
    return [
        R3(),
        Point(p),
        Line(p, a),
        Plane(p, a),
        Circle(p, a, r),
        Sphere(p, r),
        Cylinder(p, a, r),
        Cylinder(p, a, r, h=0.5),
        PointSet(rng.normal(size=(3, 3))),
        *_bounded_manifolds(rng),
    ]


def _bounded_manifolds(rng: np.random.Generator):
    p = rng.normal(size=3)
    a = normalize(rng.normal(size=3))
    # slab normals well apart (an oblique but not degenerate parallelepiped)
    N = normalize(random_rotations(1, rng)[0] + 0.4 * rng.normal(size=(3, 3)))
    while abs(np.linalg.det(N)) < 0.3:
        N = normalize(random_rotations(1, rng)[0] + 0.4 * rng.normal(size=(3, 3)))
    lo = rng.uniform(-0.5, 0.0, size=3)
    hi = lo + rng.uniform(0.1, 0.8, size=3)
    r1, r2 = sorted(rng.uniform(0.05, 0.8, size=2))
    E_plane = a[None, :]
    n_in_plane = normalize(np.cross(a, N[0]))[None, :]
    return [
        Polytope(np.zeros((0, 3)), p, N[:1], lo[:1], hi[:1]),  # slab
        Polytope(np.zeros((0, 3)), p, N[:2], lo[:2], hi[:2]),  # infinite parallelepiped
        Polytope(np.zeros((0, 3)), p, N, lo, hi),  # parallelepiped
        Polytope(np.zeros((0, 3)), p, np.eye(3), lo, hi),  # box
        Polytope(np.zeros((0, 3)), p, N[:1], [-np.inf], hi[:1]),  # half-space
        Polytope(E_plane, p, n_in_plane, lo[:1], hi[:1]),  # strip in a plane
        Polytope(np.stack(perpendicular_basis(a)), p, N[:1], lo[:1], hi[:1]),  # segment
        ThickCylinder(p, a, r1, r2),
        ThickCylinder(p, a, 0.0, r2, -0.2, 0.3),
        Shell(p, r1, r2),
        Annulus(p, a, r1, r2),
        Ellipse(p, a, N[0], r2 + 0.1, r1),
    ]


def _rotation_manifolds(rng: np.random.Generator):
    w, b = normalize(rng.normal(size=(2, 3)))
    return [
        SO3(),
        OneParallel(w, b),
        FixedRotation(random_rotations(1, rng)[0]),
        OneAngle(w, b, float(rng.uniform(0.05, np.pi - 0.05))),
        OneAngle(w, b, np.pi / 2),
        OneAngleMinMax(w, b, 0.4, 1.9),
    ]


@settings(max_examples=10, deadline=None)
@given(seeds)
def test_translation_projection_is_on_the_manifold_idempotent_and_nearest(seed: int) -> None:
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(100, 3)) * 2
    for m in _translation_manifolds(rng):
        proj = m.project(u)
        assert proj.shape == u.shape
        assert np.all(m.distance(proj) < 1e-9), m
        np.testing.assert_allclose(m.project(proj), proj, atol=1e-9)
        members = m.sample(2000, rng, extent=4.0)
        assert np.all(m.contains(members, 1e-9)), m
        # no member of a dense sample is closer than the projection
        d_proj = np.linalg.norm(u - proj, axis=-1)
        d_all = np.linalg.norm(u[:, None, :] - members[None, :, :], axis=-1).min(axis=1)
        assert np.all(d_proj <= d_all + 1e-9), m
        # scalar input gives the batch's row
        np.testing.assert_allclose(m.project(u[3]), proj[3], atol=1e-12)


@settings(max_examples=20, deadline=None)
@given(seeds)
def test_translation_parametric_form_lies_on_the_manifold(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for m in _translation_manifolds(rng):
        if m.dof == 0 or isinstance(m, Cylinder) and m.h is not None:
            continue
        if isinstance(m, (Polytope, ThickCylinder, Shell, Annulus)):
            continue  # bounded: their parametric forms are clamped projections
        s = rng.uniform(-3, 3, size=(50, m.dof))
        assert np.all(m.contains(m.point_at(s), 1e-9)), m


@settings(max_examples=10, deadline=None)
@given(seeds)
def test_bounded_projection_leaves_inside_points_unchanged(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for m in _bounded_manifolds(rng):
        if m.dof < 3 and not isinstance(m, Polytope):
            continue
        inside = m.sample(200, rng, extent=1.0)
        np.testing.assert_allclose(m.project(inside), inside, atol=1e-12)


def test_degenerate_projections_return_members() -> None:
    c = Circle(np.zeros(3), np.array([0, 0, 1.0]), 0.5)
    on_axis = np.array([[0, 0, 0.3], [0, 0, -2.0]])
    assert np.all(c.contains(c.project(on_axis), 1e-12))
    s = Sphere(np.ones(3), 0.2)
    assert np.all(s.contains(s.project(np.ones((2, 3))), 1e-12))


@pytest.mark.parametrize("M_kind", ["rotation", "reflection"])
def test_mapped_manifold_is_the_image(M_kind: str) -> None:
    rng = np.random.default_rng(4)
    M = random_rotations(1, rng)[0] * (1 if M_kind == "rotation" else -1)
    o = rng.normal(size=3)
    for m in _translation_manifolds(rng):
        pts = m.sample(30, rng, extent=2.0)
        img = m.mapped(M, o)
        assert np.all(img.contains(pts @ M.T + o, 1e-9)), m


@settings(max_examples=10, deadline=None)
@given(seeds)
def test_rotation_projection_is_on_the_manifold_idempotent_and_nearest(seed: int) -> None:
    rng = np.random.default_rng(seed)
    R = random_rotations(60, rng)
    for m in _rotation_manifolds(rng):
        proj = m.project(R)
        assert np.all(m.distance(proj) < 1e-9), m
        np.testing.assert_allclose(m.project(proj), proj, atol=1e-9)
        members = m.sample(2000, rng)
        assert np.all(m.contains(members, 1e-9)), m
        d_proj = rotation_angle(R, proj)
        d_all = rotation_angle(R[:, None], members[None, :]).min(axis=1)
        assert np.all(d_proj <= d_all + 1e-9), m
        np.testing.assert_allclose(m.project(R[5]), proj[5], atol=1e-12)


def test_one_parallel_members_map_the_body_direction() -> None:
    rng = np.random.default_rng(1)
    w, b = normalize(rng.normal(size=(2, 3)))
    m = OneParallel(w, b)
    for R in m.sample(20, rng):
        np.testing.assert_allclose(R @ b, w, atol=1e-12)
    # the free rotation is about w: members differ by rotations fixing w
    R1, R2 = m.sample(2, rng)
    np.testing.assert_allclose((R1 @ R2.T) @ w, w, atol=1e-12)


def test_one_angle_members_keep_the_angle() -> None:
    rng = np.random.default_rng(2)
    w, b = normalize(rng.normal(size=(2, 3)))
    m = OneAngle(w, b, 0.7)
    Rb = m.sample(50, rng) @ b
    np.testing.assert_allclose(np.arccos(np.clip(Rb @ w, -1, 1)), 0.7, atol=1e-9)
    # the input on the axis itself still projects onto the cone
    R = FixedRotation(np.eye(3)).R
    lone = OneAngle(np.array([0, 0, 1.0]), np.array([0, 0, 1.0]), 0.4)
    assert lone.distance(R) < 0.4 + 1e-9 and lone.contains(lone.project(R))


@settings(max_examples=10, deadline=None)
@given(seeds)
def test_scalar_point_projection_matches_the_batched_one(seed: int) -> None:
    """``project_point``/``distance_point`` (float tuples) agree with the (N, 3) versions."""
    rng = np.random.default_rng(seed)
    for m in _translation_manifolds(rng):
        u = rng.normal(size=(12, 3)) * 1.5
        if hasattr(m, "p"):
            u[0] = m.p  # the degenerate input: a centre, or a point on an axis
        proj, dist = m.project(u), m.distance(u)
        for i, row in enumerate(u):
            q = m.project_point(tuple(row.tolist()))
            assert isinstance(q, tuple) and len(q) == 3, m
            np.testing.assert_allclose(q, proj[i], atol=1e-12, err_msg=repr(m))
            assert abs(m.distance_point(tuple(row.tolist())) - dist[i]) <= 1e-12, m


def test_shifted_manifold_is_the_translate() -> None:
    rng = np.random.default_rng(6)
    v = rng.normal(size=3)
    for m in _translation_manifolds(rng):
        pts = m.sample(30, rng, extent=2.0)
        moved = m.shifted(v)
        assert type(moved) is type(m) and moved.dof == m.dof, m
        assert np.all(moved.contains(pts + v, 1e-9)), m
