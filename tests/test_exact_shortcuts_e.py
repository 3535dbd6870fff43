"""Shortcuts of the tray grasp's cold path (Table 4.5 E) against the general path.

Two parallel pairs go straight to TwoParallel in ``combine_rotations``
(compared with folding a OneParallel and adding the second pair), and a
three-slab Polytope shares one Gram matrix between its name and its
orthogonality test (compared with numpy).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cstr.solver import combination as comb
from cstr.solver.combination import Tagged, combine_rotations
from cstr.solver.errors import InconsistentConstraints
from cstr.solver.geometry.rotations import random_rotations
from cstr.solver.manifolds.bounded import Polytope
from cstr.solver.manifolds.rotation import FixedRotation, OneParallel


def _unit(rng: np.random.Generator) -> tuple[float, float, float]:
    v = rng.normal(size=3)
    x, y, z = (v / np.linalg.norm(v)).tolist()
    return (x, y, z)


def _general(first: Tagged, second: Tagged) -> list[list[float]]:
    """Fold as the general path does: OneParallel from the first, then add the second."""
    (w1, b1, lo1, _), n1 = first
    (w, b, lo, _), n2 = second
    if lo1 > math.pi / 2:
        b1 = (-b1[0], -b1[1], -b1[2])
    if lo > math.pi / 2:
        b = (-b[0], -b[1], -b[2])
    state = comb._RotState(OneParallel(w1, b1), (n1,), w1, b1, ((w1, b1, 0.0, 0.0),))
    out, redundant = comb._add_rotation(state, w, b, 0.0, n2)
    assert not redundant
    return out.manifold.rows


@pytest.mark.parametrize("flip", [(0, 0), (1, 0), (0, 1), (1, 1)])
def test_two_parallel_pairs_are_the_general_fold(flip) -> None:
    rng = np.random.default_rng(5)
    for R in random_rotations(20, rng):
        b1, b = _unit(rng), _unit(rng)
        s1, s2 = (-1.0 if f else 1.0 for f in flip)
        w1 = tuple((s1 * (R @ b1)).tolist())
        w = tuple((s2 * (R @ b)).tolist())
        first = Tagged((w1, b1, math.pi * flip[0], math.pi * flip[0]), "a")
        second = Tagged((w, b, math.pi * flip[1], math.pi * flip[1]), "b")
        state = comb._two_parallel(first, second)
        assert state is not None
        assert type(state.manifold) is FixedRotation
        assert state.manifold.rows == _general(first, second)  # the same numbers
        np.testing.assert_allclose(state.manifold.R, R, atol=1e-9)  # the rotation we built
        third = Tagged((tuple(R[:, 0].tolist()), (1.0, 0.0, 0.0), 0.0, 0.0), "c")
        rot, redundant = combine_rotations([first, second, third])
        assert rot.rows == state.manifold.rows and redundant == {2}


def test_two_parallel_leaves_other_pairs_to_the_general_path() -> None:
    a, b = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)
    band = Tagged((a, a, 0.0, 0.5), "band")
    same_axis = Tagged((a, b, 0.0, 0.0), "same")
    assert comb._two_parallel(band, Tagged((b, b, 0.0, 0.0), "x")) is None
    assert comb._two_parallel(Tagged((a, a, 0.0, 0.0), "p"), same_axis) is None
    # mismatched angles: the general path reports the contradiction
    first, second = Tagged((a, a, 0.0, 0.0), "p"), Tagged((b, (0.6, 0.8, 0.0), 0.0, 0.0), "q")
    assert comb._two_parallel(first, second) is None
    with pytest.raises(InconsistentConstraints):
        combine_rotations([first, second])


def test_three_slab_names_and_box_params() -> None:
    rng = np.random.default_rng(3)
    for k in range(20):
        R = random_rotations(1, rng)[0]
        N = R if k % 2 else R + rng.normal(scale=1e-3, size=(3, 3))
        N = N / np.linalg.norm(N, axis=1, keepdims=True)
        lo = rng.uniform(-1, 0, 3)
        hi = lo + rng.uniform(0.1, 1, 3)
        box = Polytope(np.zeros((0, 3)), np.zeros(3), N, lo, hi)
        gram = np.abs(N @ N.T - np.eye(3)).max()
        assert box.name == ("Box" if gram <= 1e-9 else "Parallelepiped")
        assert box._orthogonal == (gram <= 1e-12)
        if box.name == "Box":
            params = box.params()
            np.testing.assert_allclose(params["point"], N.T @ ((lo + hi) / 2), atol=1e-12)
            np.testing.assert_allclose(params["lengths"], hi - lo, atol=1e-15)
            u = rng.normal(size=3)
            np.testing.assert_allclose(box.project_point(tuple(u)), box.project(u), atol=1e-12)


def _tray_specs():
    from cstr.schemas.loader import load_task
    from cstr.solver.bench.scenarios import TASKS_DIR
    from cstr.solver.problem import build_problem

    loaded = load_task(TASKS_DIR / "tray_grasp.json")
    specs = list(build_problem(loaded.task, loaded.path).constraints)
    band = specs[0]
    return specs + [
        band._replace(upper=None),  # half-open band
        band._replace(lower=0.01, upper=0.01),  # squeezed to a plane
        band._replace(lower=None, upper=0.02),  # no lower bound: offset_plane's -inf
        band._replace(type="coincident", lower=None, upper=None),
    ]


@pytest.mark.parametrize("k", range(7))
def test_plane_pair_band_is_offset_plane(k: int) -> None:
    from cstr.solver import exact
    from cstr.solver.constraints import offset_plane

    spec = _tray_specs()[k]
    rng = np.random.default_rng(k)
    T = np.eye(4)
    T[:3, :3] = random_rotations(1, rng)[0]
    T[:3, 3] = rng.uniform(-1, 1, 3)
    lists: tuple[list, ...] = ([], [], [], [], [], [])
    exact._plane_pair(spec, T.tolist(), *lists)
    shape = lists[2][0].item.part.shape
    point, normal = exact._point_axis(spec.fixed, T.tolist())  # the fixed plane, moved
    ref = offset_plane(point, normal, spec)
    assert type(shape) is type(ref)
    for u in rng.normal(size=(10, 3)):
        np.testing.assert_allclose(shape.project(u), ref.project(u), atol=1e-12)
    if type(ref) is Polytope:
        assert (shape._lo, shape._hi) == (ref._lo, ref._hi)
