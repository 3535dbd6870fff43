"""Rotation utilities of thesis Appendix A, scalar and batched.

Every function accepts one input (``(3,)`` vectors, ``(3, 3)`` matrices) or a
batch (``(N, 3)``, ``(N, 3, 3)``) and returns the matching shape. Rotations
act on column vectors: ``v_world = R_world_body @ v_body``. Quaternions are
``(x, y, z, w)`` as in thesis Section 2.2.
"""

from __future__ import annotations

import math

import numpy as np

from cstr.solver.geometry.tolerances import DEGENERATE_NORM

__all__ = [
    "cross",
    "normalize",
    "any_perpendicular",
    "perpendicular_basis",
    "skew",
    "axis_angle_matrix",
    "rotvec_to_matrix",
    "matrix_to_rotvec",
    "matrix_to_axis_angle",
    "two_vector_pair_rotation",
    "minimal_rotation",
    "quaternion_to_matrix",
    "matrix_to_quaternion",
    "rotation_angle",
    "angle_between",
    "pose_distance",
    "random_rotations",
    "make_pose",
]


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross products ``a x b``: (..., 3) x (..., 3) -> (..., 3) (broadcasting).

    Written out component-wise: several times faster than ``np.cross`` on
    single vectors and small batches, which dominate the exact solver.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.ndim == 1 and b.ndim == 1:
        (a0, a1, a2), (b0, b1, b2) = a.tolist(), b.tolist()
        return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], -1)


def normalize(v: np.ndarray) -> np.ndarray:
    """Unit vectors along ``v``: (..., 3) -> (..., 3). Zero vectors stay zero."""
    v = np.asarray(v, dtype=float)
    if v.ndim == 1:
        x, y, z = v.tolist()
        n1 = math.sqrt(x * x + y * y + z * z)
        if n1 <= DEGENERATE_NORM:
            return np.zeros(3)
        return np.array((x / n1, y / n1, z / n1))
    n = np.sqrt(np.sum(v * v, axis=-1, keepdims=True))
    return np.divide(v, n, out=np.zeros_like(v), where=n > DEGENERATE_NORM)


def any_perpendicular(v: np.ndarray) -> np.ndarray:
    """A unit vector perpendicular to each unit vector ``v``: (..., 3) -> (..., 3).

    Crosses ``v`` with the coordinate axis it is least aligned with, so the
    result is well conditioned for every input direction.
    """
    v = np.asarray(v, dtype=float)
    if v.ndim == 1:
        x, y, z = v.tolist()
        ax, ay, az = abs(x), abs(y), abs(z)
        if ax <= ay and ax <= az:  # cross with e_x
            c = (0.0, z, -y)
        elif ay <= az:  # cross with e_y
            c = (-z, 0.0, x)
        else:  # cross with e_z
            c = (y, -x, 0.0)
        n = math.sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2])
        return np.array(c) / n if n > DEGENERATE_NORM else np.zeros(3)
    e = np.eye(3)[np.argmin(np.abs(v), axis=-1)]
    return normalize(cross(v, e))


def perpendicular_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors ``(n_perp1, n_perp2)`` with ``(n_perp1, n_perp2, n)`` right-handed.

    These are the n-perpendicular directions of thesis Tables 2.3 and 2.4.
    """
    n = normalize(n)
    p1 = any_perpendicular(n)
    return p1, cross(n, p1)


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices: (..., 3) -> (..., 3, 3), ``skew(a) @ b == a x b``."""
    v = np.asarray(v, dtype=float)
    z = np.zeros(v.shape[:-1])
    x, y, w = v[..., 0], v[..., 1], v[..., 2]
    return np.stack(
        [np.stack([z, -w, y], -1), np.stack([w, z, -x], -1), np.stack([-y, x, z], -1)], -2
    )


def axis_angle_matrix(axis: np.ndarray, angle: np.ndarray | float) -> np.ndarray:
    """R_AA(u, phi) of thesis eq. (A.1): rotation by ``angle`` (rad) about unit ``axis``.

    Args:
        axis: (..., 3) unit axes.
        angle: (...) angles in radians.

    Returns:
        (..., 3, 3) rotation matrices.
    """
    u = np.asarray(axis, dtype=float)
    phi = np.asarray(angle, dtype=float)
    c, s = np.cos(phi), np.sin(phi)
    if u.ndim == 1 and phi.ndim == 0:
        return _axis_angle_matrix_1(u.tolist(), float(phi))
    a = 1.0 - c
    ux, uy, uz = u[..., 0], u[..., 1], u[..., 2]
    return np.stack(
        [
            np.stack([a * ux * ux + c, a * ux * uy - uz * s, a * ux * uz + uy * s], -1),
            np.stack([a * ux * uy + uz * s, a * uy * uy + c, a * uy * uz - ux * s], -1),
            np.stack([a * ux * uz - uy * s, a * uy * uz + ux * s, a * uz * uz + c], -1),
        ],
        -2,
    )


def _axis_angle_matrix_1(u: list[float], phi: float) -> np.ndarray:
    """Eq. (A.1) for one axis (list of 3 floats) and angle: plain floats, no array overhead."""
    ux, uy, uz = u
    c, s = math.cos(phi), math.sin(phi)
    a = 1.0 - c
    return np.array(
        [
            [a * ux * ux + c, a * ux * uy - uz * s, a * ux * uz + uy * s],
            [a * ux * uy + uz * s, a * uy * uy + c, a * uy * uz - ux * s],
            [a * ux * uz - uy * s, a * uy * uz + ux * s, a * uz * uz + c],
        ]
    )


def rotvec_to_matrix(rotvec: np.ndarray) -> np.ndarray:
    """Rotation vectors (axis * angle, rad): (..., 3) -> (..., 3, 3)."""
    rotvec = np.asarray(rotvec, dtype=float)
    angle = np.linalg.norm(rotvec, axis=-1)
    axis = normalize(rotvec)
    axis = np.where((angle > DEGENERATE_NORM)[..., None], axis, [0.0, 0.0, 1.0])
    return axis_angle_matrix(axis, angle)


def matrix_to_axis_angle(R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Axis (unit) and angle in [0, pi] of rotations: (..., 3, 3) -> ((..., 3), (...)).

    The identity returns the axis (0, 0, 1). Near pi the axis is read from the
    symmetric part of R, so the conversion is accurate over the whole range.
    """
    rv = matrix_to_rotvec(R)
    angle = np.linalg.norm(rv, axis=-1)
    axis = np.where((angle > DEGENERATE_NORM)[..., None], normalize(rv), [0.0, 0.0, 1.0])
    return axis, angle


def matrix_to_rotvec(R: np.ndarray) -> np.ndarray:
    """Rotation vectors (axis * angle, angle in [0, pi]) of rotations: (..., 3, 3) -> (..., 3)."""
    return quaternion_to_rotvec(matrix_to_quaternion(R))


def quaternion_to_rotvec(q: np.ndarray) -> np.ndarray:
    """Rotation vectors of quaternions (x, y, z, w): (..., 4) -> (..., 3)."""
    q = np.asarray(q, dtype=float)
    q = np.where((q[..., 3] < 0)[..., None], -q, q)
    v = q[..., :3]
    s = np.linalg.norm(v, axis=-1)
    angle = 2.0 * np.arctan2(s, q[..., 3])
    # angle / s, with its limit 2 / w at s -> 0
    small = s < 1e-8
    factor = np.where(small, 2.0 / np.maximum(q[..., 3], 1e-300), angle / np.where(small, 1.0, s))
    return v * factor[..., None]


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices of quaternions (x, y, z, w), normalised first: (..., 4) -> (..., 3, 3)."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def matrix_to_quaternion(R: np.ndarray) -> np.ndarray:
    """Unit quaternions (x, y, z, w), w >= 0, of rotations: (..., 3, 3) -> (..., 4).

    Uses the largest of the four diagonal combinations (Shepperd's method) so
    that no branch divides by a small number.
    """
    R = np.asarray(R, dtype=float)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    trace = m00 + m11 + m22
    cand = np.stack([trace, m00, m11, m22], -1)
    k = np.argmax(cand, axis=-1)
    q = np.empty(R.shape[:-2] + (4,))
    # case w largest
    s = np.sqrt(np.maximum(1.0 + cand[..., 0], 0.0)) * 2.0
    sw = np.where(s > 0, s, 1.0)
    qw = np.stack(
        [
            (R[..., 2, 1] - R[..., 1, 2]) / sw,
            (R[..., 0, 2] - R[..., 2, 0]) / sw,
            (R[..., 1, 0] - R[..., 0, 1]) / sw,
            0.25 * s,
        ],
        -1,
    )
    sx = np.sqrt(np.maximum(1.0 + m00 - m11 - m22, 0.0)) * 2.0
    sxs = np.where(sx > 0, sx, 1.0)
    qx = np.stack(
        [
            0.25 * sx,
            (R[..., 0, 1] + R[..., 1, 0]) / sxs,
            (R[..., 0, 2] + R[..., 2, 0]) / sxs,
            (R[..., 2, 1] - R[..., 1, 2]) / sxs,
        ],
        -1,
    )
    sy = np.sqrt(np.maximum(1.0 + m11 - m00 - m22, 0.0)) * 2.0
    sys_ = np.where(sy > 0, sy, 1.0)
    qy = np.stack(
        [
            (R[..., 0, 1] + R[..., 1, 0]) / sys_,
            0.25 * sy,
            (R[..., 1, 2] + R[..., 2, 1]) / sys_,
            (R[..., 0, 2] - R[..., 2, 0]) / sys_,
        ],
        -1,
    )
    sz = np.sqrt(np.maximum(1.0 + m22 - m00 - m11, 0.0)) * 2.0
    szs = np.where(sz > 0, sz, 1.0)
    qz = np.stack(
        [
            (R[..., 0, 2] + R[..., 2, 0]) / szs,
            (R[..., 1, 2] + R[..., 2, 1]) / szs,
            0.25 * sz,
            (R[..., 1, 0] - R[..., 0, 1]) / szs,
        ],
        -1,
    )
    q = np.choose(k[..., None], [qw, qx, qy, qz])
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where((q[..., 3] < 0)[..., None], -q, q)


def two_vector_pair_rotation(
    a: np.ndarray, b: np.ndarray, d: np.ndarray, e: np.ndarray
) -> np.ndarray:
    """R_vv((a, b) -> (d, e)) of thesis eqs. (A.2)-(A.4).

    The rotation maps ``a`` exactly onto ``d`` and the plane of ``(a, b)`` onto
    that of ``(d, e)`` (b onto e when the pairs have the same angle).

    Args:
        a: (..., 3) first source vector.
        b: (..., 3) second source vector, not parallel to ``a``.
        d: (..., 3) first target vector.
        e: (..., 3) second target vector, not parallel to ``d``.

    Returns:
        (..., 3, 3) rotation matrices.
    """
    a, d = normalize(a), normalize(d)
    ba = normalize(b - np.sum(a * b, -1, keepdims=True) * a)
    ed = normalize(e - np.sum(d * e, -1, keepdims=True) * d)
    src = np.stack([a, ba, cross(a, ba)], -1)
    dst = np.stack([d, ed, cross(d, ed)], -1)
    return dst @ np.swapaxes(src, -1, -2)


def minimal_rotation(v_from: np.ndarray, v_to: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit ``v_from`` onto unit ``v_to``: (..., 3) -> (..., 3, 3).

    Its axis is ``v_from x v_to`` and its angle the angle between them; for
    opposite vectors any perpendicular axis is used (every one is minimal).
    """
    v_from, v_to = normalize(v_from), normalize(v_to)
    if v_from.ndim == 1 and v_to.ndim == 1:
        fx, fy, fz = v_from.tolist()
        tx, ty, tz = v_to.tolist()
        ax, ay, az = fy * tz - fz * ty, fz * tx - fx * tz, fx * ty - fy * tx
        s1 = math.sqrt(ax * ax + ay * ay + az * az)
        if s1 > DEGENERATE_NORM:
            axis1 = [ax / s1, ay / s1, az / s1]
        else:
            axis1 = any_perpendicular(v_from).tolist()
        return _axis_angle_matrix_1(axis1, math.atan2(s1, fx * tx + fy * ty + fz * tz))
    axis = cross(v_from, v_to)
    s = np.linalg.norm(axis, axis=-1)
    c = np.sum(v_from * v_to, -1)
    angle = np.arctan2(s, c)
    fallback = any_perpendicular(v_from)
    axis = np.where((s > DEGENERATE_NORM)[..., None], normalize(axis), fallback)
    return axis_angle_matrix(axis, angle)


def angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle (rad, in [0, pi]) between directions: (..., 3) x (..., 3) -> (...).

    Uses ``atan2(|a x b|, a . b)``, accurate for nearly parallel vectors.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    c = cross(a, b)
    return np.arctan2(np.sqrt(np.sum(c * c, axis=-1)), np.sum(a * b, axis=-1))


def rotation_angle(R1: np.ndarray, R2: np.ndarray | None = None) -> np.ndarray:
    """Geodesic angle (rad, in [0, pi]) of ``R1 R2^T`` (or of ``R1``): (..., 3, 3) -> (...).

    Computed from the rotation vector, not from arccos of the trace, so it is
    accurate near 0 and pi.
    """
    R = np.asarray(R1, dtype=float)
    if R2 is not None:
        R = R @ np.swapaxes(np.asarray(R2, dtype=float), -1, -2)
    return np.linalg.norm(matrix_to_rotvec(R), axis=-1)


def pose_distance(
    T1: np.ndarray, T2: np.ndarray, weight: float = 1.0, anchor: np.ndarray | None = None
) -> np.ndarray:
    """Distance between poses: ``weight * angle(R1 R2^T) + |T1 p - T2 p|``.

    ``p`` is ``anchor`` (a point in the body frame, default its origin): the
    translation part measures how far that body point moves. ``weight`` is in
    metres per radian. This is the metric the exact solver's projection
    minimises (thesis Section 3.4.2; see :mod:`cstr.solver.exact`).

    Args:
        T1: (..., 4, 4) poses.
        T2: (..., 4, 4) poses.
        weight: metres per radian of rotation.
        anchor: (3,) body point, or None for the origin.

    Returns:
        (...) distances.
    """
    T1, T2 = np.asarray(T1, dtype=float), np.asarray(T2, dtype=float)
    p = np.zeros(3) if anchor is None else np.asarray(anchor, dtype=float)
    u1 = T1[..., :3, :3] @ p + T1[..., :3, 3]
    u2 = T2[..., :3, :3] @ p + T2[..., :3, 3]
    ang = rotation_angle(T1[..., :3, :3], T2[..., :3, :3])
    return weight * ang + np.linalg.norm(u1 - u2, axis=-1)


def random_rotations(n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` rotations drawn uniformly from SO(3) (unit quaternions): -> (n, 3, 3)."""
    q = rng.normal(size=(n, 4))
    return quaternion_to_matrix(q)


def make_pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Homogeneous poses from rotations and translations: ((..., 3, 3), (..., 3)) -> (..., 4, 4)."""
    R = np.asarray(R, dtype=float)
    t = np.asarray(t, dtype=float)
    shape = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = np.zeros(shape + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T
