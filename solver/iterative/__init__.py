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
- :mod:`~cstr.solver.iterative.solver`: priorities (Algorithm 2), restarts, the
  :class:`~cstr.solver.solution.Solution`.
"""

from cstr.solver.iterative.solver import solve

__all__ = ["solve"]
