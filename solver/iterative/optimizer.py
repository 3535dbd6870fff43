"""One NLopt run: SLSQP or COBYLA on a selection of rows (thesis eqs. 3.4, 3.5, 3.10).

:func:`optimise` minimises either the distance from the initial poses
(eq. 3.5, ``||delta x||**2``) or the penalty of eq. (3.9) on a set of soft
rows, subject to the selected hard rows (:mod:`cstr.solver.iterative.reduction`),
with the stopping criteria of thesis Section 3.5.4 (:class:`Settings`).

NLopt is handed half the squared distance, ``||delta x||**2 / 2``: its Hessian at
the start is then the identity (translations, rotation vectors and the doubled
quaternions alike), which is the quasi-Newton matrix SLSQP starts from, and
SLSQP needs about a third fewer evaluations than on ``||delta x||**2`` (Table
4.5 A-C, E, F). ``stopval`` and ``f-tol-abs`` are halved with it, so they keep
their meaning on ``||delta x||``.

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

NLopt never stops SLSQP at an infeasible stationary point (its tolerances
apply only at feasible points): a run that lands on one (e.g. the cup grasp,
Table 4.5 D, with the gripper facing away from the cup) would search on until
``max-time``. A run whose least violation has not fallen by ``_STALL_GAIN``
for ``_STALL_EVALS`` evaluations while it exceeds ``_STALL_FAR`` row tolerances
(far from feasible; slow convergence near a solution goes on), or for
``_STALL_BACKTRACKS`` SLSQP line-search points in a row (points at which it
asks for no gradient: it is shrinking a step that did not pay), is stopped (result
``STALLED``); the caller restores feasibility and runs again
(:mod:`cstr.solver.iterative.restoration`), or goes on with the task
priorities (Algorithm 2), whose penalty runs leave such points. A run may
start from a point already evaluated (``optimise(evaluated=...)``, the
restoration's last point): NLopt's first evaluation is then not repeated.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from cstr.solver.iterative.model import Model
from cstr.solver.iterative.parametrisation import Parametrisation
from cstr.solver.iterative.reduction import Selection

__all__ = ["Settings", "Run", "optimise", "row_tolerances", "STOPPED_EARLY", "ALGORITHMS"]

ALGORITHMS = ("slsqp", "cobyla")
"""Back ends, by their ``solver-params.algorithm`` name."""

STOPPED_EARLY = frozenset({"MAXTIME_REACHED", "MAXEVAL_REACHED"})
"""Results that mean NLopt ran out of time or evaluations."""

_TOL_SHARE = 0.5  # NLopt's row tolerance, as a share of constraint-tol (in m/rad)
_COBYLA_STEP = 0.1  # initial step of COBYLA (m, or the rotation parameters' units)
_RECENTRE = 3  # extra runs after moving rotation parameters off the edge of their chart
_SQRT_FLOOR = 1e-18  # floor under 1 - cos**2, whose square root the penalty's acos needs
_DISTANCE_SCALE = 0.5  # NLopt minimises this times ||delta x||**2 (Hessian I at the start)
_STALL_EVALS = 15  # evaluations without progress after which an infeasible run is stopped
_STALL_GAIN = 0.99  # progress: the least violation falls below this share of its last value
_STALL_FAR = 1e3  # only runs whose least violation exceeds this many row tolerances stall
_STALL_BACKTRACKS = 2  # ... or that many line-search points (no gradient asked) in a row


class Settings(NamedTuple):
    """Stopping criteria and back end (``solver-params``, thesis Section 3.5.4).

    ``stopval`` is on the distance ``||delta x||`` (eq. 3.5, metres with radians
    weighted in). ``f_tol``/``f_tol_abs`` are the relative/absolute tolerances on
    ``||delta x||**2``, or on the penalty sum of eq. 3.9 in a priority level.
    ``max_time`` (s) and ``max_evals`` limit each NLopt run.
    """

    algorithm: str = "slsqp"
    f_tol: float = 1e-8
    f_tol_abs: float = 1e-14
    x_tol: float = 1e-8
    x_tol_abs: float = 1e-10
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
        jacobian: ``dg/dx`` of every row at ``x`` (lists; rows of blocks the run did not
            use are 0), when NLopt asked for it there; else None.
    """

    x: np.ndarray
    f: float
    result: str
    evaluations: int
    feasible: bool
    jacobian: list[list[float]] | None = None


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


def row_tolerances(
    model: Model, selection: Selection, constraint_tol: float
) -> tuple[np.ndarray, np.ndarray]:
    """NLopt's tolerances of the selected rows, in the rows' own units (module docstring).

    Returns:
        ``(eq_tol, ineq_tol)``: (k_eq,) for ``selection.eq`` and (k_ineq,) for
        ``selection.upper`` then ``selection.lower``.
    """
    ctol = _TOL_SHARE * constraint_tol
    tol_lb, tol_ub = model.tol_lb, model.tol_ub
    eq = selection.eq
    eq_tol = ctol * np.minimum(tol_lb[eq], tol_ub[eq])
    ineq_tol = ctol * np.concatenate([tol_ub[selection.upper], tol_lb[selection.lower]])
    return eq_tol, ineq_tol


def _penalty_row(model: Model, r: int, lb: float, ub: float) -> tuple:
    """``(row, measure, lo, hi, scale)``: the row's bounds in m or rad, for eq. (3.9)."""
    block = model.block_of_row(r)
    if block.measure == "acos":  # the angle grows as the cosine falls
        lo = math.acos(max(-1.0, min(1.0, ub))) if ub < math.inf else -math.inf
        hi = math.acos(max(-1.0, min(1.0, lb))) if lb > -math.inf else math.inf
        return (r, "acos", lo, hi, 1.0)
    scale = block.scale(0.0)
    return (r, "linear", lb / scale, ub / scale, scale)


def _measured(measure: str, g: float, scale: float) -> tuple[float, float]:
    """A row value in m or rad, and its derivative against the row."""
    if measure == "acos":
        c = max(-1.0, min(1.0, g))
        return math.acos(c), -1.0 / math.sqrt(max(1.0 - c * c, _SQRT_FLOOR))
    return g / scale, 1.0 / scale


def _picker(rows: list[int]) -> Callable[[list], tuple]:
    """``seq -> (seq[r] for r in rows)`` as a tuple, one C call (:func:`operator.itemgetter`)."""
    if len(rows) == 1:
        (r,) = rows
        return lambda seq: (seq[r],)
    return operator.itemgetter(*rows) if rows else lambda seq: ()


class _Problem:
    """NLopt callbacks over one model, sharing one evaluation per point.

    The rows arrive as Python lists (:meth:`Model.evaluate_lists`): on the few rows of
    a typical task, list arithmetic costs less than numpy's per-call overhead.
    """

    def __init__(
        self,
        model: Model,
        selection: Selection,
        penalty: np.ndarray | None,
        settings: Settings,
    ) -> None:
        self.model = model
        lb, ub = selection.lb, selection.ub
        # equalities g_r - lb_r = 0; inequalities s (g_r - bound) <= 0, s = +1 (upper), -1 (lower)
        self.eq = selection.eq.tolist()
        self.eq_target = lb[selection.eq].tolist()
        self.ineq = selection.upper.tolist() + selection.lower.tolist()
        self.sign = [1.0] * len(selection.upper) + [-1.0] * len(selection.lower)
        self.offset = ub[selection.upper].tolist() + (-lb[selection.lower]).tolist()
        self.eq_tol, self.ineq_tol = row_tolerances(model, selection, settings.constraint_tol)
        self.eq_inv_tol = (1.0 / self.eq_tol).tolist()
        self.ineq_inv_tol = (1.0 / self.ineq_tol).tolist()
        self.n_upper = len(selection.upper)
        self._pick_eq, self._pick_ineq = _picker(self.eq), _picker(self.ineq)
        used = [selection.eq, selection.upper, selection.lower]
        used += [] if penalty is None else [penalty]
        self.active = model.active_instances(np.concatenate(used))
        self.penalty = None
        if penalty is not None:
            self.penalty = [
                _penalty_row(model, int(r), float(lb[r]), float(ub[r])) for r in penalty
            ]
        self._key: bytes | None = None
        self._full: tuple | None = None
        self._has_jacobian = False
        self.best_x: np.ndarray | None = None
        self.best_f = math.inf
        self.best_viol = math.inf
        self.best_jacobian: list[list[float]] | None = None
        self._f = math.inf
        self._eq_viol = self._ineq_viol = 0.0
        self._eq_at: bytes | None = None  # the point (x.tobytes()) these violations are at
        self._ineq_at: bytes | None = None
        self._noted_at: bytes | None = None
        self._stall_ref = math.inf  # least violation when progress was last made
        self._stall_count = 0
        self._backtracks = 0  # points since then at which NLopt asked for no gradient
        self._gradient_asked = True
        self.stalled = False
        self.stall_evals: float = _STALL_EVALS
        self.K = len(model.moving)
        self.watch_edge = type(model.param).near_edge is not Parametrisation.near_edge
        self.edge_x: np.ndarray | None = None
        self.opt = None
        self.derivatives = settings.algorithm == "slsqp"  # whether NLopt asks for gradients

    def full(self, x: np.ndarray, jacobian: bool) -> tuple:
        """``(f, grad f, G, J)`` at ``x`` as lists, evaluated once per point.

        With SLSQP the Jacobian is computed at every point, asked for or not: NLopt's SLSQP
        asks for gradients at almost every point, and a line-search point it evaluated
        without them and then accepts is asked for again, with them, at the same ``x``;
        the Jacobian costs about a third of an evaluation, a second evaluation all of it.
        """
        key = x.tobytes()
        if key != self._key or (jacobian and not self._has_jacobian):
            jacobian = jacobian or self.derivatives
            self._full = self.model.evaluate_lists(x, jacobian, self.active)
            self._key, self._has_jacobian = key, jacobian
        return self._full

    def objective(self, x: np.ndarray, grad: np.ndarray) -> float:
        if x.tobytes() != self._key:  # a new point (NLopt asks for the objective first)
            if not math.isfinite(x @ x):  # a degenerate SLSQP step: keep the best point so far
                self.opt.force_stop()
                return math.inf
            if self.watch_edge and self.model.param.near_edge(x.tolist(), self.model.block_size):
                self.edge_x = x.copy()
                self.opt.force_stop()
        asked = grad.size > 0
        self._gradient_asked = asked
        f, fgrad, G, J = self.full(x, asked)
        if self.penalty is None:  # NLopt minimises _DISTANCE_SCALE ||delta x||**2
            self._f = f
            if asked:
                np.multiply(fgrad, _DISTANCE_SCALE, out=grad)
            if not self.eq and not self.ineq:
                self._note(x, 0.0)
            return _DISTANCE_SCALE * f
        else:  # eq. (3.9), each row's excess in m or rad
            f = 0.0
            total = [0.0] * len(x) if grad.size else None
            for r, measure, lo, hi, scale in self.penalty:
                m, dm = _measured(measure, G[r], scale)
                if m > hi:
                    excess = m - hi
                elif m < lo:
                    excess = m - lo
                else:
                    continue
                f += excess * excess
                if total is not None:
                    coef = 2.0 * excess * dm
                    total = [t + coef * j for t, j in zip(total, J[r], strict=True)]
            if total is not None:
                grad[:] = total
        self._f = f
        if not self.eq and not self.ineq:
            self._note(x, 0.0)
        return f

    def equalities(self, result: np.ndarray, x: np.ndarray, grad: np.ndarray) -> None:
        _, _, G, J = self.full(x, grad.size > 0)
        r = [g - t for g, t in zip(self._pick_eq(G), self.eq_target, strict=True)]
        result[:] = r
        if grad.size:
            grad[:] = self._pick_eq(J)
        self._eq_viol = max([abs(v) * w for v, w in zip(r, self.eq_inv_tol, strict=True)])
        self._eq_at = self._key
        self._note_if_complete(x)

    def inequalities(self, result: np.ndarray, x: np.ndarray, grad: np.ndarray) -> None:
        _, _, G, J = self.full(x, grad.size > 0)
        r = [
            s * g - o
            for g, s, o in zip(self._pick_ineq(G), self.sign, self.offset, strict=True)
        ]
        result[:] = r
        if grad.size:
            grad[:] = self._pick_ineq(J)
            if self.n_upper < len(self.ineq):  # g >= lb is written -g <= -lb
                grad[self.n_upper :] *= -1.0
        self._ineq_viol = max([v * w for v, w in zip(r, self.ineq_inv_tol, strict=True)])
        self._ineq_at = self._key
        self._note_if_complete(x)

    def _note_if_complete(self, x: np.ndarray) -> None:
        """:meth:`_note` once both kinds of rows have been evaluated at this point.

        SLSQP asks for the equalities first, COBYLA for the inequalities first; a point
        evaluated twice (SLSQP's gradient call) is noted once.
        """
        key = self._key
        if (self.eq and self._eq_at != key) or (self.ineq and self._ineq_at != key):
            return
        if key == self._noted_at:
            return
        self._noted_at = key
        eq = self._eq_viol if self.eq else 0.0
        self._note(x, max(eq, self._ineq_viol) if self.ineq else eq)

    def _violation(self, G: list[float]) -> float:
        """Largest row violation in units of its tolerance (<= 1: feasible)."""
        v = 0.0
        for i, t, w in zip(self.eq, self.eq_target, self.eq_inv_tol, strict=True):
            v = max(v, abs(G[i] - t) * w)
        for i, s, o, w in zip(self.ineq, self.sign, self.offset, self.ineq_inv_tol, strict=True):
            v = max(v, (s * G[i] - o) * w)
        return v

    def forget_best(self) -> None:
        """Start tracking the best point afresh (the parameters were changed, not the poses)."""
        self.best_x, self.best_f, self.best_viol = None, math.inf, math.inf
        self.best_jacobian = None
        self._stall_count = self._backtracks = 0  # (same poses, same violations)

    def _note(self, x: np.ndarray, viol: float) -> None:
        """Keep the best point as NLopt does: feasible with lower f, else less infeasible.

        Also stops the run when it stalls infeasible (see the module docstring).
        """
        feasible, best_feasible = viol <= 1.0, self.best_viol <= 1.0
        if viol < _STALL_GAIN * self._stall_ref:
            self._stall_ref, self._stall_count, self._backtracks = viol, 0, 0
        elif self._stall_ref > _STALL_FAR:
            self._stall_count += 1
            self._backtracks = 0 if self._gradient_asked else self._backtracks + 1
            stalled = self._stall_count >= self.stall_evals
            stalled |= (  # (SLSQP only: COBYLA never asks for gradients)
                self.derivatives
                and self.stall_evals < math.inf
                and self._backtracks >= _STALL_BACKTRACKS
            )
            if stalled and self.opt is not None:
                self.stalled = True
                self.opt.force_stop()
        if (feasible and (not best_feasible or self._f < self.best_f)) or (
            not best_feasible and viol < self.best_viol
        ):
            self.best_x, self.best_f, self.best_viol = x.copy(), self._f, viol
            self.best_jacobian = self._full[3] if self._full is not None else None

    def final_violation(self, x: np.ndarray) -> float:
        """:meth:`_violation` at ``x`` (the tracked value when ``x`` is the best point)."""
        if self.best_x is not None and x is self.best_x:
            return self.best_viol
        return self._violation(self.full(x, False)[2])


def optimise(
    model: Model,
    selection: Selection,
    x_start: np.ndarray,
    settings: Settings,
    penalty: np.ndarray | None = None,
    stall: bool = True,
    evaluated: tuple | None = None,
) -> Run:
    """Run NLopt once (eq. 3.4).

    The penalty of eq. (3.9) sums the squared excess of each soft row over its bounds,
    measured in metres or radians (:attr:`Block.measure`), so that every term is
    about quadratic in the pose and the levels are weighed in the units users read.

    Args:
        model: the problem's rows and objective.
        selection: hard rows (equalities and one-sided inequalities).
        x_start: (n,) start point.
        settings: back end and stopping criteria.
        penalty: rows whose violation (eq. 3.9, weighted to m/rad) is minimised instead
            of the distance (3.10); None minimises the distance (3.5).
        stall: whether a run that stalls far from feasible is stopped (module docstring).
        evaluated: :meth:`Model.evaluate_lists` at ``x_start`` (with the Jacobian, on the
            instances of the selection's rows), if already known; NLopt's first point.

    Returns:
        The best point found and why NLopt stopped.
    """
    import nlopt

    prob = _Problem(model, selection, penalty, settings)
    prob.stall_evals = _STALL_EVALS if stall else math.inf
    x = np.array(x_start, dtype=float)
    if evaluated is not None and penalty is None:
        prob._key, prob._full, prob._has_jacobian = x.tobytes(), evaluated, True
    algorithm = nlopt.LD_SLSQP if settings.algorithm == "slsqp" else nlopt.LN_COBYLA
    opt = nlopt.opt(algorithm, model.size)
    prob.opt = opt
    opt.set_min_objective(prob.objective)
    K, nr = len(model.moving), model.param.size
    if math.isfinite(model.param.bound):  # (NLopt's default bounds are infinite)
        upper = np.tile(np.concatenate([np.full(3, np.inf), np.full(nr, model.param.bound)]), K)
        opt.set_lower_bounds(-upper)
        opt.set_upper_bounds(upper)
    if prob.eq:
        opt.add_equality_mconstraint(prob.equalities, prob.eq_tol)
    if prob.ineq:
        opt.add_inequality_mconstraint(prob.inequalities, prob.ineq_tol)
    opt.set_ftol_rel(settings.f_tol)
    opt.set_ftol_abs(settings.f_tol_abs * (_DISTANCE_SCALE if penalty is None else 1.0))
    opt.set_xtol_rel(settings.x_tol)
    opt.set_xtol_abs(settings.x_tol_abs)
    if penalty is None:
        opt.set_stopval(_DISTANCE_SCALE * settings.stopval * settings.stopval)
    else:  # a level's violation is as small as it needs to be
        opt.set_stopval((0.01 * _TOL_SHARE * settings.constraint_tol) ** 2)
    opt.set_maxtime(settings.max_time)
    if settings.max_evals:
        opt.set_maxeval(int(settings.max_evals))
    if settings.algorithm == "cobyla":
        opt.set_initial_step(_COBYLA_STEP)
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
            result = "STALLED" if prob.stalled else "FORCED_STOP"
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
    feasible = prob.final_violation(x) <= 1.0
    f = prob.best_f if prob.best_x is not None else math.inf
    jacobian = prob.best_jacobian if x is prob.best_x else None
    return Run(x, f, result, evaluations, feasible, jacobian)
