"""The exact solver's float (single-pose) kernels against the batched numpy code they mirror."""

from __future__ import annotations

import numpy as np
import pytest

from cstr.solver.affine import AffineAccumulator, affine_rows
from cstr.solver.geometry import vec3 as v3
from cstr.solver.geometry.rotations import normalize, perpendicular_basis, random_rotations
from cstr.solver.manifolds.bounded import Polytope

SEEDS = range(10)


@pytest.mark.parametrize("seed", SEEDS)
def test_float_perpendicular_basis_is_the_numpy_one(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = rng.normal(size=3) * rng.uniform(0.1, 3.0)
    p1, p2 = v3.perpendicular_basis(v3.vec(n))
    q1, q2 = perpendicular_basis(n)
    np.testing.assert_allclose(p1, q1, atol=1e-15)
    np.testing.assert_allclose(p2, q2, atol=1e-15)


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("kind", ["point", "line", "plane"])
def test_affine_rows_describe_the_set(seed: int, kind: str) -> None:
    """Rows are orthonormal, hold at the set's point and vanish along its free directions."""
    rng = np.random.default_rng(seed)
    p, a = rng.normal(size=3), normalize(rng.normal(size=3))
    rows = affine_rows(kind, p, None if kind == "point" else a)
    N = np.array([n for n, _ in rows])
    v = np.array([c for _, c in rows])
    assert len(rows) == {"point": 3, "line": 2, "plane": 1}[kind]
    np.testing.assert_allclose(N @ N.T, np.eye(len(rows)), atol=1e-12)
    np.testing.assert_allclose(N @ p, v, atol=1e-12)
    if kind == "line":
        np.testing.assert_allclose(N @ a, 0.0, atol=1e-12)
    if kind == "plane":
        np.testing.assert_allclose(N[0], a, atol=1e-15)
    # float triples give the same rows as arrays
    same = affine_rows(kind, v3.vec(p), None if kind == "point" else v3.vec(a))
    assert same == rows


@pytest.mark.parametrize("seed", SEEDS)
def test_accumulator_of_a_point_checks_further_equations(seed: int) -> None:
    """Once the intersection is a point, a further equation is redundant or contradicts."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=3)
    acc = AffineAccumulator()
    assert acc.add(affine_rows("point", x, None), "p")[0] == "reduced"
    n = normalize(rng.normal(size=3))
    assert acc.add([(v3.vec(n), float(n @ x))], "on")[0] == "redundant"
    assert acc.add([(v3.vec(n), float(n @ x) + 1e-3)], "off") == ("contradicts", "p")
    np.testing.assert_allclose(acc.point(), x, atol=1e-12)


@pytest.mark.parametrize("seed", SEEDS)
def test_polytope_from_floats_equals_polytope_from_arrays(seed: int) -> None:
    rng = np.random.default_rng(seed)
    E = np.stack(perpendicular_basis(normalize(rng.normal(size=3))))[:1]
    N = normalize(random_rotations(1, rng)[0] + 0.3 * rng.normal(size=(3, 3)))[:2]
    p = rng.normal(size=3)
    lo = rng.uniform(-1.0, 0.0, 2)
    hi = lo + rng.uniform(0.1, 1.0, 2)
    a = Polytope(E, p, N, lo, hi)
    floats = ([v3.vec(e) for e in E], v3.vec(p), [v3.vec(n) for n in N], lo.tolist(), hi.tolist())
    b = Polytope(*floats)
    c = Polytope.of_floats(*floats)
    for name in ("E", "N", "lo", "hi", "p"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        np.testing.assert_array_equal(getattr(a, name), getattr(c, name))
        assert not getattr(b, name).flags.writeable
    assert (c.dof, c.name, c.info()) == (a.dof, a.name, a.info())
    u = rng.normal(size=(50, 3))
    np.testing.assert_array_equal(a.project(u), b.project(u))
    v = rng.normal(size=3)
    moved = b.shifted(v)
    np.testing.assert_allclose(moved.project(u + v), b.project(u) + v, atol=1e-12)
    assert a.info() == b.info()


@pytest.mark.parametrize("seed", SEEDS)
def test_float_feature_transform_is_transformed(seed: int) -> None:
    from cstr.solver.exact import _moved
    from cstr.solver.geometry.features import feature
    from cstr.solver.geometry.rotations import make_pose

    rng = np.random.default_rng(seed)
    T = make_pose(random_rotations(1, rng)[0], rng.normal(size=3))
    feats = [
        feature("point", rng.normal(size=3)),
        feature("line", rng.normal(size=3), rng.normal(size=3)),
        feature("cylinder", rng.normal(size=3), rng.normal(size=3), radius=0.2, height=0.1),
        feature("frame", transformation=make_pose(random_rotations(1, rng)[0], rng.normal(size=3))),
    ]
    for f in feats:
        want, got = f.transformed(T), _moved(f, T.tolist())
        assert (got.kind, got.radius, got.height) == (want.kind, want.radius, want.height)
        for name in ("point", "axis", "rotation"):
            a, b = getattr(want, name), getattr(got, name)
            assert (a is None) == (b is None)
            if a is not None:
                np.testing.assert_allclose(b, a, atol=1e-14)
        assert _moved(f, np.eye(4).tolist()) is f


@pytest.mark.parametrize("seed", SEEDS)
def test_lazy_manifold_arrays_match_their_floats(seed: int) -> None:
    """Point/Line/Plane/Circle/Sphere/Cylinder build their arrays on first use, read-only."""
    from cstr.solver.manifolds.translation import R3, Circle, Cylinder, Line, Plane, Point, Sphere

    rng = np.random.default_rng(seed)
    p, a = rng.normal(size=3), rng.normal(size=3)
    ms = [
        Point(p),
        Line(p, a),
        Plane(p, a),
        Circle(p, a, 0.3),
        Sphere(p, 0.4),
        Cylinder(p, a, 0.2, 0.5),
        R3(p),
    ]
    u = rng.normal(size=(20, 3))
    for m in ms:
        for name in ("p", "a", "n", "origin"):
            if f"_{name}" in vars(m):
                arr = getattr(m, name)
                assert not arr.flags.writeable
                np.testing.assert_array_equal(arr, getattr(m, f"_{name}"))
                assert getattr(m, name) is arr  # kept after the first use
        for x in u[:5]:
            np.testing.assert_allclose(m.project_point(v3.vec(x)), m.project(x), atol=1e-12)
        np.testing.assert_allclose(m.project(u), [m.project(x) for x in u], atol=1e-12)
    assert Plane(p, a).params()["normal"] == normalize(a).tolist()


@pytest.mark.parametrize("seed", SEEDS)
def test_rotation_manifolds_from_floats_project_like_the_batch(seed: int) -> None:
    """OneParallel/OneAngle/OneAngleMinMax: one rotation (float path) equals the batched one."""
    from cstr.solver.manifolds.rotation import OneAngle, OneAngleMinMax, OneParallel

    rng = np.random.default_rng(seed)
    w, b = rng.normal(size=(2, 3))
    R = random_rotations(6, rng)
    for m in (OneParallel(w, b), OneAngle(w, b, 0.7), OneAngleMinMax(v3.vec(w), b, 0.3, 0.9)):
        np.testing.assert_array_equal(m.w, normalize(w))
        np.testing.assert_array_equal(m.b, normalize(b))
        assert not m.w.flags.writeable
        batch = m.project(R)
        for Ri, Pi in zip(R, batch, strict=True):
            np.testing.assert_allclose(m.project(Ri), Pi, atol=1e-12)


@pytest.mark.parametrize("seed", SEEDS)
def test_float_two_vector_pair_rotation_maps_the_pairs(seed: int) -> None:
    rng = np.random.default_rng(seed)
    a, b = normalize(rng.normal(size=(2, 3)))
    R_true = random_rotations(1, rng)[0]
    R = v3.two_vector_pair_rotation(v3.vec(a), v3.vec(b), v3.vec(R_true @ a), v3.vec(R_true @ b))
    np.testing.assert_allclose(R, R_true, atol=1e-12)
