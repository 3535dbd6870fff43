"""The iterative constraint solver (thesis Section 3.5): NLopt over the poses of moving objects.

Modules, from the maths to the run:

- :mod:`~cstr.solver.iterative.parametrisation`: rotations as unit
  quaternions (``"quaternions"``) or rotation vectors (``"axis-angles"``);
- :mod:`~cstr.solver.iterative.blocks`: rows ``lb <= g <= ub`` with analytic
  gradients, batched (Table 3.3, in regular forms);
- :mod:`~cstr.solver.iterative.functions`: the table ``(geometries, type) ->
  blocks`` covering the whole catalogue;
- :mod:`~cstr.solver.iterative.model`: eqs. (3.4)/(3.5) over all moving
  objects jointly;
- :mod:`~cstr.solver.iterative.reduction`: redundant rows removed before NLopt;
- :mod:`~cstr.solver.iterative.optimizer`: one SLSQP or COBYLA run;
- :mod:`~cstr.solver.iterative.restoration`: a feasible start near the initial
  poses (damped Gauss-Newton) where SLSQP from the start would stall;
- :mod:`~cstr.solver.iterative.solver`: priorities (Algorithm 2), restarts, the
  :class:`~cstr.solver.solution.Solution`.

Evaluating the constraints for given poses (for solvers over other variables,
e.g. robot joints, that chain these rows with their own Jacobians)::

    from cstr.solver.iterative.model import Model
    from cstr.solver.iterative.parametrisation import PARAMETRISATIONS

    model = Model(problem, PARAMETRISATIONS["axis-angles"])   # once per problem
    x = model.x_at({obj: T_world_obj, ...})                   # (4, 4) world poses
    G, J_twist = model.evaluate_twist(x)                      # (M,), (M, 6 K)
    violated = (G < model.lb) | (G > model.ub)                # rows lb <= g <= ub

``model.moving`` lists the K moving objects (every constrained object but
``problem.fixed_id``); column block ``k`` of ``J_twist`` holds ``d g`` against
``moving[k]``'s world twist at its reference point (``reference``, default the
object's origin): the velocity of that point (3 columns, m) and the world
angular velocity (3 columns, rad), i.e. ``dP = phi x (P - u) + du`` for every
point ``P`` of the object. A robot whose tool is object ``k`` gives
``dg/dq = J_twist[:, 6k:6k+6] @ [J_v(u); J_omega]`` with its Jacobian of that
point's velocity and of the tool's angular velocity, both in the world frame.
``model.row_constraint`` maps rows to ``problem.constraints`` (-1: rows that
stand for several alignments together, :mod:`~cstr.solver.iterative.reduction`;
ignore them unless a selection asks for them), ``model.residuals(x)`` gives each
constraint's violation in m or rad, and ``model.tol_lb``/``tol_ub`` turn
``constraint-tol`` into per-row tolerances. ``Model.evaluate_lists`` (the
optimiser's hot path) is the same with the chain through the rotation
parametrisation done (``dg/dx``). Pass ``active`` (from
:meth:`Model.active_instances` of the rows you need) to evaluate fewer blocks.
Build a new :class:`Model` for new constraints; the compiled rows of a
constraints tuple are cached, so models differing only in poses are cheap.
"""

from cstr.solver.iterative.solver import solve

__all__ = ["solve"]
