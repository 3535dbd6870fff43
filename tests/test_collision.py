"""Collision distances on convex hulls (thesis eq. 2.3, Section 2.5)."""

from __future__ import annotations

import importlib.metadata
import itertools
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin
import pytest
import trimesh

from cstr.solver.errors import InputError, UnknownFrame
from cstr.solver.robot.collision import RobotCollision
from cstr.solver.robot.shapes import Obstacle, mesh_hull, obstacle_geometry


def _erd_file(suffix: str) -> Path:
    """A file of the installed example-robot-data whose path ends with ``suffix``."""
    files = importlib.metadata.files("example-robot-data") or []
    return Path(next(f for f in files if str(f).endswith(suffix)).locate()).resolve()


def _load(urdf_suffix: str) -> tuple[pin.Model, pin.GeometryModel, Path]:
    urdf = _erd_file(urdf_suffix)
    share = urdf.parents[4]  # <share>/example-robot-data/robots/<robot>/urdf/<file>
    model, collision, _ = pin.buildModelsFromUrdf(str(urdf), package_dirs=[str(share)])
    return model, collision, urdf


@pytest.fixture(scope="module")
def ur5():
    return _load("ur_description/urdf/ur5_robot.urdf")


@pytest.fixture(scope="module")
def panda():
    return _load("panda_description/urdf/panda.urdf")


def _pose(R: np.ndarray | None = None, t=(0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.eye(3) if R is None else R
    T[:3, 3] = t
    return T


def _random_q(model: pin.Model, rng: np.random.Generator) -> np.ndarray:
    lo = np.maximum(model.lowerPositionLimit, -np.pi)
    hi = np.minimum(model.upperPositionLimit, np.pi)
    return rng.uniform(lo, hi)


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    Q, R = np.linalg.qr(rng.normal(size=(3, 3)))
    Q = Q * np.sign(np.diag(R))
    return Q if np.linalg.det(Q) > 0 else -Q


def _probe_model(geometry: coal.CollisionGeometry) -> tuple[pin.Model, pin.GeometryModel]:
    """A free-translating probe: q is the position (m) of ``geometry``'s centre in the world."""
    model = pin.Model()
    joint = model.addJoint(0, pin.JointModelTranslation(), pin.SE3.Identity(), "slide")
    model.appendBodyToJoint(joint, pin.Inertia.FromSphere(1.0, 0.1), pin.SE3.Identity())
    frame = model.addBodyFrame("probe", joint, pin.SE3.Identity(), 0)
    geometries = pin.GeometryModel()
    geometries.addGeometryObject(
        pin.GeometryObject("probe", joint, frame, pin.SE3.Identity(), geometry)
    )
    return model, geometries


def _robot_meshes(collision: pin.GeometryModel):
    return [g for g in collision.geometryObjects if isinstance(g.geometry, coal.BVHModelBase)]


# -- hulls ---------------------------------------------------------------------------------


@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_hull_contains_every_mesh_vertex(robot, request):
    _, collision, _ = request.getfixturevalue(robot)
    for go in _robot_meshes(collision):
        hull = mesh_hull(go.meshPath, go.meshScale)
        assert not hull.vertices.flags.writeable
        mesh = trimesh.load(go.meshPath, force="mesh")
        points = np.asarray(mesh.vertices) * go.meshScale
        a, b, c = (hull.vertices[hull.faces[:, k]] for k in range(3))
        normal = np.cross(b - a, c - a)
        normal /= np.linalg.norm(normal, axis=1, keepdims=True)
        centroid = hull.vertices.mean(axis=0)
        # outward faces: the centroid is behind every face plane
        assert np.all(np.einsum("fi,fi->f", normal, centroid - a) < 0)
        height = points @ normal.T - np.einsum("fi,fi->f", normal, a)
        assert height.max() <= 1e-9, go.name
        assert hull.hull_volume >= hull.mesh_volume * (1 - 1e-9)


def test_hull_cache_shares_arrays(ur5):
    _, collision, _ = ur5
    go = _robot_meshes(collision)[0]
    assert mesh_hull(go.meshPath, go.meshScale) is mesh_hull(go.meshPath, 1.0)
    assert mesh_hull(go.meshPath, 2.0).vertices == pytest.approx(
        2.0 * mesh_hull(go.meshPath, 1.0).vertices
    )


def test_hull_distance_bounds_mesh_distance(ur5):
    """For random UR5 configurations, hull distance <= mesh (BVH) distance."""
    model, collision, _ = ur5
    rng = np.random.default_rng(1)
    box = Obstacle("box", "box", (0.3, 0.2, 0.25), _pose(_random_rotation(rng), (0.35, 0.1, 0.3)))
    checker = RobotCollision(model, collision, [box])
    data = model.createData()
    geometry_data = pin.GeometryData(collision)
    box_geometry = obstacle_geometry(box)
    T_box = coal.Transform3s(box.T_world_obstacle[:3, :3], box.T_world_obstacle[:3, 3])
    request, result = coal.DistanceRequest(), coal.DistanceResult()
    row = {a: k for k, (a, _) in enumerate(checker.pairs)}
    compared = 0
    for _ in range(30):
        q = _random_q(model, rng)
        hull = checker.distances(q)
        pin.updateGeometryPlacements(model, data, collision, geometry_data, q)
        for i, go in enumerate(collision.geometryObjects):
            if not isinstance(go.geometry, coal.BVHModelBase):
                continue
            M = geometry_data.oMg[i]
            result.clear()
            mesh_d = coal.distance(
                go.geometry,
                coal.Transform3s(M.rotation, M.translation),
                box_geometry,
                T_box,
                request,
                result,
            )
            if mesh_d <= 1e-6:  # meshes report no penetration depth
                continue
            k = row[go.name]
            assert hull.distance[k] <= mesh_d + 1e-9
            # the witness on the box lies on its surface, at the reported distance from a
            local = box.T_world_obstacle[:3, :3].T @ (hull.point_b[k] - box.T_world_obstacle[:3, 3])
            assert abs(_box_point_distance(local, np.array([0.15, 0.1, 0.125]))) < 1e-9
            gap = hull.point_a[k] - hull.point_b[k]
            assert np.linalg.norm(gap) == pytest.approx(abs(hull.distance[k]), abs=1e-9)
            compared += 1
    assert compared > 100


# -- closed forms --------------------------------------------------------------------------


def test_sphere_sphere_closed_form():
    rng = np.random.default_rng(2)
    model, geometries = _probe_model(coal.Sphere(0.1))
    other = Obstacle("ball", "sphere", (0.25,), _pose(t=(0.3, -0.2, 0.5)))
    checker = RobotCollision(model, geometries, [other])
    centre = other.T_world_obstacle[:3, 3]
    for _ in range(20):
        q = centre + rng.normal(size=3)
        gap = np.linalg.norm(q - centre)
        if gap < 0.4:
            continue
        u = (q - centre) / gap
        d = checker.distances(q)
        assert d.names == (("probe", "ball"),)
        assert d.distance[0] == pytest.approx(gap - 0.35, abs=1e-9)
        assert d.normal[0] == pytest.approx(u, abs=1e-9)
        assert d.point_a[0] == pytest.approx(q - 0.1 * u, abs=1e-9)
        assert d.point_b[0] == pytest.approx(centre + 0.25 * u, abs=1e-9)
        # the probe translates: the gradient is the normal
        assert checker.gradient(q, d)[0] == pytest.approx(u, abs=1e-9)


def test_overlapping_spheres_give_minus_the_depth():
    model, geometries = _probe_model(coal.Sphere(0.2))
    checker = RobotCollision(model, geometries, [Obstacle("ball", "sphere", (0.3,), _pose())])
    q = np.array([0.0, 0.4, 0.0])  # centres 0.4 apart, radii sum 0.5
    d = checker.distances(q)
    assert d.distance[0] == pytest.approx(-0.1, abs=1e-9)
    assert d.normal[0] == pytest.approx([0.0, 1.0, 0.0], abs=1e-9)
    assert d.point_a[0] - d.point_b[0] == pytest.approx(d.distance[0] * d.normal[0], abs=1e-9)
    assert checker.min_distance(q) == pytest.approx(-0.1, abs=1e-9)
    # translating the probe along the normal reduces the depth at unit rate
    assert checker.gradient(q, d)[0] == pytest.approx([0.0, 1.0, 0.0], abs=1e-9)


def test_sphere_inside_a_box_face_region():
    model, geometries = _probe_model(coal.Sphere(0.05))
    checker = RobotCollision(model, geometries, [Obstacle("b", "box", (0.4, 0.4, 0.4), _pose())])
    q = np.array([0.03, -0.02, 0.17])  # centre 0.03 below the +z face, overlap 0.08
    d = checker.distances(q)
    assert d.distance[0] == pytest.approx(-0.08, abs=1e-9)
    assert d.normal[0] == pytest.approx([0.0, 0.0, 1.0], abs=1e-9)
    assert checker.gradient(q, d)[0] == pytest.approx([0.0, 0.0, 1.0], abs=1e-9)


def _box_point_distance(point: np.ndarray, half: np.ndarray) -> float:
    outside = np.abs(point) - half
    if np.all(outside <= 0):
        return float(np.max(outside))
    return float(np.linalg.norm(np.maximum(outside, 0.0)))


def test_box_sphere_closed_form_with_full_side_lengths():
    rng = np.random.default_rng(3)
    model, geometries = _probe_model(coal.Sphere(0.05))
    R = _random_rotation(rng)
    t = np.array([0.2, 0.1, -0.3])
    size = np.array([0.4, 0.6, 0.2])
    checker = RobotCollision(model, geometries, [Obstacle("box", "box", tuple(size), _pose(R, t))])
    for _ in range(30):
        q = t + rng.uniform(-0.6, 0.6, 3)
        local = R.T @ (q - t)
        expected = _box_point_distance(local, size / 2) - 0.05
        if abs(expected) < 1e-3 or expected < 0:
            continue
        assert checker.distances(q).distance[0] == pytest.approx(expected, abs=1e-9)


@pytest.mark.parametrize("shape", ["cylinder", "capsule"])
def test_cylinder_and_capsule_length_is_full_and_centred(shape):
    model, geometries = _probe_model(coal.Sphere(0.01))
    radius, length = 0.1, 0.6
    checker = RobotCollision(
        model, geometries, [Obstacle("rod", shape, (radius, length), _pose(t=(1.0, 0.0, 0.0)))]
    )
    cap = radius if shape == "capsule" else 0.0
    on_axis = checker.distances(np.array([1.0, 0.0, 0.5])).distance[0]
    assert on_axis == pytest.approx(0.5 - length / 2 - cap - 0.01, abs=1e-9)
    below = checker.distances(np.array([1.0, 0.0, -0.5])).distance[0]
    assert below == pytest.approx(on_axis, abs=1e-9)
    side = checker.distances(np.array([1.3, 0.0, 0.1])).distance[0]
    assert side == pytest.approx(0.3 - radius - 0.01, abs=1e-9)


def test_mesh_obstacle_is_its_hull_scaled(tmp_path):
    path = tmp_path / "block.stl"
    trimesh.creation.box(extents=(0.1, 0.2, 0.3)).export(path)
    model, geometries = _probe_model(coal.Sphere(0.05))
    T = _pose(_random_rotation(np.random.default_rng(4)), (0.1, 0.2, 0.3))
    as_mesh = RobotCollision(model, geometries, [Obstacle("m", "mesh", (2.0,), T, path)])
    as_box = RobotCollision(model, geometries, [Obstacle("b", "box", (0.2, 0.4, 0.6), T)])
    rng = np.random.default_rng(5)
    for _ in range(10):
        q = T[:3, 3] + 0.8 * rng.normal(size=3)
        d_box = as_box.distances(q).distance[0]
        if d_box > 1e-3:
            # STL stores float32 vertices: about 1e-8 m of rounding at this size
            assert as_mesh.distances(q).distance[0] == pytest.approx(d_box, abs=1e-7)


def test_bad_obstacles_raise_input_errors(tmp_path):
    model, geometries = _probe_model(coal.Sphere(0.05))
    bad = [
        Obstacle("x", "cone", (1.0,), np.eye(4)),
        Obstacle("x", "box", (1.0, 2.0), np.eye(4)),
        Obstacle("x", "sphere", (-1.0,), np.eye(4)),
        Obstacle("x", "mesh", (1.0,), np.eye(4), tmp_path / "missing.stl"),
        Obstacle("x", "sphere", (1.0,), np.eye(3)),
        Obstacle("probe", "sphere", (1.0,), np.eye(4)),
    ]
    for obstacle in bad:
        with pytest.raises(InputError):
            RobotCollision(model, geometries, [obstacle])
    checker = RobotCollision(model, geometries, [])
    with pytest.raises(InputError):
        checker.distances(np.zeros(2))
    with pytest.raises(UnknownFrame):
        checker.attach("nowhere", coal.Sphere(0.1), np.eye(4), "s")


# -- robots: pairs, gradient, attached shapes ------------------------------------------------


def test_self_pairs_skip_adjacent_bodies_and_srdf_pairs(ur5):
    model, collision, urdf = ur5
    names = [g.name for g in collision.geometryObjects]
    joint = {g.name: g.parentJoint for g in collision.geometryObjects}
    parents = list(model.parents)
    expected = {
        (a, b)
        for a, b in itertools.combinations(names, 2)
        if joint[a] != joint[b] and parents[joint[a]] != joint[b] and parents[joint[b]] != joint[a]
    }
    plain = RobotCollision(model, collision, self_collision=True)
    assert set(plain.pairs) == expected
    srdf = urdf.parents[1] / "srdf" / "ur5.srdf"
    with_srdf = RobotCollision(model, collision, srdf=srdf, self_collision=True)
    assert ("base_link_0", "upper_arm_link_0") in plain.pairs
    assert ("base_link_0", "upper_arm_link_0") not in with_srdf.pairs
    assert ("forearm_link_0", "wrist_3_link_0") not in with_srdf.pairs
    assert set(with_srdf.pairs) < set(plain.pairs)
    assert RobotCollision(model, collision).pairs == ()


def _check_gradient(checker: RobotCollision, model: pin.Model, q: np.ndarray) -> int:
    d = checker.distances(q)
    G = checker.gradient(q, d)
    eps = 1e-6
    numeric = np.empty_like(G)
    for k in range(model.nv):
        dq = np.zeros(model.nv)
        dq[k] = eps
        up, down = checker.distances(q + dq), checker.distances(q - dq)
        numeric[:, k] = (up.distance - down.distance) / (2 * eps)
    keep = d.distance > 1e-3  # unique witness points away from contact
    np.testing.assert_allclose(G[keep], numeric[keep], atol=1e-6)
    return int(keep.sum())


@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_gradient_matches_finite_differences(robot, request):
    model, collision, _ = request.getfixturevalue(robot)
    rng = np.random.default_rng(6)
    box = Obstacle("box", "box", (0.4, 0.3, 0.2), _pose(_random_rotation(rng), (0.4, -0.2, 0.4)))
    checker = RobotCollision(model, collision, [box], self_collision=True)
    checked = sum(_check_gradient(checker, model, _random_q(model, rng)) for _ in range(3))
    assert checked > 30


def test_attached_shape_moves_with_its_frame(ur5):
    model, collision, _ = ur5
    rng = np.random.default_rng(7)
    centre = np.array([0.3, 0.3, 0.6])
    ball = Obstacle("ball", "sphere", (0.1,), _pose(t=centre))
    checker = RobotCollision(model, collision, [ball])
    T_frame_shape = _pose(_random_rotation(rng), (0.0, 0.05, 0.12))
    checker.attach("tool0", coal.Sphere(0.04), T_frame_shape, "grasped")
    assert ("grasped", "ball") in checker.pairs
    row = checker.pairs.index(("grasped", "ball"))
    data = model.createData()
    frame = model.getFrameId("tool0")
    for _ in range(10):
        q = _random_q(model, rng)
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacement(model, data, frame)
        shape_centre = (data.oMf[frame].homogeneous @ T_frame_shape)[:3, 3]
        expected = np.linalg.norm(shape_centre - centre) - 0.14
        assert checker.distances(q).distance[row] == pytest.approx(expected, abs=1e-9)
    _check_gradient(checker, model, _random_q(model, rng))


def test_attached_shape_self_pairs_skip_its_body_and_neighbours(ur5):
    model, collision, _ = ur5
    checker = RobotCollision(model, collision, self_collision=True)
    checker.attach(model.getFrameId("tool0"), coal.Box(0.05, 0.05, 0.1), np.eye(4), "torch")
    partners = {a for a, b in checker.pairs if b == "torch"} | {
        b for a, b in checker.pairs if a == "torch"
    }
    assert "wrist_3_link_0" not in partners and "wrist_2_link_0" not in partners
    assert {"base_link_0", "upper_arm_link_0", "forearm_link_0"} <= partners


def test_cutoff_and_subsets_agree_with_the_full_query(panda):
    model, collision, urdf = panda
    rng = np.random.default_rng(8)
    srdf = urdf.parents[1] / "srdf" / "panda.srdf"
    box = Obstacle("box", "box", (0.3, 0.3, 0.3), _pose(t=(0.5, 0.0, 0.3)))
    checker = RobotCollision(model, collision, [box], srdf=srdf, self_collision=True)
    for _ in range(5):
        q = _random_q(model, rng)
        full = checker.distances(q)
        near = checker.distances(q, cutoff=0.1)
        assert near.names == full.names
        exact = near.exact
        assert np.all(near.distance[~exact] > 0.1)
        assert np.all(near.distance[~exact] <= full.distance[~exact] + 1e-12)
        assert np.all(np.isnan(near.point_a[~exact]))
        np.testing.assert_allclose(near.distance[exact], full.distance[exact], atol=1e-12)
        np.testing.assert_allclose(near.point_a[exact], full.point_a[exact], atol=1e-12)
        assert np.all(full.distance[full.distance <= 0.1] <= 0.1)
        assert np.all(exact[full.distance <= 0.1])
        G = checker.gradient(q, near)
        assert np.all(G[~exact] == 0)
        np.testing.assert_allclose(G[exact], checker.gradient(q, full)[exact], atol=1e-12)
        rows = rng.choice(len(checker.pairs), len(checker.pairs), replace=False)
        part = checker.distances(q, pairs=rows)
        np.testing.assert_allclose(part.point_b, full.point_b[rows], atol=1e-12)
        rows = rng.choice(len(checker.pairs), 5, replace=False)
        part = checker.distances(q, pairs=rows)
        np.testing.assert_allclose(part.distance, full.distance[rows], atol=1e-12)
        assert part.names == tuple(checker.pairs[r] for r in rows)
        assert checker.min_distance(q) == pytest.approx(full.distance.min(), abs=1e-12)


def test_shipped_robots_through_load_robot():
    model_module = pytest.importorskip("cstr.solver.robot.model")
    rng = np.random.default_rng(9)
    box = Obstacle("box", "box", (0.3, 0.3, 0.3), _pose(t=(0.6, 0.0, 0.4)))
    for name in model_module.robot_names():
        robot = model_module.load_robot(name)
        checker = RobotCollision(
            robot.model, robot.collision_model, [box], srdf=robot.srdf, self_collision=True
        )
        assert len(checker.pairs) >= robot.collision_model.ngeoms
        for ratio in checker.volume_ratios.values():
            assert ratio < 3.0, name
        q = rng.uniform(robot.lower, robot.upper)
        d = checker.distances(q)
        assert np.all(np.isfinite(d.distance))
        assert checker.gradient(q, d).shape == (len(checker.pairs), robot.model.nv)


def test_distance_rows_agree_with_distances_and_their_gradient(panda):
    """The solver's one-pass rows: the same distances, the gradient within the cutoff only."""
    model, collision, _ = panda
    rng = np.random.default_rng(21)
    box = Obstacle("box", "box", (0.3, 0.3, 0.3), _pose(t=(0.5, 0.0, 0.3)))
    ball = Obstacle("ball", "sphere", (0.05,), _pose(t=(0.3, 0.3, 0.6)))
    checker = RobotCollision(model, collision, [box, ball])
    for _ in range(5):
        q = _random_q(model, rng)
        full = checker.distances(q)
        G_full = checker.gradient(q, full)
        d, G, exact = checker.distance_rows(q)
        # coal's GJK starts from the last query's guess: equal within its tolerance
        np.testing.assert_allclose(d, full.distance, atol=1e-9)
        np.testing.assert_allclose(G, G_full, atol=1e-7)
        assert exact.all()
        cutoff = float(np.median(full.distance))
        d, G, exact = checker.distance_rows(q, cutoff)
        np.testing.assert_allclose(d, full.distance, atol=1e-9)
        np.testing.assert_array_equal(exact, full.distance <= cutoff)
        np.testing.assert_allclose(G[exact], G_full[exact], atol=1e-7)
        assert np.all(G[~exact] == 0.0)
        # and the finite differences of the distances, independently
        eps, k = 1e-6, int(np.argmin(full.distance))
        for j in range(model.nv):
            dq = np.zeros(model.nv)
            dq[j] = eps
            slope = checker.distances(q + dq).distance[k] - checker.distances(q - dq).distance[k]
            assert G[k, j] == pytest.approx(slope / (2 * eps), abs=1e-5)


def test_collision_term_keeps_earlier_configurations_until_the_obstacles_move(ur5):
    """The solver's collision rows: cached per configuration, dropped by forget()."""
    from cstr.solver.robot.joint_rows import CollisionTerm

    model, collision, _ = ur5
    rng = np.random.default_rng(22)
    ball = Obstacle("ball", "sphere", (0.1,), _pose(t=(0.4, 0.1, 0.4)))
    checker = RobotCollision(model, collision, [ball])
    term = CollisionTerm(checker, 0.03, "clear", slice(0, model.nv), model.nv)
    term.remember, term.cutoff = True, 0.2
    qs = [_random_q(model, rng) for _ in range(3)]
    first = [term.value(q).copy() for q in qs]
    for q, d in zip(qs, first, strict=True):
        np.testing.assert_array_equal(term.value(q), d)  # kept
        np.testing.assert_allclose(d, checker.distances(q).distance, atol=1e-9)
        least, pair = term.closest(q)
        assert least == pytest.approx(checker.min_distance(q), abs=1e-9)
        assert pair == checker.pairs[int(np.argmin(d))]
    T = _pose(t=(0.4, 0.1, 0.2))
    checker.move_obstacle("ball", T)
    term.forget()
    moved = term.value(qs[0])
    np.testing.assert_allclose(moved, checker.distances(qs[0]).distance, atol=1e-9)
    assert not np.allclose(moved, first[0])
    J = term.jacobian(qs[0])
    assert not J.flags.writeable
    assert np.all(J[moved > 0.2] == 0.0)
