"""Shared helpers of the exact solver's shortcut tests: bundled problems and random poses."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from cstr.schemas.loader import load_task
from cstr.solver.bench.scenarios import TASKS_DIR
from cstr.solver.geometry.rotations import make_pose, random_rotations
from cstr.solver.problem import Problem, build_problem


def bundled_problem(name: str) -> Problem:
    """The solver problem of the bundled task file ``tasks/<name>``."""
    loaded = load_task(TASKS_DIR / name)
    return build_problem(loaded.task, loaded.path)


def random_pose(rng: np.random.Generator) -> np.ndarray:
    """(4, 4) a uniformly random rotation at a position uniform in [-1, 1]^3 m."""
    return make_pose(random_rotations(1, rng)[0], rng.uniform(-1, 1, 3))


def assert_parts_match(
    rot: list, terms: list, rows: list, qs: list, ref: Any, rng: np.random.Generator
) -> None:
    """A float separation's parts equal the catalogue decomposition ``ref`` of one constraint.

    Rotation parts: the same directions and angle bounds; translation: one part
    whose shape projects 20 random points as the reference's, the same anchor
    and the same shifted rows.
    """
    assert len(rot) == len(ref.rotation)
    for tagged, r in zip(rot, ref.rotation, strict=True):
        w, b, lo, hi = tagged.item
        np.testing.assert_allclose(w, r.v_fixed, atol=1e-12)
        np.testing.assert_allclose(b, r.v_constrained, atol=0)
        assert (lo, hi) == (r.lo, r.hi)
    (t,) = ref.translation
    part = terms[0].item.part
    assert part.shape.name == t.shape.name
    x = rng.normal(size=(20, 3))
    np.testing.assert_allclose(part.shape.project(x), t.shape.project(x), atol=1e-12)
    np.testing.assert_allclose(qs[0], t.q, atol=0)
    ref_rows = t.slide.rows()
    assert len(rows[0]) == len(ref_rows)
    for (n, v), (n_ref, v_ref) in zip(rows[0], ref_rows, strict=True):
        np.testing.assert_allclose(n, n_ref, atol=1e-12)
        assert v == pytest.approx(v_ref, abs=1e-12)
