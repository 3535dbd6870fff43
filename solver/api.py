"""The one entry point the CLI calls: solve a validated task with a chosen solver."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from cstr.solver.solution import Solution

if TYPE_CHECKING:
    from cstr.schemas.task import Task

__all__ = ["solve_task"]


def solve_task(
    task: Task,
    task_file: Path | None = None,
    *,
    solver: str | None = None,
    seed: int | None = None,
    scene: Any = None,
) -> Solution:
    """Solve ``task`` with ``solver`` (default: the task's own ``solver`` field).

    ``exact`` is thesis Algorithm 1 (:mod:`cstr.solver.exact`); ``quaternions``
    and ``axis-angles`` are the iterative solver with that rotation
    parametrisation (:mod:`cstr.solver.iterative`), whose restarts draw from
    ``seed``; ``hybrid`` seeds the iterative solver with exact manifolds (Section 3.6).
    A task with robots is solved in their configuration space
    (:mod:`cstr.solver.robot.configuration`, :mod:`cstr.solver.robot.hybrid`).
    Returns a :class:`Solution` whose status says whether it was solved.
    Raises :class:`cstr.solver.errors.NoSolution` subclasses for
    inconsistent or unsupported constraint sets.
    """
    from cstr.solver.problem import build_problem

    name = solver or task.solver
    if task.robots:
        return _solve_with_robots(task, task_file, name, seed, scene)
    problem = build_problem(task, task_file)
    if name == "exact":
        from cstr.solver.exact import solve

        return solve(problem)
    if name in ("quaternions", "axis-angles"):
        from cstr.solver.iterative import solve as solve_iterative

        return solve_iterative(problem, solver=name, seed=seed)
    return _solve_hybrid_objects(problem, seed)


def _solve_with_robots(
    task: Task, task_file: Path | None, name: str, seed: int | None, scene: Any
) -> Solution:
    """A task with robots: the iterative solver in configuration space (Section 3.5.2)."""
    from cstr.solver.problem import build_problem
    from cstr.solver.robot.configuration import build_configuration_problem, solve
    from cstr.solver.robot.scene import build_scene

    if scene is None:
        scene = build_scene(task, str(task_file or "<task>"))
    problem = build_problem(task, task_file, scene)
    cp = build_configuration_problem(problem, scene, task.environment, task.obstacles, task_file)
    if name == "hybrid":
        from cstr.solver.robot.hybrid import solve as solve_hybrid

        return solve_hybrid(cp, seed_value=seed)
    if name == "exact":
        from cstr.solver.robot.hybrid import solve_exact_ik

        return solve_exact_ik(cp, seed_value=seed)
    return solve(cp, solver=name, seed=seed)


def _solve_hybrid_objects(problem: Any, seed: int | None) -> Solution:
    """``hybrid`` without robots: the exact solver, else the iterative one (Section 3.6).

    The exact solver places every object when it can order them and has
    manifolds for their constraints; a loop between objects or a constraint set
    without a manifold goes to the iterative solver, which accepts any set.
    """
    from cstr.solver.errors import UnorderableObjects, UnsupportedCombination
    from cstr.solver.exact import solve as solve_exact
    from cstr.solver.iterative import solve as solve_iterative

    try:
        return solve_exact(problem)._replace(solver="hybrid")
    except (UnorderableObjects, UnsupportedCombination) as err:
        solution = solve_iterative(problem, solver="quaternions", seed=seed)
        note = f"exact stage skipped: {err}"
        message = f"{solution.message}; {note}" if solution.message else note
        return solution._replace(solver="hybrid", message=message)
