"""What a solver returns: plain NamedTuples of numpy arrays and numbers.

The CLI turns a :class:`Solution` into the result file of spec/task-format.md
("Result file"); nothing here knows about JSON or pydantic.

The exact solver's hot path builds these tuples with ``tuple.__new__`` and every
field given (:mod:`cstr.solver.exact`): a field added here needs its value there too.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np

__all__ = [
    "ManifoldInfo",
    "Nullspace",
    "ObjectSolution",
    "ConstraintReport",
    "Solution",
    "RobotSolution",
    "EnvironmentReport",
]


class ManifoldInfo(NamedTuple):
    """A manifold as reported to the user: its name, DoF and defining vectors.

    ``params`` holds JSON-ready values in the world frame (e.g. ``{"axes":
    [[0, 0, 1]]}`` for OneParallel, ``{"point": [...], "normal": [...]}`` for a
    Plane); the result file writes them beside ``manifold`` and ``dof``.
    """

    name: str
    dof: int
    params: Mapping[str, Any]


class Nullspace(NamedTuple):
    """Free motion left to one constrained object (thesis Section 2.4.1).

    For a separable manifold ``rotation`` and ``translation`` are set and
    ``manifold`` is None; for a mixed (non-separable) one only ``manifold`` is.
    """

    dof: int
    rotation: ManifoldInfo | None
    translation: ManifoldInfo | None
    manifold: ManifoldInfo | None = None


class ObjectSolution(NamedTuple):
    """One object of the task after solving.

    ``T_world_object`` is (4, 4), in the same frame as the task's input poses.
    ``nullspace`` is None for the fixed object.
    """

    id: int
    name: str | None
    fixed: bool
    T_world_object: np.ndarray
    nullspace: Nullspace | None


class ConstraintReport(NamedTuple):
    """How well one constraint of the task holds in the solution.

    ``residual`` is the constraint's violation in its own units (m or rad;
    0 inside bounds). ``redundant`` marks a constraint implied by others.
    """

    index: int
    name: str
    residual: float
    satisfied: bool
    redundant: bool = False
    message: str | None = None


class RobotSolution(NamedTuple):
    """One robot of the task after solving: its configuration (rad or m, model joint order)."""

    name: str
    model: str
    joints: tuple[str, ...]
    configuration: np.ndarray
    start: np.ndarray


class EnvironmentReport(NamedTuple):
    """How one environment constraint or goal holds (thesis Table 2.6).

    ``value`` is the term's own measure (least distance in m, manipulability,
    largest speed share, goal value); ``residual`` its violation (0 inside
    bounds, and always 0 for goals).
    """

    index: int
    name: str
    type: str
    value: float
    residual: float
    satisfied: bool
    message: str | None = None


class Solution(NamedTuple):
    """The outcome of a solve.

    ``status`` is one of ``solved``, ``inconsistent``, ``infeasible``,
    ``not_converged``, ``unsupported``. ``dof`` is the total nullspace DoF
    over the constrained objects. ``timing`` maps names (``solve_ms``) to ms.
    """

    status: str
    solver: str
    objects: tuple[ObjectSolution, ...]
    constraints: tuple[ConstraintReport, ...]
    dof: int
    message: str | None
    timing: Mapping[str, float]
    robots: tuple[RobotSolution, ...] = ()
    environment: tuple[EnvironmentReport, ...] = ()
