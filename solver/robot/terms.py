"""Base classes of the robot/environment terms: constraints ``lb <= g(q) <= ub`` and objectives.

The constraints of thesis Table 2.6 (joint, velocity, whole-body and
manipulability limits; eqs. 2.3 and 2.4) and the objectives of the
configuration-space solver (eq. 3.8) all have one shape, so the solver adapts
them without knowing which is which (pink-style: subclasses write only the
maths).

- :class:`Term`: ``size`` rows ``g(q)`` (``value``), their Jacobian (size, n)
  (``jacobian``) and bounds ``lower``/``upper`` (size,), ``+-inf`` for a side
  without a bound.
- :class:`Objective`: a scalar ``f(q)`` to minimise (``value``) and its
  gradient (n,) (``gradient``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence

import numpy as np

from cstr.solver.errors import InputError

__all__ = ["Term", "Objective", "WeightedSum"]


class Term(ABC):
    """A constraint ``lower <= g(q) <= upper`` with ``g: R^n -> R^size``.

    Subclasses set ``name``, ``size``, ``lower`` and ``upper`` and implement
    :meth:`value` and :meth:`jacobian`.
    """

    name: str
    size: int
    lower: np.ndarray
    upper: np.ndarray

    @abstractmethod
    def value(self, q: np.ndarray) -> np.ndarray:
        """``g(q)``: (size,)."""

    @abstractmethod
    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """``dg/dq``: (size, n)."""

    def violation(self, q: np.ndarray) -> np.ndarray:
        """How far each row is outside its bounds, in the units of ``g``: (size,), >= 0."""
        g = self.value(q)
        return np.maximum(np.maximum(self.lower - g, g - self.upper), 0.0)

    def satisfied(self, q: np.ndarray, tolerance: float = 0.0) -> bool:
        """Whether every row is within its bounds up to ``tolerance``."""
        return bool(np.all(self.violation(q) <= tolerance))

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r}, size={self.size})"


class Objective(ABC):
    """A scalar cost ``f(q)`` to minimise, with its gradient."""

    name: str

    @abstractmethod
    def value(self, q: np.ndarray) -> float:
        """``f(q)``."""

    @abstractmethod
    def gradient(self, q: np.ndarray) -> np.ndarray:
        """``df/dq``: (n,)."""

    def value_and_gradient(self, q: np.ndarray) -> tuple[float, np.ndarray]:
        """``f(q)`` and ``df/dq`` (n,) together (what a solver's objective asks for).

        Subclasses whose value and gradient share work override it with the same
        figures as :meth:`value` and :meth:`gradient`.
        """
        return self.value(q), self.gradient(q)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r})"


class WeightedSum(Objective):
    """``sum_k w_k f_k(q)`` of several objectives.

    Args:
        objectives: the terms ``f_k``.
        weights: one weight per objective (all 1 when omitted).
        name: the name reported for the sum.

    Raises:
        InputError: no objectives, or a weight count that does not match.
    """

    def __init__(
        self,
        objectives: Sequence[Objective],
        weights: Sequence[float] | None = None,
        name: str = "weighted_sum",
    ) -> None:
        self.objectives = tuple(objectives)
        if not self.objectives:
            raise InputError("a weighted sum needs at least one objective")
        self.weights = (
            np.ones(len(self.objectives)) if weights is None else np.asarray(weights, dtype=float)
        )
        if self.weights.shape != (len(self.objectives),):
            raise InputError(f"{len(self.objectives)} objectives but {self.weights.size} weights")
        self.name = name

    def value(self, q: np.ndarray) -> float:
        """Weighted sum of the objectives' values."""
        pairs = zip(self.weights, self.objectives, strict=True)
        return float(sum(w * f.value(q) for w, f in pairs))

    def gradient(self, q: np.ndarray) -> np.ndarray:
        """Weighted sum of the objectives' gradients: (n,)."""
        return sum(w * f.gradient(q) for w, f in zip(self.weights, self.objectives, strict=True))
