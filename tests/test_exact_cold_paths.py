"""The exact solver's float paths give the parts and manifolds of the general path.

The cold solve builds plane-plane and direction-only constraints straight from
floats, and combines slab-only translation parts from their shifted bounds;
these tests compare each with the catalogue's decomposition and the general
combination, for random poses of the fixed object.
"""

from __future__ import annotations

import numpy as np
import pytest
from exact_tasks import assert_parts_match, bundled_problem, random_pose

from cstr.solver import exact
from cstr.solver.combination import combine_slabs, combine_translations
from cstr.solver.constraints import decompose
from cstr.solver.geometry.rotations import random_rotations


@pytest.mark.parametrize("name", ["tray_grasp.json", "woodworking_panel.json"])
def test_plane_pair_parts_are_the_decomposition(name: str) -> None:
    rng = np.random.default_rng(7)
    for spec in bundled_problem(name).constraints:
        for _ in range(5):
            T = random_pose(rng)
            rot, rot_owner, terms, term_owner, rows, qs = [], [], [], [], [], []
            exact._plane_pair(spec, T.tolist(), rot, rot_owner, terms, term_owner, rows, qs)
            ref = decompose(spec, spec.fixed.transformed(T), spec.constrained)
            assert len(ref.rotation) == 1
            assert_parts_match(rot, terms, rows, qs, ref, rng)
            assert rot_owner == term_owner == [spec.index]


def test_direction_parts_are_the_decomposition() -> None:
    rng = np.random.default_rng(8)
    problem = bundled_problem("cylinder_grasp.json")
    for _ in range(5):
        T = random_pose(rng)
        poses = {0: T}
        k = exact._compile(1, problem.constraints, poses)
        rot = [p.item for p in k.rot_parts]
        ref = []
        for spec in problem.constraints:
            for p in decompose(spec, spec.fixed.transformed(T), spec.constrained).rotation:
                ref.append((p.v_fixed, p.v_constrained, p.lo, p.hi))
        assert len(rot) == len(ref)
        for (w, b, lo, hi), (w2, b2, lo2, hi2) in zip(rot, ref, strict=True):
            np.testing.assert_allclose(w, w2, atol=1e-12)
            np.testing.assert_allclose(b, b2, atol=1e-12)
            assert (lo, hi) == (lo2, hi2)


def test_slab_combination_is_the_general_one() -> None:
    rng = np.random.default_rng(9)
    problem = bundled_problem("tray_grasp.json")
    for _ in range(5):
        k = exact._compile(1, problem.constraints, {0: random_pose(rng)})
        assert exact._all_slabs(k.terms)
        R = random_rotations(1, rng)[0]
        r_minus_q = [tuple(k.anchor - t.item.part.q) for t in k.terms]
        fast, fast_red = combine_slabs(exact._shifted_slabs(R, k.terms, r_minus_q), k.terms)
        ref, ref_red = combine_translations(k.translation_parts(R))
        assert fast_red == ref_red
        assert fast.name == ref.name == "Box"
        x = rng.normal(size=(50, 3))
        np.testing.assert_allclose(fast.project(x), ref.project(x), atol=1e-12)
