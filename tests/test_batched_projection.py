"""Batched projections of the bounded and angle-set manifolds against independent references.

The batched ``project`` of Polytope, CylinderIntersection and AngleSet evaluates every
candidate as arrays (issue 3, Table 2.5: the closest candidate to the input). Here each is
compared with a per-input computation written independently (active-set enumeration by
least squares, circle crossings by the textbook formula, dense members of a TwoAngle
curve, scipy SLSQP on the same geodesic distance), on seeded random inputs and on the
edge cases: inputs inside, on faces, at vertices, far away, antipodal rotations.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.optimize import minimize

from cstr.solver.geometry.rotations import (
    angle_between,
    matrix_to_rotvec,
    normalize,
    perpendicular_basis,
    random_rotations,
    rotation_angle,
    rotvec_to_matrix,
)
from cstr.solver.manifolds.angles import AngleSet
from cstr.solver.manifolds.bounded import CylinderIntersection, Polytope

# --- Polytope ------------------------------------------------------------------------------


def _polytope_reference(E, p, N, lo, hi, q):
    """Nearest point of {E x = E p, lo <= N x <= hi} to q: every active set by least squares."""
    best, best_d = None, np.inf
    faces = [(i, s) for i in range(len(N)) for s in (0, 1)]
    for size in range(0, len(N) + 1):
        for combo in itertools.combinations(faces, size):
            if len({i for i, _ in combo}) < size:
                continue
            b = [hi[i] if s else lo[i] for i, s in combo]
            if not np.all(np.isfinite(b)):
                continue
            A = np.vstack([E, N[[i for i, _ in combo]]]) if size else E
            c = np.concatenate([E @ p, b]) if size else E @ p
            if len(A) and np.linalg.matrix_rank(A) < len(A):
                continue
            x = q - A.T @ np.linalg.solve(A @ A.T, A @ q - c) if len(A) else q.copy()
            v = N @ x
            if np.all(v >= lo - 1e-9) and np.all(v <= hi + 1e-9):
                d = np.linalg.norm(x - q)
                if d < best_d - 1e-15:
                    best, best_d = x, d
    return best


def _oblique(rng):
    N = normalize(random_rotations(1, rng)[0] + 0.5 * rng.normal(size=(3, 3)))
    while abs(np.linalg.det(N)) < 0.3:
        N = normalize(random_rotations(1, rng)[0] + 0.5 * rng.normal(size=(3, 3)))
    lo = rng.uniform(-0.5, 0.0, 3)
    return N, lo, lo + rng.uniform(0.1, 0.8, 3)


@pytest.mark.parametrize("seed", range(4))
def test_polytope_projection_matches_the_active_set_enumeration(seed: int) -> None:
    rng = np.random.default_rng(seed)
    p = rng.normal(size=3) * 0.3
    N, lo, hi = _oblique(rng)
    a = normalize(rng.normal(size=3))
    none = np.zeros((0, 3))
    cases = [
        (none, N, lo, hi),  # parallelepiped
        (none, N[:2], lo[:2], hi[:2]),  # infinite parallelepiped
        (a[None], N[:2], lo[:2], hi[:2]),  # parallelogram in a plane
        (np.stack(perpendicular_basis(a)), N[:1], lo[:1], hi[:1]),  # segment
    ]
    for E, Ns, los, his in cases:
        m = Polytope(E, p, Ns, los, his)
        u = rng.normal(size=(60, 3)) * 1.5
        if len(Ns) == 3:  # vertices, points on faces and just outside a vertex
            V = np.linalg.solve(
                Ns, np.array(list(itertools.product(*zip(los, his, strict=True)))).T
            ).T
            face = np.linalg.solve(Ns, np.array([los[0], (los[1] + his[1]) / 2, his[2]]))
            u = np.vstack([u, V, V + 0.3 * rng.normal(size=V.shape), face])
        proj = m.project(u)
        for q, x in zip(u, proj, strict=True):
            ref = _polytope_reference(E, m.p, Ns, los, his, q)
            np.testing.assert_allclose(x, ref, atol=1e-9, err_msg=m.name)
        np.testing.assert_allclose(m.project(proj), proj, atol=1e-12)


def test_polytope_points_inside_and_on_faces_stay_put() -> None:
    rng = np.random.default_rng(11)
    N, lo, hi = _oblique(rng)
    m = Polytope(np.zeros((0, 3)), np.zeros(3), N, lo, hi)
    inside = np.linalg.solve(N, rng.uniform(lo, hi, size=(200, 3)).T).T
    on_face = np.linalg.solve(
        N, np.c_[np.full(50, hi[0]), rng.uniform(lo[1:], hi[1:], (50, 2))].T
    ).T
    vertices = np.linalg.solve(N, np.array(list(itertools.product(*zip(lo, hi, strict=True)))).T).T
    for pts in (inside, on_face, vertices):
        np.testing.assert_array_equal(m.project(pts), pts)


# --- CylinderIntersection ------------------------------------------------------------------


def _annuli_reference(c2, r_min, r_max, q):
    """Nearest point of an intersection of annuli (2-D) to q by a per-point enumeration."""

    def inside(x):
        d = np.linalg.norm(x - c2, axis=1)
        return np.all((d >= r_min - 1e-9) & (d <= r_max + 1e-9))

    if inside(q):
        return q
    circles = [
        (c, r)
        for c, lo, hi in zip(c2, r_min, r_max, strict=True)
        for r in (lo, hi)
        if 0 < r < np.inf
    ]
    cands = []
    for c, r in circles:
        d = q - c
        cands.append(c + r * (d / np.linalg.norm(d) if np.linalg.norm(d) > 0 else [1.0, 0.0]))
    for (c1, r1), (c2_, r2) in itertools.combinations(circles, 2):
        d = np.linalg.norm(c2_ - c1)
        if d == 0 or d > r1 + r2 or d < abs(r1 - r2):
            continue
        x = (d**2 + r1**2 - r2**2) / (2 * d)
        h = np.sqrt(max(r1**2 - x**2, 0.0))
        e = (c2_ - c1) / d
        f = np.array([-e[1], e[0]])
        cands += [c1 + x * e + h * f, c1 + x * e - h * f]
    ok = [x for x in cands if inside(x)]
    return min(ok, key=lambda x: np.linalg.norm(x - q))


@pytest.mark.parametrize("seed", range(4))
def test_cylinder_intersection_matches_the_per_point_enumeration(seed: int) -> None:
    rng = np.random.default_rng(seed)
    a = normalize(rng.normal(size=3))
    e1, e2 = perpendicular_basis(a)
    xy = rng.normal(size=(3, 2)) * 0.08
    centres = xy[:, :1] * e1 + xy[:, 1:] * e2 + rng.normal() * a
    r_min = np.array([0.05, 0.1, 0.0])
    r_max = np.array([0.4, 0.45, 0.35])
    m = CylinderIntersection(a, centres, r_min, r_max, -0.2, 0.3)
    u = rng.normal(size=(300, 3)) * 0.4
    u[:5] = centres[[0, 1, 2, 0, 1]] + 0.5 * a  # on the axes
    proj = m.project(u)
    for k, (q, x) in enumerate(zip(u, proj, strict=True)):
        q2 = np.array([q @ e1, q @ e2])
        ref2 = _annuli_reference(xy, r_min, r_max, q2)
        ref = ref2[0] * e1 + ref2[1] * e2 + np.clip(q @ a, -0.2, 0.3) * a
        r = np.linalg.norm(np.array([x @ e1, x @ e2]) - xy, axis=1)
        assert (
            np.all((r >= r_min - 1e-9) & (r <= r_max + 1e-9))
            and -0.2 - 1e-12 <= x @ a <= 0.3 + 1e-12
        )
        assert abs(np.linalg.norm(x - q) - np.linalg.norm(ref - q)) <= 1e-9
        if k >= 5:  # on an axis every point of the inner circle is as near: ties
            np.testing.assert_allclose(x, ref, atol=1e-9)
    inside = m.sample(200, rng)
    np.testing.assert_allclose(m.project(inside), inside, atol=1e-12)


# --- AngleSet ------------------------------------------------------------------------------


def _parts(rng, kind: str):
    w, b = normalize(rng.normal(size=(3, 3))), normalize(rng.normal(size=(3, 3)))
    R_true = random_rotations(1, rng)[0]
    t = [float(angle_between(w[i], R_true @ b[i])) for i in range(3)]
    if kind == "TwoAngle":
        return [(w[i], b[i], t[i], t[i]) for i in range(2)], R_true
    if kind == "ThreeAngle":
        return [(w[i], b[i], t[i], t[i]) for i in range(3)], R_true
    if kind == "TwoAngleMinMax":
        return [
            (w[i], b[i], max(t[i] - 0.2, 0.0), min(t[i] + 0.2, np.pi)) for i in range(2)
        ], R_true
    return [  # ThreeAngleMinMax with one equality
        (w[0], b[0], t[0], t[0]),
        (w[1], b[1], max(t[1] - 0.3, 0.0), min(t[1] + 0.3, np.pi)),
        (w[2], b[2], max(t[2] - 0.3, 0.0), min(t[2] + 0.3, np.pi)),
    ], R_true


def _angles(parts, R):
    return np.stack([angle_between(w, R @ b) for w, b, _, _ in parts], -1)


def _feasible(parts, R, tol=1e-9):
    a = _angles(parts, R)
    lo = np.array([p[2] for p in parts])
    hi = np.array([p[3] for p in parts])
    return np.all((a >= lo - tol) & (a <= hi + tol), axis=-1)


def _slsqp_nearest(parts, Q, start):
    """Local minimum of the geodesic distance to Q over the set, from ``start`` (scipy)."""

    def rot(v):
        return rotvec_to_matrix(v) @ Q

    cons = []
    for w, b, lo, hi in parts:
        cons.append(
            {"type": "ineq", "fun": lambda v, w=w, b=b, lo=lo: angle_between(w, rot(v) @ b) - lo}
        )
        cons.append(
            {"type": "ineq", "fun": lambda v, w=w, b=b, hi=hi: hi - angle_between(w, rot(v) @ b)}
        )
    v0 = matrix_to_rotvec(start @ Q.T)
    res = minimize(
        lambda v: v @ v,
        v0,
        constraints=cons,
        method="SLSQP",
        options={"ftol": 1e-14, "maxiter": 200},
    )
    R = rot(res.x)
    return R if _feasible(parts, R, 1e-8) else None


def _edge_inputs(rng, parts, R_true, m):
    """Inside, on the boundary, antipodal to a member, and random rotations."""
    member = m.project(random_rotations(6, rng))
    flip = rotvec_to_matrix(np.pi * normalize(rng.normal(size=(6, 3))))
    return np.concatenate(
        [
            random_rotations(40, rng),
            member,  # inside / on the set
            flip @ member,  # antipodal: half a turn from a member
            np.stack(
                [
                    rotvec_to_matrix(np.pi * normalize(np.cross(parts[0][0], R_true @ parts[0][1])))
                    @ R_true
                ]
            ),
        ]
    )


@pytest.mark.parametrize("kind", ["TwoAngle", "TwoAngleMinMax", "ThreeAngle", "ThreeAngleMinMax"])
@pytest.mark.parametrize("seed", [0, 1])
def test_angle_set_projection_is_feasible_and_beats_local_optimisers(kind: str, seed: int) -> None:
    rng = np.random.default_rng(seed)
    parts, R_true = _parts(rng, kind)
    m = AngleSet(parts)
    Q = _edge_inputs(rng, parts, R_true, m)
    P = m.project(Q)
    assert np.all(_feasible(parts, P)), kind
    np.testing.assert_allclose(m.project(P), P, atol=1e-12)  # idempotent; inside unchanged
    inside = _feasible(parts, Q, 1e-9)
    np.testing.assert_array_equal(P[inside], Q[inside])
    d = rotation_angle(P, Q)
    assert np.all(d <= rotation_angle(R_true, Q) + 1e-12)  # R_true is a member
    # scipy SLSQP on the same distance, from our answer and from two other members
    starts = m.project(random_rotations(2, rng))
    for k in range(0, len(Q), 4):
        for start in (P[k], *starts):
            R = _slsqp_nearest(parts, Q[k], start)
            if R is not None:
                assert d[k] <= rotation_angle(R, Q[k]) + 1e-7, (kind, k)


def _two_angle_dense(parts, n=8000):
    """Dense members of a TwoAngle set: R b1 round its cone, then the closed-form turns
    about R b1 that give the second angle (the rotation about c is A + B cos + C sin)."""
    (w1, b1, t1, _), (w2, b2, t2, _) = parts
    k0 = normalize(np.cross(w1, [0.2, 0.7, -0.4]))
    psi = np.linspace(-np.pi, np.pi, n, endpoint=False)
    c = rotvec_to_matrix(psi[:, None] * w1) @ (rotvec_to_matrix(t1 * k0) @ w1)  # (n, 3)
    ax = np.cross(b1, c)
    R0 = rotvec_to_matrix(normalize(ax) * np.arctan2(np.linalg.norm(ax, axis=1), c @ b1)[:, None])
    v = R0 @ b2
    cv = np.sum(c * v, axis=1)
    vp = v - cv[:, None] * c
    A, B, C = (c @ w2) * cv, vp @ w2, np.cross(c, vp) @ w2
    x = (np.cos(t2) - A) / np.hypot(B, C)
    ok = np.abs(x) <= 1
    out = [
        rotvec_to_matrix(phi[ok, None] * c[ok]) @ R0[ok]
        for phi in (
            np.arctan2(C, B) + np.arccos(np.clip(x, -1, 1)),
            np.arctan2(C, B) - np.arccos(np.clip(x, -1, 1)),
        )
    ]
    return np.concatenate(out)


def test_two_angle_projection_is_nearest_against_dense_members() -> None:
    rng = np.random.default_rng(5)
    parts, _ = _parts(rng, "TwoAngle")
    m = AngleSet(parts)
    members = _two_angle_dense(parts)
    antipodal = rotvec_to_matrix(np.pi * normalize(rng.normal(size=(10, 3))))
    Q = np.concatenate(
        [random_rotations(150, rng), antipodal @ members[rng.choice(len(members), 10)]]
    )
    d = rotation_angle(m.project(Q), Q)
    nearest = np.argmax(Q.reshape(-1, 9) @ members.reshape(-1, 9).T, axis=1)  # max trace
    d_dense = rotation_angle(Q, members[nearest])
    assert np.all(d <= d_dense + 1e-9)
    assert np.all(d >= d_dense - 2e-3)  # the dense members are close to the curve
