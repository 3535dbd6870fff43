"""Yoshikawa's manipulability measure and its gradient (thesis Section 2.5.4, Table 2.6).

``w(q) = sqrt(det(J J^T))`` of a frame's world-aligned Jacobian: the full
(6, n) one (mixed units: m and rad per joint unit) or its position part
(3, n). ``w`` is the volume factor of the velocity ellipsoid of eq. 2.7 and
equals the product of ``J``'s singular values ``s_1 ... s_m``.

Gradient. With ``J = U diag(s) V^T`` (thin SVD) and ``H_i = dJ/dq_i``
(:func:`cstr.solver.robot.kinematics.jacobian_derivative`),
``dw/dq_i = sum_k (prod_{l != k} s_l) u_k^T H_i v_k``; where ``J`` has full
rank this is ``w tr((J J^T)^{-1} H_i J^T)``. The product form needs no
inverse, so it stays finite at a singularity (where ``w = 0``).
"""

from __future__ import annotations

import numpy as np

from cstr.solver.errors import InputError
from cstr.solver.robot.kinematics import Kinematics
from cstr.solver.robot.terms import Objective, Term

__all__ = [
    "manipulability",
    "manipulability_gradient",
    "ManipulabilityObjective",
    "MinManipulability",
    "MANIPULABILITY_FORMS",
]

#: Costs the objective can minimise: Table 2.6's ``1/(1 + w)``, ``-w`` or ``-log w``.
MANIPULABILITY_FORMS = ("inverse", "negative", "log")

_PARTS = {"full": slice(0, 6), "position": slice(0, 3)}


def _others_product(s: np.ndarray) -> np.ndarray:
    """``prod_{l != k} s_l`` for each ``k``, without dividing by ``s_k``."""
    before = np.concatenate(([1.0], np.cumprod(s[:-1])))
    after = np.concatenate((np.cumprod(s[::-1][:-1])[::-1], [1.0]))
    return before * after


def manipulability(jacobian: np.ndarray) -> float:
    """``sqrt(det(J J^T))`` of a (m, n) Jacobian, m <= n, as the product of its singular values."""
    return float(np.prod(np.linalg.svd(jacobian, compute_uv=False)))


def manipulability_gradient(
    jacobian: np.ndarray, derivative: np.ndarray
) -> tuple[float, np.ndarray]:
    """Manipulability and its gradient.

    Args:
        jacobian: (m, n) Jacobian, m <= n.
        derivative: (m, n, n) ``H[:, j, i] = dJ[:, j]/dq_i``.

    Returns:
        ``(w, dw/dq)`` with ``dw/dq`` of shape (n,).
    """
    u, s, vt = np.linalg.svd(jacobian, full_matrices=False)
    return float(np.prod(s)), _gradient_from_svd(u, s, vt, derivative)


def _gradient_from_svd(
    u: np.ndarray, s: np.ndarray, vt: np.ndarray, derivative: np.ndarray
) -> np.ndarray:
    """``dw/dq_i = sum_ab C_ab H_ab,i`` with ``C = sum_k (prod_{l != k} s_l) u_k v_k^T``."""
    coefficients = (u * _others_product(s)) @ vt  # (m, n)
    m, n = coefficients.shape
    return coefficients.reshape(m * n) @ derivative.reshape(m * n, n)


class _FrameManipulability:
    """Shared set-up: frame, Jacobian part, evaluation of ``(w, dw/dq)``."""

    def _setup(self, kinematics: Kinematics, frame: str | int, part: str) -> None:
        if part not in _PARTS:
            raise InputError(f"unknown Jacobian part {part!r}; available: " + ", ".join(_PARTS))
        rows = _PARTS[part].stop - _PARTS[part].start
        if kinematics.n < rows:
            raise InputError(
                f"manipulability of the {part} Jacobian needs at least {rows} joints, "
                f"the robot has {kinematics.n}"
            )
        self.kinematics = kinematics
        self.frame = kinematics.frame_id(frame)
        self.part = part
        self._rows = _PARTS[part]

    def measure(self, q: np.ndarray) -> float:
        """Yoshikawa's ``w(q)`` of the frame's Jacobian (part)."""
        return self._svd(q)[3]

    def measure_and_gradient(self, q: np.ndarray) -> tuple[float, np.ndarray]:
        """``(w(q), dw/dq (n,))``."""
        return self.kinematics.memo(q, (self, "gradient"), lambda: self._gradient(q))

    def _svd(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        def compute() -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
            u, s, vt = np.linalg.svd(
                self.kinematics.jacobian(q, self.frame)[self._rows], full_matrices=False
            )
            return u, s, vt, float(np.prod(s))

        return self.kinematics.memo(q, (self, "svd"), compute)

    def _gradient(self, q: np.ndarray) -> tuple[float, np.ndarray]:
        u, s, vt, w = self._svd(q)
        derivative = self.kinematics.jacobian_derivative(q, self.frame)[self._rows]
        return w, _gradient_from_svd(u, s, vt, derivative)


class ManipulabilityObjective(_FrameManipulability, Objective):
    """Maximise manipulability of a frame, as a cost to minimise.

    ``form`` chooses the cost: ``"inverse"`` ``1/(1 + w)`` (Table 2.6),
    ``"negative"`` ``-w``, or ``"log"`` ``-log w`` (value ``inf`` and gradient
    NaN where ``w = 0``: start a solver using it away from singularities).

    Args:
        kinematics: the robot's shared kinematics state.
        frame: the frame's name or index (usually the tool frame).
        part: ``"full"`` (6, n) Jacobian or ``"position"`` (3, n).
        form: one of :data:`MANIPULABILITY_FORMS`.
        name: the name reported for the objective.

    Raises:
        InputError: unknown ``part`` or ``form``, or fewer joints than Jacobian rows.
        UnknownFrame: ``frame`` is not a frame of the model.
    """

    def __init__(
        self,
        kinematics: Kinematics,
        frame: str | int,
        part: str = "full",
        form: str = "inverse",
        name: str = "manipulability",
    ) -> None:
        if form not in MANIPULABILITY_FORMS:
            raise InputError(
                f"unknown manipulability form {form!r}; available: "
                + ", ".join(MANIPULABILITY_FORMS)
            )
        self._setup(kinematics, frame, part)
        self.form = form
        self.name = name

    def value(self, q: np.ndarray) -> float:
        """The cost at ``q``."""
        w = self.measure(q)
        if self.form == "inverse":
            return 1.0 / (1.0 + w)
        if self.form == "negative":
            return -w
        return -np.log(w) if w > 0 else np.inf

    def gradient(self, q: np.ndarray) -> np.ndarray:
        """Gradient of the cost (n,)."""
        w, dw = self.measure_and_gradient(q)
        if self.form == "inverse":
            return -dw / (1.0 + w) ** 2
        if self.form == "negative":
            return -dw
        return -dw / w if w > 0 else np.full_like(dw, np.nan)


class MinManipulability(_FrameManipulability, Term):
    """The constraint ``w(q) >= w_min`` (one row, ``g = w``).

    Args:
        kinematics: the robot's shared kinematics state.
        frame: the frame's name or index.
        minimum: ``w_min`` (units of ``w``: m^3 for the position part).
        part: ``"full"`` or ``"position"``.
        name: the name reported for the term.
    """

    def __init__(
        self,
        kinematics: Kinematics,
        frame: str | int,
        minimum: float,
        part: str = "full",
        name: str = "min_manipulability",
    ) -> None:
        self._setup(kinematics, frame, part)
        self.name = name
        self.size = 1
        self.lower = np.array([float(minimum)])
        self.upper = np.array([np.inf])

    def value(self, q: np.ndarray) -> np.ndarray:
        """``[w(q)]``: (1,)."""
        return np.array([self.measure(q)])

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """``[dw/dq]``: (1, n)."""
        return self.measure_and_gradient(q)[1][None, :]
