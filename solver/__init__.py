"""The constraint engine: geometry, manifolds, constraints and the solvers."""
