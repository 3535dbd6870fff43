"""The numerical rank of a constraint Jacobian, which gives a solution's DoF.

A solution's local DoF is its free coordinates (6 per moving object, or the
joints) minus the rank of the Jacobian of the equality rows that hold there
(thesis Section 2.4: the nullspace of the active constraints). Singular values
at most ``RANK_TOL`` times the largest (or times 1, when the largest is
smaller) do not count.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg.lapack import dgesdd

__all__ = ["RANK_TOL", "rank", "singular_values"]

RANK_TOL = 1e-7
"""Relative singular value below which a direction counts as free."""


def singular_values(J: np.ndarray) -> np.ndarray:
    """Singular values of ``J`` (k, n), largest first: LAPACK's ``gesdd`` as numpy calls it.

    Called directly, it costs a third of :func:`numpy.linalg.svd` on the few rows of a task.
    """
    _, s, _, info = dgesdd(J, compute_uv=0)
    return s if info == 0 else np.linalg.svd(J, compute_uv=False)


def rank(J: np.ndarray) -> int:
    """Numerical rank of ``J`` (k, n), k >= 1: singular values above the :data:`RANK_TOL` floor."""
    s = singular_values(J).tolist()
    floor = RANK_TOL * max(1.0, s[0])
    return sum(1 for v in s if v > floor)
