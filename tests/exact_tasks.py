"""Shared helpers of the exact solver's shortcut tests: bundled problems and random poses."""

from __future__ import annotations

import numpy as np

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
