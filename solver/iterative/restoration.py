"""Feasibility restoration: damped Gauss-Newton steps onto the hard rows of a selection.

SLSQP from the initial poses (eq. 3.5 from ``x = 0``) does badly on bands of
lengths (:attr:`~cstr.solver.iterative.blocks.Block.curved`: a distance
between points, or of a point from an axis, between two bounds) when it starts
far from them: a lower bound on a length is not convex, the rows of nearby
points have nearly parallel gradients far away, and the quasi-Newton steps
overshoot; the run stalls at an infeasible point (Table 4.5 D, the cup grasp:
197 of 200 random starts). :func:`restore` finds a point that satisfies the
selected rows, near the start, and the SLSQP run starts there. The problem is
unchanged (the objective is still the distance from the initial poses); only
the point SLSQP starts from differs. The solver restores before the first run
when the selection has such bands, and after a direct run that stalled
otherwise (:mod:`cstr.solver.iterative.solver`).

Each step is the least-norm solution of the linearised violated rows,
``dx = -A^T (A A^T + mu I)^-1 r`` (Levenberg-Marquardt damping ``mu`` relative
to the mean of ``diag(A A^T)``): every equality row, and every inequality row
that is violated. A violated row of a band (both bounds finite) aims
``inside`` of the band's width inside the bound (default: its middle), a
one-sided row at its bound plus its own tolerance: aiming at the bound itself
makes the band's two sides take turns being violated (the active set chatters),
and on the cup grasp a third of the starts then stay infeasible after 20 steps.
Aiming past the middle leaves the linearisation error room before the far side
is hit: the restoration before the first run
(:data:`~cstr.solver.iterative.solver.RESTORED_INSIDE`, ``RESTORED_DAMPING``:
0.7 of the width, ``mu = 0.03`` rather than the middle and 0.01) takes the cup
grasp from 200 random starts to its optima in 11 evaluations in all (median,
both parametrisations; axis-angles took 13, quaternions 11), as near as before
(none farther than the exact solver's by 1e-6, on three seeds). After each step
the rotation parameters are put in their canonical form
(:meth:`~cstr.solver.iterative.parametrisation.Parametrisation.canonical`:
quaternions at their nominal norm, rotation vectors no longer than a half
turn; the same rotations).

Cup grasp from 200 random starts: within a thousand row tolerances after 4-6
evaluations (most often 5), then 7 SLSQP evaluations (median); the direct run
took 10 before it stalled, and Algorithm 2's runs after it about 27 more. The
last steps only shrink a small violation (the damping makes them converge
linearly), which SLSQP, started within a thousand row tolerances, removes as it
converges anyway: the solver passes
``near`` (:data:`~cstr.solver.iterative.solver.RESTORED_NEAR`) and the restoration stops
there, one evaluation fewer (median) with the same optima.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.linalg.lapack import dposv

from cstr.solver.iterative.model import Model
from cstr.solver.iterative.optimizer import row_tolerances
from cstr.solver.iterative.reduction import Selection

__all__ = ["Restored", "restore"]

_INSIDE = 0.5  # a violated band row aims this share of the band's width inside its bound
_DAMPING = 1e-2  # mu, relative to the mean of diag(A A^T)
_MAX_STEPS = 20  # Gauss-Newton steps at most


class Restored(NamedTuple):
    """The outcome of :func:`restore`.

    Attributes:
        x: (n,) the least violating point visited.
        evaluations: row (and Jacobian) evaluations made.
        feasible: whether every selected row is within ``near`` times its tolerance at
            ``x`` (``near = 1``: feasible).
        evaluated: :meth:`~cstr.solver.iterative.model.Model.evaluate_lists` at ``x``
            (with the Jacobian, on the selection's instances), for the SLSQP run that
            starts there; None if no point had finite rows.
    """

    x: np.ndarray
    evaluations: int
    feasible: bool
    evaluated: tuple | None


def restore(
    model: Model,
    selection: Selection,
    x_start: np.ndarray,
    constraint_tol: float,
    near: float = 1.0,
    inside: float = _INSIDE,
    damping: float = _DAMPING,
) -> Restored:
    """Damped Gauss-Newton steps from ``x_start`` until the selected rows hold.

    Args:
        model: the problem's rows.
        selection: the hard rows (equalities and one-sided inequalities) and bounds.
        x_start: (n,) start point.
        constraint_tol: ``constraint-tol`` (m or rad); a row holds within NLopt's
            tolerance of it (:func:`~cstr.solver.iterative.optimizer.row_tolerances`).
        near: stop once every selected row is within this many of its tolerances (1:
            feasible; the solver stops earlier and lets SLSQP close the rest).
        inside: share of a band's width inside its violated bound that the row aims at.
        damping: ``mu``, relative to the mean of ``diag(A A^T)``.

    Returns:
        The least violating point visited, in units of the rows' tolerances.
    """
    lb, ub = selection.lb, selection.ub
    eq = selection.eq.tolist()
    ineq = selection.upper.tolist() + selection.lower.tolist()
    n_up = len(selection.upper)
    sign = [1.0] * n_up + [-1.0] * len(selection.lower)
    offset = ub[selection.upper].tolist() + (-lb[selection.lower]).tolist()
    eq_tol, ineq_tol = row_tolerances(model, selection, constraint_tol)
    eq_inv = (1.0 / eq_tol).tolist()
    ineq_inv = (1.0 / ineq_tol).tolist()
    width = ub[ineq] - lb[ineq]
    band = np.isfinite(width)
    margin = np.where(band, inside * np.where(band, width, 0.0), ineq_tol).tolist()
    target = lb[eq].tolist()
    rows_ineq = list(zip(ineq, sign, offset, ineq_inv, margin, strict=True))
    rows_eq = list(zip(eq, target, eq_inv, strict=True))
    active = model.active_instances(np.concatenate([selection.eq, ineq]))
    bs, nr = model.block_size, model.param.size
    canonical = model.param.canonical
    x = np.array(x_start, dtype=float).tolist()
    best_x, best, best_full = x, math.inf, None
    evaluations = 0
    while True:
        full = model.evaluate_lists(np.array(x), True, active)
        _, _, G, J = full
        evaluations += 1
        A, r = [], []
        viol = 0.0
        for i, t, w in rows_eq:
            e = G[i] - t
            viol = max(viol, abs(e) * w)
            A.append(J[i])
            r.append(e)
        for i, s, o, w, m in rows_ineq:
            v = s * G[i] - o
            if v > 0.0:
                viol = max(viol, v * w)
                A.append(J[i] if s > 0 else [-a for a in J[i]])
                r.append(v + m)
        if viol < best:
            best_x, best, best_full = x, viol, full
        if viol <= near or evaluations > _MAX_STEPS:
            break
        step = _least_norm_step(A, r, damping)
        if step is None:
            break
        x = [a - d for a, d in zip(x, step, strict=True)]
        for k in range(bs - nr, len(x), bs):  # the same rotations, in canonical parameters
            x[k : k + nr] = canonical(x[k : k + nr])
    return Restored(np.array(best_x), evaluations, best <= near, best_full)


def _least_norm_step(
    A: list[list[float]], r: list[float], damping: float = _DAMPING
) -> list[float] | None:
    """``A^T (A A^T + mu I)^-1 r`` (n,) for rows ``A`` (k, n) and residuals ``r`` (k,).

    ``A A^T + mu I`` is positive definite: LAPACK's Cholesky solve (``dposv``) takes it
    with less overhead than :func:`numpy.linalg.solve`.
    """
    a = np.array(A)
    N = a @ a.T
    N.flat[:: len(N) + 1] += damping * max(float(N.trace()) / len(N), 1e-300)
    _, z, info = dposv(N, r)
    if info:  # not positive definite: non-finite rows
        return None
    return (z @ a).tolist()
