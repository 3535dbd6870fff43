"""One NLopt run: SLSQP or COBYLA on a selection of rows (thesis eqs. 3.4, 3.5, 3.10).

:func:`optimise` minimises either the distance from the initial poses
(eq. 3.5, ``||delta x||**2``) or the penalty of eq. (3.9) on a set of soft
rows, subject to the selected hard rows (:mod:`cstr.solver.iterative.reduction`),
with the stopping criteria of thesis Section 3.5.4 (:class:`Settings`).

NLopt needs each row's feasibility tolerance in the row's own units: it is
``constraint-tol`` times the row's slope against its violation in metres or
radians (:meth:`cstr.solver.iterative.blocks.Block.scale`), halved, so that a
row NLopt accepts is within ``constraint-tol`` once measured in m/rad.
NLopt checks the relative and absolute ``f``/``x`` tolerances and ``stopval``
only at feasible points, and returns the best point it evaluated (the most
nearly feasible one if none was feasible); when it raises instead (round-off
limits, SLSQP's own failures) the best point tracked here is returned. A
rotation vector that runs past a half turn stops the run; it goes on from the
same poses with the shorter vectors (at most ``_RECENTRE`` times).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from cstr.solver.iterative.model import Model
from cstr.solver.iterative.parametrisation import Parametrisation
from cstr.solver.iterative.reduction import Selection

__all__ = ["Settings", "Run", "optimise", "STOPPED_EARLY", "ALGORITHMS"]

ALGORITHMS = ("slsqp", "cobyla")
"""Back ends, by their ``solver-params.algorithm`` name."""

STOPPED_EARLY = frozenset({"MAXTIME_REACHED", "MAXEVAL_REACHED"})
"""Results that mean NLopt ran out of time or evaluations."""

_TOL_SHARE = 0.5  # NLopt's row tolerance, as a share of constraint-tol (in m/rad)
_COBYLA_STEP = 0.1  # initial step of COBYLA (m, or the rotation parameters' units)
_RECENTRE = 3  # extra runs after moving rotation parameters off the edge of their chart


class Settings(NamedTuple):
    """Stopping criteria and back end (``solver-params``, thesis Section 3.5.4).

    ``stopval`` is on the distance ``||delta x||`` (eq. 3.5, metres with radians
    weighted in): NLopt receives its square. ``f_tol``/``f_tol_abs`` are the
    relative/absolute tolerances on the objective NLopt minimises
    (``||delta x||**2``, or the penalty sum of eq. 3.9 in a priority level).
    ``max_time`` (s) and ``max_evals`` limit each NLopt run.
    """

    algorithm: str = "slsqp"
    f_tol: float = 1e-6
    f_tol_abs: float = 0.0
    x_tol: float = 1e-6
    x_tol_abs: float = 0.0
    stopval: float = 1e-6
    max_time: float = 0.05
    max_evals: int | None = None
    constraint_tol: float = 1e-6


class Run(NamedTuple):
    """The outcome of one NLopt run.

    Attributes:
        x: (n,) the best point.
        f: objective there.
        result: NLopt's result name (``FTOL_REACHED``, ``MAXTIME_REACHED``, ...).
        evaluations: objective evaluations.
        feasible: whether every hard row is within its NLopt tolerance at ``x``.
    """

    x: np.ndarray
    f: float
    result: str
    evaluations: int
    feasible: bool


_RESULT_NAMES = {
    1: "SUCCESS",
    2: "STOPVAL_REACHED",
    3: "FTOL_REACHED",
    4: "XTOL_REACHED",
    5: "MAXEVAL_REACHED",
    6: "MAXTIME_REACHED",
    -1: "FAILURE",
    -2: "INVALID_ARGS",
    -3: "OUT_OF_MEMORY",
    -4: "ROUNDOFF_LIMITED",
    -5: "FORCED_STOP",
}


class _Problem:
    """NLopt callbacks over one model, sharing one evaluation per point."""

    def __init__(
        self,
        model: Model,
        selection: Selection,
        penalty: np.ndarray | None,
        settings: Settings,
    ) -> None:
        self.model = model
        self.eq = selection.eq
        lb, ub = selection.lb, selection.ub
        self.eq_target = lb[self.eq]
        self.ineq = np.concatenate([selection.upper, selection.lower]).astype(int)
        self.sign = np.concatenate([np.ones(len(selection.upper)), -np.ones(len(selection.lower))])
        self.offset = np.concatenate([ub[selection.upper], -lb[selection.lower]])
        ctol = _TOL_SHARE * settings.constraint_tol
        self.eq_tol = ctol * np.minimum(model.tol_lb[self.eq], model.tol_ub[self.eq])
        self.ineq_tol = ctol * np.concatenate(
            [model.tol_ub[selection.upper], model.tol_lb[selection.lower]]
        )
        self.penalty = penalty
        if penalty is not None:
            self.p_lb, self.p_ub = lb[penalty], ub[penalty]
            w_lb, w_ub = model.tol_lb[penalty], model.tol_ub[penalty]
            self.p_wlb, self.p_wub = 1.0 / (w_lb * w_lb), 1.0 / (w_ub * w_ub)
        self._key: bytes | None = None
        self._G: np.ndarray | None = None
        self._J: np.ndarray | None = None
        self.best_x: np.ndarray | None = None
        self.best_f = math.inf
        self.best_viol = math.inf
        self._f = math.inf
        self.K = len(model.moving)
        self.watch_edge = type(model.param).near_edge is not Parametrisation.near_edge
        self.edge_x: np.ndarray | None = None
        self.opt = None

    def rows(self, x: np.ndarray, jacobian: bool) -> tuple[np.ndarray, np.ndarray | None]:
        key = x.tobytes()
        if key != self._key or (jacobian and self._J is None):
            self._G, self._J = self.model.evaluate(x, jacobian)
            self._key = key
        return self._G, self._J

    def objective(self, x: np.ndarray, grad: np.ndarray) -> float:
        if self.watch_edge and self.model.param.near_edge(x.reshape(self.K, -1)[:, 3:]):
            self.edge_x = x.copy()
            self.opt.force_stop()
        if self.penalty is None:
            f, g = self.model.distance(x)
            if grad.size:
                grad[:] = g
        else:
            G, J = self.rows(x, grad.size > 0)
            v = G[self.penalty]
            above = np.maximum(v - self.p_ub, 0.0)
            below = np.maximum(self.p_lb - v, 0.0)
            f = float(np.sum(self.p_wub * above * above + self.p_wlb * below * below))
            if grad.size:
                coef = 2.0 * (self.p_wub * above - self.p_wlb * below)
                grad[:] = coef @ J[self.penalty]
        self._f = f
        if not len(self.eq) and not len(self.ineq):
            self._note(x, 0.0)
        return f

    def equalities(self, result: np.ndarray, x: np.ndarray, grad: np.ndarray) -> None:
        G, J = self.rows(x, grad.size > 0)
        result[:] = G[self.eq] - self.eq_target
        if grad.size:
            grad[:] = J[self.eq]
        if not len(self.ineq):
            self._note(x, self._violation(G))

    def inequalities(self, result: np.ndarray, x: np.ndarray, grad: np.ndarray) -> None:
        G, J = self.rows(x, grad.size > 0)
        result[:] = self.sign * G[self.ineq] - self.offset
        if grad.size:
            grad[:] = self.sign[:, None] * J[self.ineq]
        self._note(x, self._violation(G))

    def _violation(self, G: np.ndarray) -> float:
        """Largest row violation in units of its tolerance (<= 1: feasible)."""
        v = 0.0
        if len(self.eq):
            v = float(np.max(np.abs(G[self.eq] - self.eq_target) / self.eq_tol))
        if len(self.ineq):
            v = max(v, float(np.max((self.sign * G[self.ineq] - self.offset) / self.ineq_tol)))
        return v

    def forget_best(self) -> None:
        """Start tracking the best point afresh (the parameters were changed, not the poses)."""
        self.best_x, self.best_f, self.best_viol = None, math.inf, math.inf

    def _note(self, x: np.ndarray, viol: float) -> None:
        """Keep the best point as NLopt does: feasible with lower f, else less infeasible."""
        feasible, best_feasible = viol <= 1.0, self.best_viol <= 1.0
        if (feasible and (not best_feasible or self._f < self.best_f)) or (
            not best_feasible and viol < self.best_viol
        ):
            self.best_x, self.best_f, self.best_viol = x.copy(), self._f, viol


def optimise(
    model: Model,
    selection: Selection,
    x_start: np.ndarray,
    settings: Settings,
    penalty: np.ndarray | None = None,
) -> Run:
    """Run NLopt once (eq. 3.4).

    Args:
        model: the problem's rows and objective.
        selection: hard rows (equalities and one-sided inequalities).
        x_start: (n,) start point.
        settings: back end and stopping criteria.
        penalty: rows whose violation (eq. 3.9, weighted to m/rad) is minimised instead
            of the distance (3.10); None minimises the distance (3.5).

    Returns:
        The best point found and why NLopt stopped.
    """
    import nlopt

    prob = _Problem(model, selection, penalty, settings)
    algorithm = nlopt.LD_SLSQP if settings.algorithm == "slsqp" else nlopt.LN_COBYLA
    opt = nlopt.opt(algorithm, model.size)
    prob.opt = opt
    opt.set_min_objective(prob.objective)
    K, nr = len(model.moving), model.param.size
    upper = np.tile(np.concatenate([np.full(3, np.inf), np.full(nr, model.param.bound)]), K)
    opt.set_lower_bounds(-upper)
    opt.set_upper_bounds(upper)
    if len(prob.eq):
        opt.add_equality_mconstraint(prob.equalities, prob.eq_tol)
    if len(prob.ineq):
        opt.add_inequality_mconstraint(prob.inequalities, prob.ineq_tol)
    opt.set_ftol_rel(settings.f_tol)
    opt.set_ftol_abs(settings.f_tol_abs)
    opt.set_xtol_rel(settings.x_tol)
    opt.set_xtol_abs(settings.x_tol_abs)
    if penalty is None:
        opt.set_stopval(settings.stopval * settings.stopval)
    else:  # a level's violation is as small as it needs to be
        opt.set_stopval((0.01 * _TOL_SHARE * settings.constraint_tol) ** 2)
    opt.set_maxtime(settings.max_time)
    if settings.max_evals:
        opt.set_maxeval(int(settings.max_evals))
    if settings.algorithm == "cobyla":
        opt.set_initial_step(_COBYLA_STEP)
    x = np.array(x_start, dtype=float)
    result, evaluations = "FAILURE", 0
    for attempt in range(1 + _RECENTRE):
        prob.edge_x = None
        prob.watch_edge = prob.watch_edge and attempt < _RECENTRE
        try:
            x = opt.optimize(x)
            result = _RESULT_NAMES.get(opt.last_optimize_result(), "FAILURE")
        except nlopt.RoundoffLimited:
            result = "ROUNDOFF_LIMITED"
        except nlopt.ForcedStop:
            result = "FORCED_STOP"
        except (nlopt.exception, RuntimeError, ValueError):  # SLSQP's own failures, bad rows
            result = "FAILURE"
        evaluations += opt.get_numevals()
        if prob.edge_x is None:
            if prob.best_x is not None:
                x = prob.best_x
            break
        # a rotation vector ran past a half turn: the same poses in shorter vectors, go on
        X = prob.edge_x.reshape(K, -1)
        x = np.concatenate([X[:, :3], model.param.recentred(X[:, 3:])], axis=1).ravel()
        prob.forget_best()
    G, _ = model.evaluate(x, jacobian=False)
    feasible = prob._violation(G) <= 1.0
    f = prob.best_f if prob.best_x is not None else math.inf
    return Run(x, f, result, evaluations, feasible)
