"""Rotation utilities (thesis App. A) and features: axioms, round trips, scalar vs batch."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cstr.solver.geometry.features import feature
from cstr.solver.geometry.rotations import (
    any_perpendicular,
    axis_angle_matrix,
    make_pose,
    matrix_to_axis_angle,
    matrix_to_quaternion,
    matrix_to_rotvec,
    minimal_rotation,
    normalize,
    perpendicular_basis,
    pose_distance,
    quaternion_to_matrix,
    random_rotations,
    rotation_angle,
    rotvec_to_matrix,
    two_vector_pair_rotation,
)

seeds = st.integers(min_value=0, max_value=2**32 - 1)


def _is_rotation(R: np.ndarray) -> bool:
    eye = np.broadcast_to(np.eye(3), R.shape)
    return bool(
        np.allclose(R @ np.swapaxes(R, -1, -2), eye, atol=1e-12)
        and np.allclose(np.linalg.det(R), 1.0, atol=1e-12)
    )


@given(seeds)
def test_axis_angle_matrix_is_a_rotation_about_its_axis(seed: int) -> None:
    rng = np.random.default_rng(seed)
    axis = normalize(rng.normal(size=(50, 3)))
    angle = rng.uniform(-np.pi, np.pi, size=50)
    R = axis_angle_matrix(axis, angle)
    assert _is_rotation(R)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", R, axis), axis, atol=1e-12)
    np.testing.assert_allclose(rotation_angle(R), np.abs(angle), atol=1e-9)
    # scalar API agrees with the batch
    np.testing.assert_allclose(axis_angle_matrix(axis[7], angle[7]), R[7], atol=1e-15)


def test_axis_angle_matrix_matches_the_right_hand_rule() -> None:
    R = axis_angle_matrix(np.array([0.0, 0.0, 1.0]), np.pi / 2)
    np.testing.assert_allclose(R @ [1.0, 0, 0], [0, 1.0, 0], atol=1e-15)


@given(seeds)
def test_rotvec_and_quaternion_round_trips(seed: int) -> None:
    rng = np.random.default_rng(seed)
    R = random_rotations(64, rng)
    np.testing.assert_allclose(rotvec_to_matrix(matrix_to_rotvec(R)), R, atol=1e-10)
    q = matrix_to_quaternion(R)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-12)
    assert np.all(q[:, 3] >= 0)
    np.testing.assert_allclose(quaternion_to_matrix(q), R, atol=1e-10)
    axis, angle = matrix_to_axis_angle(R)
    np.testing.assert_allclose(axis_angle_matrix(axis, angle), R, atol=1e-10)
    assert np.all((angle >= 0) & (angle <= np.pi + 1e-12))


@pytest.mark.parametrize("angle", [0.0, 1e-10, 1e-5, np.pi - 1e-7, np.pi])
def test_rotation_angle_is_accurate_near_zero_and_pi(angle: float) -> None:
    axis = normalize(np.array([1.0, -2.0, 0.5]))
    R = axis_angle_matrix(axis, angle)
    assert abs(rotation_angle(R) - angle) < 1e-9
    rv = matrix_to_rotvec(R)
    np.testing.assert_allclose(rotvec_to_matrix(rv), R, atol=1e-9)


@given(seeds)
def test_two_vector_pair_rotation_maps_the_pairs(seed: int) -> None:
    rng = np.random.default_rng(seed)
    R_true = random_rotations(20, rng)
    a = normalize(rng.normal(size=(20, 3)))
    b = normalize(rng.normal(size=(20, 3)))
    d = np.einsum("nij,nj->ni", R_true, a)
    e = np.einsum("nij,nj->ni", R_true, b)
    R = two_vector_pair_rotation(a, b, d, e)
    assert _is_rotation(R)
    np.testing.assert_allclose(R, R_true, atol=1e-9)


@given(seeds)
def test_minimal_rotation_is_minimal(seed: int) -> None:
    rng = np.random.default_rng(seed)
    u = normalize(rng.normal(size=(30, 3)))
    v = normalize(rng.normal(size=(30, 3)))
    R = minimal_rotation(u, v)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", R, u), v, atol=1e-12)
    between = np.arccos(np.clip(np.sum(u * v, -1), -1, 1))
    np.testing.assert_allclose(rotation_angle(R), between, atol=1e-7)


def test_minimal_rotation_of_opposite_vectors() -> None:
    u = np.array([0.0, 0.0, 1.0])
    R = minimal_rotation(u, -u)
    np.testing.assert_allclose(R @ u, -u, atol=1e-12)
    assert abs(rotation_angle(R) - np.pi) < 1e-9


@given(seeds)
def test_perpendicular_basis_is_right_handed(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = normalize(rng.normal(size=(40, 3)))
    n[0] = [0, 0, 1.0]
    n[1] = [1.0, 0, 0]
    p1, p2 = perpendicular_basis(n)
    B = np.stack([p1, p2, n], -1)
    assert _is_rotation(B)
    assert np.allclose(np.sum(any_perpendicular(n) * n, -1), 0, atol=1e-12)


@given(seeds)
def test_pose_distance_axioms(seed: int) -> None:
    rng = np.random.default_rng(seed)
    T = make_pose(random_rotations(3, rng), rng.normal(size=(3, 3)))
    anchor = rng.normal(size=3)
    for w in (0.1, 1.0, 5.0):

        def d(a: int, b: int, w: float = w) -> float:
            return float(pose_distance(T[a], T[b], w, anchor))

        assert d(0, 0) == pytest.approx(0.0, abs=1e-12)
        assert d(0, 1) == pytest.approx(d(1, 0), abs=1e-12)
        assert d(0, 2) <= d(0, 1) + d(1, 2) + 1e-12


@settings(max_examples=25)
@given(seeds)
def test_feature_transforms_compose(seed: int) -> None:
    rng = np.random.default_rng(seed)
    T1 = make_pose(random_rotations(1, rng)[0], rng.normal(size=3))
    T2 = make_pose(random_rotations(1, rng)[0], rng.normal(size=3))
    f = feature("cylinder", rng.normal(size=3), rng.normal(size=3), radius=0.1, height=0.2)
    a = f.transformed(T1).transformed(T2)
    b = f.transformed(T2 @ T1)
    np.testing.assert_allclose(a.point, b.point, atol=1e-12)
    np.testing.assert_allclose(a.axis, b.axis, atol=1e-12)
    assert abs(np.linalg.norm(a.axis) - 1) < 1e-12
    fr = feature("frame", transformation=T1)
    np.testing.assert_allclose(fr.transformed(T2).pose, T2 @ T1, atol=1e-12)


@settings(max_examples=20, deadline=None)
@given(seeds)
def test_float_twins_match_the_numpy_rotations(seed: int) -> None:
    """vec3's float helpers give the same numbers as the numpy functions they mirror."""
    from cstr.solver.geometry import vec3 as v3

    rng = np.random.default_rng(seed)
    a, b = normalize(rng.normal(size=(2, 3)))
    A, B = random_rotations(2, rng)
    phi = float(rng.uniform(-np.pi, np.pi))
    np.testing.assert_allclose(v3.matmul(A.tolist(), B.tolist()), A @ B, atol=1e-14)
    np.testing.assert_allclose(v3.axis_angle(v3.vec(a), phi), axis_angle_matrix(a, phi), atol=1e-14)
    np.testing.assert_allclose(v3.any_perpendicular(v3.vec(a)), any_perpendicular(a), atol=1e-15)
    np.testing.assert_allclose(
        v3.minimal_rotation(v3.vec(a), v3.vec(b)), minimal_rotation(a, b), atol=1e-13
    )
    np.testing.assert_allclose(
        v3.minimal_rotation(v3.vec(a), v3.vec(-a)), minimal_rotation(a, -a), atol=1e-13
    )


def test_rank_counts_directions_above_the_relative_floor() -> None:
    from cstr.solver.geometry.rank import RANK_TOL, rank, singular_values

    rng = np.random.default_rng(5)
    J = rng.normal(size=(4, 2)) @ rng.normal(size=(2, 7))  # rank 2 by construction
    assert rank(J) == 2
    assert rank(J + 1e-3 * RANK_TOL * rng.normal(size=J.shape)) == 2  # noise under the floor
    assert rank(np.eye(6)) == 6 and rank(np.zeros((3, 5))) == 0
    np.testing.assert_allclose(singular_values(J), np.linalg.svd(J, compute_uv=False), atol=1e-12)
