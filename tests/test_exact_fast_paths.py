"""The exact solver's float shortcuts give what the general path gives.

Axis-coincident and point-on-line/plane constraints are separated in floats,
affine translation parts are combined from their shifted equations, and the
solved rotation is projected as nested lists; each is compared here with the
catalogue's decomposition, the general combination or the manifold's own
projection, for random poses of the fixed object.
"""

from __future__ import annotations

import numpy as np
import pytest
from exact_tasks import assert_parts_match, bundled_problem, random_pose

from cstr.solver import exact
from cstr.solver.bench.scenarios import TABLE_4_5_FILES, TASKS_DIR, random_starts
from cstr.solver.combination import Tagged, combine_affine, combine_translations
from cstr.solver.constraints import DECOMPOSITIONS, decompose
from cstr.solver.errors import InconsistentConstraints
from cstr.solver.geometry import vec3 as v3
from cstr.solver.geometry.rotations import random_rotations, two_vector_pair_rotation
from cstr.solver.manifolds.rotation import SO3, FixedRotation, OneAngle, OneParallel
from cstr.solver.manifolds.translation import Plane


def _float_specs():
    specs = [s for s in bundled_problem("assembly.json").constraints if s.type == "concentric"]
    specs += list(bundled_problem("cylinder_grasp.json").constraints[:2])  # line_point, plane_point
    plane_point = specs[-1]
    specs.append(plane_point._replace(type="distance", value=0.03))
    specs.append(plane_point._replace(type="distance", lower=-0.02, upper=0.05))
    return specs


@pytest.mark.parametrize("spec", _float_specs(), ids=lambda s: f"{s.geometries}-{s.type}")
def test_float_parts_are_the_decomposition(spec) -> None:
    rng = np.random.default_rng(11)
    rule = DECOMPOSITIONS[(spec.geometries, spec.type)]
    for _ in range(5):
        T = random_pose(rng)
        rot, rot_owner, terms, term_owner, rows, qs = [], [], [], [], [], []
        exact._float_part(spec, rule, T.tolist(), rot, rot_owner, terms, term_owner, rows, qs)
        ref = decompose(spec, spec.fixed.transformed(T), spec.constrained)
        assert_parts_match(rot, terms, rows, qs, ref, rng)
        assert set(rot_owner) <= {spec.index} and term_owner == [spec.index]


@pytest.mark.parametrize(
    "name", ["assembly.json", "cylinder_grasp.json", "woodworking_panel.json", "gearbox.json"]
)
def test_affine_combination_is_the_general_one(name: str) -> None:
    rng = np.random.default_rng(12)
    problem = bundled_problem(name)
    oid, specs = exact.solve_order(problem)[0]
    for _ in range(5):
        poses = {problem.fixed_id: random_pose(rng)}
        k = exact._compile(oid, specs, poses)
        affine = exact._affine_rows(k.terms)
        assert affine is not None
        R = k.rotation.project(random_rotations(1, rng)[0])
        r_minus_q = [tuple(k.anchor - t.item.part.q) for t in k.terms]
        fast, fast_red = combine_affine(
            exact._shifted_rows(R, affine, r_minus_q), k.terms, exact._shape_name
        )
        ref, ref_red = combine_translations(k.translation_parts(R))
        assert fast_red == ref_red
        assert fast.name == ref.name
        x = rng.normal(size=(50, 3))
        np.testing.assert_allclose(fast.project(x), ref.project(x), atol=1e-12)


def test_affine_combination_names_contradicting_parts() -> None:
    n = (0.0, 0.0, 1.0)
    parts = [Tagged(Plane((0, 0, 0.1), n), "low"), Tagged(Plane((0, 0, 0.3), n), "high")]
    rows = [[(n, 0.1)], [(n, 0.3)]]
    with pytest.raises(InconsistentConstraints) as err:
        combine_affine(rows, parts)
    assert "low" in str(err.value) and "high" in str(err.value)
    _, redundant = combine_affine([[(n, 0.1)], [(n, 0.1)]], parts)
    assert redundant == {1}


def test_rotation_rows_are_the_projection() -> None:
    rng = np.random.default_rng(13)
    w, b = v3.vec(rng.normal(size=3)), v3.vec(rng.normal(size=3))
    manifolds = [
        SO3(),
        OneParallel(w, b),
        OneAngle(w, b, 0.7),
        FixedRotation(random_rotations(1, rng)[0]),
    ]
    for m in manifolds:
        for _ in range(5):
            T = random_pose(rng)
            rows = exact._project_rows(m, T, T.tolist())
            assert rows == m.project(T[:3, :3]).tolist()  # the same floats


def test_fixed_rotation_rows() -> None:
    rng = np.random.default_rng(14)
    a, b, d, e = (v3.vec(x) for x in rng.normal(size=(4, 3)))
    rows = v3.two_vector_pair_rows(a, b, d, e)
    R = two_vector_pair_rotation(np.array(a), np.array(b), np.array(d), np.array(e))
    np.testing.assert_allclose(np.array(rows), R, atol=1e-12)
    assert np.array_equal(v3.two_vector_pair_rotation(a, b, d, e), np.array(rows))
    m = FixedRotation.of_rows(rows)
    ref = FixedRotation(np.array(rows))
    assert np.array_equal(m.R, ref.R) and m.rows == ref.rows and m.params() == ref.params()
    assert not m.R.flags.writeable


def test_reuse_keeps_only_objects_on_settled_ones() -> None:
    """Table 4.5 F: objects on a tray that keeps free DoF are combined afresh, same results."""
    problems = random_starts(TASKS_DIR / TABLE_4_5_FILES["F"], 4, seed=3)
    exact._CACHE.clear()
    for p in problems:
        cold, warm = exact.solve(p, reuse=False), exact.solve(p)
        for a, b in zip(cold.objects, warm.objects, strict=True):
            assert np.array_equal(a.T_world_object, b.T_world_object)
        assert [c.residual for c in cold.constraints] == [c.residual for c in warm.constraints]
    # the tray (placed on the fixed hand) is kept once; the objects on it never
    assert len(exact._CACHE) == 1
