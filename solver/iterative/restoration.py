"""Feasibility restoration: damped Gauss-Newton steps onto the hard rows of a selection.

When SLSQP stalls far from feasible from the initial poses (thesis eq. 3.5 from
``x = 0``; e.g. Table 4.5 D, the cup grasp, whose four distance bands linearise
badly far from the cup), :func:`restore` finds a point that satisfies the
selected rows, near the start, for a second SLSQP run to take from there. The
problem is unchanged (the objective is still the distance from the initial
poses); only the point SLSQP starts from differs.

Each step is the least-norm solution of the linearised violated rows,
``dx = -A^T (A A^T + mu I)^-1 r`` (Levenberg-Marquardt damping ``mu`` relative
to the mean of ``diag(A A^T)``): every equality row, and every inequality row
that is violated. A violated row of a band (both bounds finite) aims at
``_INSIDE`` of the band's width inside its bound, a one-sided row at its bound
plus its own tolerance: aiming at the bound itself makes the band's two sides
take turns being violated (the active set chatters), and the runs take about
twice as many steps. After each step, quaternions are rescaled to their
nominal norm and rotation vectors past a half turn shortened (the same
rotations).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from cstr.solver.iterative.model import Model
from cstr.solver.iterative.optimizer import row_tolerances
from cstr.solver.iterative.reduction import Selection

__all__ = ["Restored", "has_bands", "restore"]

_INSIDE = 0.5  # a violated band row aims this share of the band's width inside its bound
_DAMPING = 1e-2  # mu, relative to the mean of diag(A A^T)
_MAX_STEPS = 20  # Gauss-Newton steps at most
_PROGRESS = 0.9  # progress: the violation falls below this share of the least one so far
_PATIENCE = 100  # steps without progress after which the restoration gives up


class Restored(NamedTuple):
    """The outcome of :func:`restore`.

    Attributes:
        x: (n,) the least violating point visited.
        evaluations: row (and Jacobian) evaluations made.
        feasible: whether every selected row is within its tolerance at ``x``.
    """

    x: np.ndarray
    evaluations: int
    feasible: bool


def has_bands(selection: Selection) -> bool:
    """Whether some selected row has two finite bounds (a band: ``lb < g < ub``).

    The solver restores feasibility before its first SLSQP run on such selections.
    """
    return bool(np.intersect1d(selection.upper, selection.lower).size)


def restore(
    model: Model,
    selection: Selection,
    x_start: np.ndarray,
    constraint_tol: float,
) -> Restored:
    """Damped Gauss-Newton steps from ``x_start`` until the selected rows hold.

    Args:
        model: the problem's rows.
        selection: the hard rows (equalities and one-sided inequalities) and bounds.
        x_start: (n,) start point.
        constraint_tol: ``constraint-tol`` (m or rad); a row holds within NLopt's
            tolerance of it (:func:`~cstr.solver.iterative.optimizer.row_tolerances`).

    Returns:
        The least violating point visited, in units of the rows' tolerances.
    """
    lb, ub = selection.lb, selection.ub
    eq = selection.eq
    ineq = np.concatenate([selection.upper, selection.lower]).astype(int)
    n_up = len(selection.upper)
    sign = np.ones(len(ineq))
    sign[n_up:] = -1.0
    offset = np.concatenate([ub[selection.upper], -lb[selection.lower]])
    eq_tol, ineq_tol = row_tolerances(model, selection, constraint_tol)
    width = ub[ineq] - lb[ineq]
    margin = np.where(np.isfinite(width), _INSIDE * np.where(np.isfinite(width), width, 0.0),
                      ineq_tol)
    target = lb[eq]
    active = model.active_instances(np.concatenate([eq, ineq]))
    K, bs = len(model.moving), model.block_size
    quaternion = model.param.size == 4
    x = np.array(x_start, dtype=float)
    best_x, best = x, math.inf
    stale = 0
    evaluations = 0
    for _ in range(_MAX_STEPS + 1):
        _, _, G, J = model.evaluate_full(x, True, active)
        evaluations += 1
        r_eq = G[eq] - target
        v = sign * G[ineq] - offset
        viol = max(
            float(np.max(np.abs(r_eq) / eq_tol, initial=0.0)),
            float(np.max(v / ineq_tol, initial=0.0)),
        )
        if viol < best:
            best_x = x
            stale = 0 if viol < _PROGRESS * best else stale + 1
            best = viol
        else:
            stale += 1
        if viol <= 1.0 or stale >= _PATIENCE or evaluations > _MAX_STEPS:
            break
        hit = v > 0.0
        A = np.concatenate([J[eq], sign[hit, None] * J[ineq[hit]]])
        r = np.concatenate([r_eq, v[hit] + margin[hit]])
        AA = A @ A.T
        AA[np.diag_indices_from(AA)] += _DAMPING * max(float(np.trace(AA)) / len(AA), 1e-300)
        X = (x - A.T @ np.linalg.solve(AA, r)).reshape(K, bs)
        rho = X[:, 3:]
        if quaternion:  # the same rotations at the nominal norm |2 q| = 2
            rho *= model.param.identity()[3] / np.linalg.norm(rho, axis=1)[:, None]
        else:
            shorter = model.param.recentred(rho)
            if shorter is not None:
                X[:, 3:] = shorter
        x = X.ravel()
    return Restored(best_x, evaluations, best <= 1.0)
