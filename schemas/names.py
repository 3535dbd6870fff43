"""Names shared by the task/result models and the CLI, without importing pydantic.

The CLI builds its ``--solver`` choices from here at start-up, so this module
must stay free of heavy imports.
"""

from __future__ import annotations

__all__ = ["SOLVER_NAMES", "STATUSES", "SOLVED"]

SOLVER_NAMES: tuple[str, ...] = ("exact", "quaternions", "axis-angles", "hybrid")
"""Values of a task's ``solver`` key (thesis Section 3.7.2)."""

SOLVED = "solved"
"""The one status that means success (exit code 0)."""

STATUSES: tuple[str, ...] = (SOLVED, "inconsistent", "infeasible", "not_converged", "unsupported")
"""Values of a result's ``status`` key; every one but ``solved`` exits with code 1."""
