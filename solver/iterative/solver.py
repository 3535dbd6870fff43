"""The iterative solver: eq. (3.5) with NLopt, task priorities (Algorithm 2), restarts.

:func:`solve` places every moving object of a problem at once:

1. **Direct solve.** Minimise the distance from the initial poses subject to
   every constraint (eq. 3.5). When all constraints hold, this is also what
   the prioritised formulation returns, so it is the whole solve. SLSQP
   starts from the initial poses, or, when the rows include bands on lengths
   or the run from the initial poses stalls far from feasible, from a
   feasible point near them (:mod:`cstr.solver.iterative.restoration`).
2. **Priorities** (thesis Section 3.5.3, Algorithm 2), when some constraint
   still fails: the levels (1 = highest) are solved in turn, each from the
   previous level's solution. Level ``i`` minimises the penalty of its own
   constraints (eq. 3.9, each row's excess over its bounds squared, weighted
   to m/rad) subject to the levels above as hard constraints (eq. 3.10).
   The goal a level reaches is then frozen: the bounds of its constraints
   that could not be met are widened to the values reached, so no lower level
   may make them worse (the thesis freezes the values of unbounded
   minimisation goals the same way). A final run minimises the distance
   subject to all constraints with these bounds. An unsatisfiable
   low-priority constraint therefore never breaks a higher one; it is
   reported with its violation.
3. **Restarts** (``solver-params.restarts``): the same from random starting
   poses (uniform rotations, translations spread over the task's size),
   seeded; the best result is kept: the one whose levels are most nearly
   satisfied, highest level first, then the one nearest the initial poses (by
   more than ``constraint-tol`` plus a relative 1e-6, since runs that reach
   the same optimum stop at slightly different points); a winning restart is
   refined by one more run from its point with tighter tolerances.

Status: ``solved`` when every constraint of the highest priority level holds
(to ``constraint-tol``, in m or rad); otherwise ``not_converged`` when an
NLopt run stopped on ``max-time``/``max-evals``, else ``infeasible``. The
message names each violated constraint and by how much.

The distance is measured at each object's reference point (default: its
origin, as ``delta x`` in thesis Section 3.5.1); ``reference`` moves it, e.g.
to the exact solver's anchor point to compare the two solvers in one metric.
Iterative results carry no nullspace manifold; their DoF is the local
dimension of the solution set, ``6 K`` minus the rank of the equality rows'
Jacobian at the solution.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np

from cstr.solver.errors import UnsupportedCombination
from cstr.solver.geometry.rank import rank
from cstr.solver.geometry.rotations import matrix_to_rotvec, random_rotations
from cstr.solver.iterative.functions import OWN_MEASURE
from cstr.solver.iterative.model import Model
from cstr.solver.iterative.optimizer import STOPPED_EARLY, Run, Settings, optimise
from cstr.solver.iterative.parametrisation import PARAMETRISATIONS
from cstr.solver.iterative.reduction import select_rows
from cstr.solver.iterative.restoration import restore
from cstr.solver.problem import Problem
from cstr.solver.solution import ConstraintReport, ObjectSolution, Solution

__all__ = [
    "Attempt",
    "RESTORED_NEAR",
    "RESTORED_INSIDE",
    "RESTORED_DAMPING",
    "settings_from",
    "solve",
]

_SAME_DISTANCE = 1e-6  # relative: restarts nearer by less than this (+ constraint-tol) tie
_REFINE_TOL = 1e-10  # relative f and x tolerances of the run that refines a winning restart
_MIN_SPREAD = 0.1  # m, least translation spread of the restarts' random starts
RESTORED_NEAR = 1e3
"""The restoration before the first run stops within this many row tolerances of feasible
(restoration.py); SLSQP, which never stalls that near (``_STALL_FAR`` of optimizer.py),
does the rest. After a stalled run the restoration goes all the way."""
RESTORED_INSIDE = 0.7
"""Share of a band's width inside its violated bound that the restoration before the first
run aims at (past the middle; restoration.py). The full restoration after a stalled run
aims at the middle."""
RESTORED_DAMPING = 3e-2
"""Damping of the restoration before the first run (restoration.py; the full one: 0.01)."""


class Attempt(NamedTuple):
    """The outcome of one start: the point, each constraint's violation, how it ended.

    Attributes:
        x: (n,) variables.
        violation: (C,) each constraint's violation (m or rad) by the solver's own measure.
        stopped_early: whether an NLopt run stopped on time or evaluations.
        distance: ``||delta x||`` (eq. 3.5) from the initial poses.
        units: ``"m"`` or ``"rad"``, the unit of each violation.
        jacobian: ``dg/dx`` at ``x`` if the run that found ``x`` computed it, else None.
    """

    x: np.ndarray
    violation: np.ndarray
    stopped_early: bool
    distance: float
    units: tuple[str, ...] = ()
    jacobian: list[list[float]] | None = None


def settings_from(params: Mapping[str, Any] | None) -> Settings:
    """NLopt settings from a task's ``solver-params`` (keys as in the file)."""
    p = dict(params or {})
    d = Settings()
    return Settings(
        algorithm=p.get("algorithm", d.algorithm),
        f_tol=p.get("f-tol", d.f_tol),
        f_tol_abs=p.get("f-tol-abs", d.f_tol_abs),
        x_tol=p.get("x-tol", d.x_tol),
        x_tol_abs=p.get("x-tol-abs", d.x_tol_abs),
        stopval=p.get("stopval", d.stopval),
        max_time=p.get("max-time", d.max_time),
        max_evals=p.get("max-evals", d.max_evals),
        constraint_tol=p.get("constraint-tol", d.constraint_tol),
    )


def _attempt(
    model: Model, x_start: np.ndarray, settings: Settings, priorities: np.ndarray
) -> Attempt:
    """One start: the direct solve for a single level, else (or if it fails) Algorithm 2.

    ``stopped_early`` reports the runs of Algorithm 2 when it ran: a failed direct
    solve that ran out of time says nothing about whether the task is feasible.
    """
    ctol = settings.constraint_tol
    everything = range(len(priorities))
    levels = sorted(set(priorities.tolist()))
    stopped = False
    direct = None
    if len(levels) == 1:
        sel = select_rows(model, everything)
        start, known, restored = x_start, None, None
        if sel.curved_bands:  # SLSQP from a feasible point near the start (restoration.py)
            restored = restore(
                model, sel, x_start, ctol, RESTORED_NEAR, RESTORED_INSIDE, RESTORED_DAMPING
            )
            if restored.feasible:
                start, known = restored.x, restored.evaluated
        direct = optimise(model, sel, start, settings, evaluated=known)
        done = _finish(model, direct.x, direct.result in STOPPED_EARLY, direct)
        if done.violation.max(initial=0.0) <= ctol:
            return done
        if direct.result == "STALLED" and restored is None:  # the same, after all
            restored = restore(model, sel, x_start, ctol)  # (fully: SLSQP stalled once)
            if restored.feasible:
                run = optimise(model, sel, restored.x, settings, evaluated=restored.evaluated)
                again = _finish(model, run.x, run.result in STOPPED_EARLY, run)
                if again.violation.max(initial=0.0) <= ctol:
                    return again
        # unsatisfied: whether that is infeasibility is for the levels' runs below to tell
    lb, ub = model.lb.copy(), model.ub.copy()
    x = x_start
    for level in levels:
        soft = np.flatnonzero(priorities == level)
        if model.residuals(x).values[soft].max() > ctol:
            hard = np.flatnonzero(priorities < level)
            sel = select_rows(model, hard, lb, ub)
            run = optimise(model, sel, x, settings, penalty=model.rows_of(soft))
            stopped |= run.result in STOPPED_EARLY
            x = run.x
        G = model.evaluate_full(x, jacobian=False)[2]
        violation = model.residuals(x).values
        for i in soft[violation[soft] > ctol]:  # freeze what this level reached
            rows = model.rows_of([i])
            lb[rows] = np.minimum(lb[rows], G[rows] - 0.5 * ctol * model.tol_lb[rows])
            ub[rows] = np.maximum(ub[rows], G[rows] + 0.5 * ctol * model.tol_ub[rows])
    # the nearest pose within the frozen bounds, from the start as the direct solve would,
    # else from the levels' solution (which lies within them)
    # (when the direct solve ran from the start within these very bounds, its run is reused)
    sel = select_rows(model, everything, lb, ub)
    best = _finish(model, x, stopped)
    same = direct is not None and np.array_equal(lb, model.lb) and np.array_equal(ub, model.ub)
    for start in (x_start, x):
        run = direct if same and start is x_start else optimise(model, sel, start, settings)
        stopped |= run.result in STOPPED_EARLY
        if run.feasible and _distance(model, run.x) <= best.distance:
            best = _finish(model, run.x, stopped, run)
            break
    if direct is not None and direct.result == "STALLED" and best.violation.max() > ctol:
        # the levels found no feasible pose either: let the direct solve search on after all
        run = optimise(model, select_rows(model, everything), x_start, settings, stall=False)
        again = _finish(model, run.x, run.result in STOPPED_EARLY, run)
        if again.violation.max(initial=0.0) <= ctol:
            return again  # (like the direct solve's, its stopping on time tells nothing)
    return best._replace(stopped_early=stopped)


def _finish(model: Model, x: np.ndarray, stopped: bool, run: Run | None = None) -> Attempt:
    """An :class:`Attempt` at ``x`` (``run``: the NLopt run that returned ``x``, if any)."""
    res = model.residuals(x)
    jacobian = run.jacobian if run is not None and run.x is x else None
    return Attempt(x, res.values, stopped, _distance(model, x), res.units, jacobian)


def _distance(model: Model, x: np.ndarray) -> float:
    return math.sqrt(max(model.evaluate_lists(x, False, ())[0], 0.0))


def _better(a: Attempt, b: Attempt, priorities: np.ndarray, ctol: float) -> bool:
    """Whether ``a`` beats ``b``: levels more nearly satisfied (highest first), then nearer."""
    for level in np.unique(priorities):
        sel = priorities == level
        va = float(np.sum(np.maximum(a.violation[sel] - ctol, 0.0)))
        vb = float(np.sum(np.maximum(b.violation[sel] - ctol, 0.0)))
        if va < vb - ctol:
            return True
        if va > vb + ctol:
            return False
    return a.distance < b.distance * (1.0 - _SAME_DISTANCE) - ctol


def _random_start(model: Model, rng: np.random.Generator) -> np.ndarray:
    """Uniform random rotations and translations spread over the task's size."""
    K = len(model.moving)
    f, c = model._sides()
    points = np.concatenate([f.P, c.P])
    spread = max(_MIN_SPREAD, float(np.sqrt(np.mean(np.var(points, axis=0)) * 3.0)))
    rho = model.param.from_rotvec(matrix_to_rotvec(random_rotations(K, rng)))
    du = rng.normal(size=(K, 3)) * spread
    return np.concatenate([du, rho], axis=1).ravel()


def solve(
    problem: Problem,
    *,
    solver: str | None = None,
    seed: int | None = None,
    reference: Mapping[int, np.ndarray] | None = None,
    rotation_weight: float = 1.0,
) -> Solution:
    """Solve ``problem`` iteratively (thesis Section 3.5, Algorithm 2).

    Args:
        problem: the task.
        solver: ``"quaternions"`` or ``"axis-angles"`` (default: ``problem.solver`` if it
            names one of them, else ``"quaternions"``).
        seed: seed of the restarts' random starts.
        reference: body-frame point of each moving object at which the distance from
            the initial pose is measured (default: its origin).
        rotation_weight: metres per radian in that distance.

    Returns:
        A :class:`~cstr.solver.solution.Solution` with status ``solved``,
        ``infeasible`` or ``not_converged``.
    """
    start = time.perf_counter()
    name = solver or (problem.solver if problem.solver in PARAMETRISATIONS else "quaternions")
    param = PARAMETRISATIONS[name]
    settings = settings_from(problem.params)
    restarts = int((problem.params or {}).get("restarts", 0))
    model = Model(problem, param, reference, rotation_weight)
    priorities = np.array([s.priority for s in problem.constraints])
    best = _attempt(model, model.x0, settings, priorities)
    if restarts:
        rng = np.random.default_rng(seed)
        first = best
        for _ in range(restarts):
            other = _attempt(model, _random_start(model, rng), settings, priorities)
            if _better(other, best, priorities, settings.constraint_tol):
                best = other
        if best is not first:  # one more, tighter run from the winner, whose start was far
            tight = settings._replace(
                f_tol=min(settings.f_tol, _REFINE_TOL), x_tol=min(settings.x_tol, _REFINE_TOL)
            )
            refined = _attempt(model, best.x, tight, priorities)
            if not _better(best, refined, priorities, settings.constraint_tol):
                best = refined
    solution = _solution(problem, model, best, name, settings, priorities)
    solve_ms = (time.perf_counter() - start) * 1e3
    return solution._replace(timing={"solve_ms": solve_ms})


# --- the result -----------------------------------------------------------------------------


def _reported_residuals(
    problem: Problem, poses: Mapping[int, np.ndarray], own: np.ndarray
) -> np.ndarray:
    """Residuals as the exact solver measures them (m or rad).

    Ours is the same number except for the types of
    :data:`~cstr.solver.iterative.functions.OWN_MEASURE` (tests/test_iterative.py keeps
    it so), so only those call :func:`cstr.solver.constraints.residual`; where that
    cannot measure a constraint, ours stays.
    """
    from cstr.solver.constraints import residual

    out = np.array(own, dtype=float)
    for i, spec in enumerate(problem.constraints):
        if (spec.geometries, spec.type) not in OWN_MEASURE:
            continue
        f_world = spec.fixed.transformed(poses[spec.fixed_object])
        c_world = spec.constrained.transformed(poses[spec.constrained_object])
        try:
            out[i] = residual(spec, f_world, c_world)
        except UnsupportedCombination:
            pass
    return out


def _dof(model: Model, x: np.ndarray, satisfied: np.ndarray, jacobian: list | None = None) -> int:
    """``6`` per moving object minus the rank of the equality rows of satisfied constraints.

    The rank is taken on ``dg/dx``: it equals that against the objects' twists, since
    every parametrisation's angular Jacobian has full row rank. When every constraint
    holds, the rows the run left out are ones :mod:`~cstr.solver.iterative.reduction`
    found dependent on the rows it kept (the combined rotation goals standing for the
    alignments they replace, which then span the same relative rotations), so the rank
    is that of the run's own equality rows; otherwise the missing rows are evaluated.
    """
    free = model.free_dof
    if jacobian is not None and satisfied.all():
        J = [jacobian[r] for r in model.equality_rows if any(jacobian[r])]
        if not J:
            return free
        return free - rank(np.array(J))
    equal = model.lb == model.ub
    rows = np.flatnonzero(
        equal & (model.row_constraint >= 0) & satisfied[np.maximum(model.row_constraint, 0)]
    )
    if not len(rows):
        return free
    if jacobian is not None:  # rows of blocks the run did not use are 0 there: add them
        J = np.array(jacobian)[rows]
        missing = ~np.any(J, axis=1)
        if missing.any():
            active = model.active_instances(rows[missing])
            J[missing] = model.evaluate_full(x, True, active)[3][rows[missing]]
    else:
        J = model.evaluate_full(x)[3][rows]
    return free - rank(J)


def _describe(problem: Problem, which: Sequence[int], res: np.ndarray, units: Sequence[str]) -> str:
    parts = []
    for i in which:
        spec = problem.constraints[i]
        level = f", priority {spec.priority}" if spec.priority != 1 else ""
        parts.append(f"'{spec.name}' by {res[i]:.3g} {units[i]}{level}")
    return ", ".join(parts)


def _solution(
    problem: Problem,
    model: Model,
    best: Attempt,
    name: str,
    settings: Settings,
    priorities: np.ndarray,
) -> Solution:
    ctol = settings.constraint_tol
    poses = model.poses(best.x)
    units = best.units
    res = _reported_residuals(problem, poses, best.violation)
    satisfied = res <= ctol
    top = priorities.min(initial=1)
    violated = [i for i in range(len(res)) if not satisfied[i]]
    top_violated = [i for i in violated if priorities[i] == top]
    reports = []
    for i, spec in enumerate(problem.constraints):
        message = None
        if not satisfied[i]:
            message = f"violated by {res[i]:.3g} {units[i]}"
            if not top_violated and priorities[i] != top:
                message += " (not satisfiable together with higher priorities; minimised)"
        reports.append(
            ConstraintReport(
                spec.index, spec.name, float(res[i]), bool(satisfied[i]), False, message
            )
        )
    if not top_violated:
        status = "solved"
        message = None
        if violated:
            message = (
                "lower-priority constraints not satisfiable together with higher ones, "
                "violation minimised: " + _describe(problem, violated, res, units)
            )
    elif best.stopped_early:
        status = "not_converged"
        message = "NLopt stopped at max-time/max-evals with constraints violated: " + _describe(
            problem, violated, res, units
        )
    else:
        status = "infeasible"
        message = "no pose satisfies constraints " + _describe(problem, violated, res, units)
    objects = tuple(
        ObjectSolution(o.id, o.name, o.fixed, poses[o.id], None) for o in problem.objects.values()
    )
    dof = _dof(model, best.x, satisfied, best.jacobian)
    return Solution(status, name, objects, tuple(reports), dof, message, {})
