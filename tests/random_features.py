"""Random poses and features for the solver tests (seeded generators only)."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from cstr.solver.geometry.features import Feature, feature
from cstr.solver.geometry.rotations import make_pose, random_rotations

__all__ = ["seeds", "random_pose", "random_feature"]

seeds = st.integers(min_value=0, max_value=2**32 - 1)


def random_pose(rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
    """A uniform random rotation with a normal translation of standard deviation ``scale``."""
    return make_pose(random_rotations(1, rng)[0], rng.normal(size=3) * scale)


def random_feature(kind: str, rng: np.random.Generator, height: bool = False) -> Feature:
    """A feature of ``kind`` near the origin; cylinders get a 0.4 m height if ``height``."""
    p = rng.normal(size=3) * 0.3
    a = rng.normal(size=3)
    r = float(rng.uniform(0.05, 0.5))
    if kind == "point":
        return feature("point", p)
    if kind in ("line", "plane"):
        return feature(kind, p, a)
    if kind == "circle":
        return feature(kind, p, a, radius=r)
    if kind == "cylinder":
        return feature(kind, p, a, radius=r, height=0.4 if height else None)
    if kind == "sphere":
        return feature("sphere", p, radius=r)
    return feature("frame", transformation=random_pose(rng, 0.3))
