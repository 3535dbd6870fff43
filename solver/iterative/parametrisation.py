"""Rotation parametrisations of the iterative solver: unit quaternions and rotation vectors.

The iterative solver optimises, for every moving object, a rotation *relative
to its initial one*: ``R = R_delta(rho) @ R_init`` (thesis Section 3.5.1,
``v = delta x``), so ``rho = identity()`` is the starting pose. Each
parametrisation gives, for a batch of K parameter vectors:

- the rotation matrices ``R_delta`` (K, 3, 3);
- the *angular Jacobian* ``J_w`` (K, 3, n): the world-frame angular velocity
  produced by a change of the parameters, ``w = J_w @ d rho``. Every
  constraint gradient is first written against a small world rotation ``phi``
  (``R -> exp([phi]x) R``) and then chained through ``J_w``, so the constraint
  code never depends on the parametrisation;
- the rotation cost, the squared angle of ``R_delta`` (the rotation term of
  the objective ``||delta x||**2``, eq. 3.5), and its gradient. Whatever the
  parametrisation, the gradient of ``angle**2`` against a world rotation
  ``phi`` is ``2 e``, ``e`` the rotation vector of ``R_delta`` (``e`` is a
  fixed vector of the Jacobians of SO(3)), so ``d cost / d rho = 2 J_w^T e``:
  both parametrisations minimise the same objective.

``"quaternions"``: ``rho = 2 q``, ``q = (x, y, z, w)`` (4 numbers, thesis
Section 2.2), normalised inside (``R = R(rho / |rho|)``), so every ``rho`` is a
valid rotation; the cost adds ``(|rho|**2 / 4 - 1)**2``, which keeps ``|q|``
near 1. The factor 2 gives the objective the Hessian ``2 I`` at the identity,
as for translations and rotation vectors, which is what SLSQP's quasi-Newton
start assumes (with ``q`` itself it would be ``8 I``: more iterations).

``"axis-angles"``: ``rho = r``, the rotation vector (axis times angle, 3
numbers; thesis Section 3.5 writes the axis and the angle separately);
``J_w`` is the left Jacobian of SO(3). The optimiser keeps
each component of ``r`` within ``[-3.6, 3.6]``: that box holds every rotation
vector of angle at most pi, with room to pass a little beyond a half turn,
and keeps ``|r| < 2 pi``, where the parametrisation is singular (quaternions
have no such limit).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Mapping
from types import MappingProxyType

import numpy as np

from cstr.solver.geometry.rotations import matrix_to_rotvec, rotvec_to_matrix

__all__ = [
    "Matrix3",
    "Parametrisation",
    "Quaternion",
    "RotationVector",
    "PARAMETRISATIONS",
]

_SMALL_ANGLE = 1e-4  # below this angle (rad) the rotation-vector formulas use their series
_EDGE_SQ = (math.pi + 0.25) ** 2  # |r|**2 past which a rotation-vector run is recentred
_Q_SCALE = 2.0  # quaternion variables are 2 q (see the module docstring)
_Q_SCALE2 = _Q_SCALE * _Q_SCALE


def _skew(v: np.ndarray) -> np.ndarray:
    """(K, 3) -> (K, 3, 3) cross-product matrices."""
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


Matrix3 = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]
"""A 3x3 matrix as three row tuples."""


def _cost_gradient(Jw: list[list[float]], e: tuple[float, float, float]) -> list[float]:
    """``2 J_w^T e``."""
    J0, J1, J2 = Jw
    return [2.0 * (J0[j] * e[0] + J1[j] * e[1] + J2[j] * e[2]) for j in range(len(J0))]


def _quaternion_rotvec(q: np.ndarray) -> np.ndarray:
    """Rotation vectors (angle in [0, pi]) of quaternions of any norm: (K, 4) -> (K, 3)."""
    q = np.where((q[:, 3] < 0)[:, None], -q, q)
    v, w = q[:, :3], q[:, 3]
    sv = np.sqrt(np.sum(v * v, axis=-1))
    angle = 2.0 * np.arctan2(sv, w)
    small = sv < 1e-12 * np.maximum(w, 1e-300)
    factor = np.where(small, 2.0 / np.maximum(w, 1e-300), angle / np.where(small, 1.0, sv))
    return v * factor[:, None]


class Parametrisation(ABC):
    """A parametrisation of relative rotations, batched over K objects.

    Attributes:
        name: the task file's ``solver`` value that selects it.
        size: number of parameters per rotation.
        bound: every parameter stays within ``[-bound, bound]`` during the optimisation.
    """

    name: str
    size: int
    bound: float

    @abstractmethod
    def identity(self) -> np.ndarray:
        """Parameters of the identity rotation: (size,)."""

    @abstractmethod
    def evaluate(self, rho: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rotation matrices and angular Jacobians.

        Args:
            rho: (K, size) parameters.

        Returns:
            ``R`` (K, 3, 3) and ``J_w`` (K, 3, size), with ``w = J_w @ d rho``
            the world-frame angular velocity.
        """

    @abstractmethod
    def cost(self, rho: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rotation cost (``angle**2`` of ``R_delta``) and its gradient.

        Args:
            rho: (K, size) parameters.

        Returns:
            ``cost`` (K,) and ``d cost / d rho`` (K, size).
        """

    @abstractmethod
    def from_rotvec(self, r: np.ndarray) -> np.ndarray:
        """Parameters of the rotations with rotation vectors ``r`` (K, 3): -> (K, size)."""

    @abstractmethod
    def scalar_evaluate(self, rho: list[float]) -> tuple[Matrix3, list[list[float]]]:
        """:meth:`evaluate` for one rotation in plain floats: ``R`` rows and ``J_w`` rows."""

    @abstractmethod
    def scalar_cost(self, rho: list[float], Jw: list[list[float]]) -> tuple[float, list[float]]:
        """:meth:`cost` for one rotation in plain floats, given its ``J_w`` rows."""

    def to_rotvec(self, rho: np.ndarray) -> np.ndarray:
        """Rotation vectors (angle in [0, pi]) of the parametrised rotations: (K, 3)."""
        return matrix_to_rotvec(self.evaluate(rho)[0])

    def canonical(self, rho: list[float]) -> list[float]:
        """The preferred parameters of the same rotation (plain floats; default: ``rho``)."""
        return rho

    def recentred(self, rho: np.ndarray) -> np.ndarray | None:
        """Other parameters of the same rotations, away from the chart's edge, if needed.

        Returns None when ``rho`` (K, size) is well inside the chart (the default).
        """
        return None

    def near_edge(self, x: list[float], block: int) -> bool:
        """Whether rotation parameters are so near the chart's edge they should be recentred.

        ``x`` holds the solver's variables, ``block`` numbers per object, rotation last.
        """
        return False


class Quaternion(Parametrisation):
    """Quaternions ``2 (x, y, z, w)`` normalised inside (Section 2.2; solver "quaternions")."""

    name = "quaternions"
    size = 4
    bound = math.inf  # any q is a rotation; the cost's (|q|**2 - 1)**2 keeps |q| near 1

    def identity(self) -> np.ndarray:
        """``2 (0, 0, 0, 1)``."""
        return np.array([0.0, 0.0, 0.0, _Q_SCALE])

    def evaluate(self, rho: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``R(q / |q|)`` and ``J_w = 2 [w I + [v]x, -v] / |q|`` (unit ``(v, w)``)."""
        norm = np.sqrt(np.sum(rho * rho, axis=-1))
        q = rho / norm[:, None]
        x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
        xx, yy, zz = x * x, y * y, z * z
        xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
        R = np.empty((len(q), 3, 3))
        R[:, 0, 0], R[:, 0, 1], R[:, 0, 2] = 1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy)
        R[:, 1, 0], R[:, 1, 1], R[:, 1, 2] = 2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx)
        R[:, 2, 0], R[:, 2, 1], R[:, 2, 2] = 2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)
        s = 2.0 / norm
        J = np.empty((len(q), 3, 4))
        J[:, :, :3] = _skew(q[:, :3]) * s[:, None, None]
        J[:, 0, 0] += w * s
        J[:, 1, 1] += w * s
        J[:, 2, 2] += w * s
        J[:, :, 3] = -q[:, :3] * s[:, None]
        return R, J

    def cost(self, rho: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``angle**2 + (|rho|**2 / 4 - 1)**2`` and its gradient."""
        s = np.sum(rho * rho, axis=-1) / _Q_SCALE2 - 1.0
        e = _quaternion_rotvec(rho)
        _, J = self.evaluate(rho)
        grad = 2.0 * (np.swapaxes(J, 1, 2) @ e[:, :, None])[:, :, 0]
        grad += (4.0 * s / _Q_SCALE2)[:, None] * rho
        return np.sum(e * e, axis=-1) + s * s, grad

    def scalar_evaluate(self, rho: list[float]) -> tuple[Matrix3, list[list[float]]]:
        """Scalar twin of :meth:`evaluate`."""
        x, y, z, w = rho
        norm = math.sqrt(x * x + y * y + z * z + w * w)
        x, y, z, w = x / norm, y / norm, z / norm, w / norm
        xx, yy, zz = x * x, y * y, z * z
        xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
        R = (
            (1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy)),
            (2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx)),
            (2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)),
        )
        k = 2.0 / norm
        Jw = [
            [k * w, -k * z, k * y, -k * x],
            [k * z, k * w, -k * x, -k * y],
            [-k * y, k * x, k * w, -k * z],
        ]
        return R, Jw

    def scalar_cost(self, rho: list[float], Jw: list[list[float]]) -> tuple[float, list[float]]:
        """Scalar twin of :meth:`cost`."""
        x, y, z, w = rho
        s = (x * x + y * y + z * z + w * w) / _Q_SCALE2 - 1.0
        if w < 0:
            x, y, z, w = -x, -y, -z, -w
        sv = math.sqrt(x * x + y * y + z * z)
        if sv < 1e-12 * max(w, 1e-300):
            factor = 2.0 / max(w, 1e-300)
        else:
            factor = 2.0 * math.atan2(sv, w) / sv
        ex, ey, ez = x * factor, y * factor, z * factor
        (a0, a1, a2, a3), (b0, b1, b2, b3), (c0, c1, c2, c3) = Jw  # 2 J_w^T e, written out
        k = 4.0 * s / _Q_SCALE2
        qx, qy, qz, qw = rho
        return ex * ex + ey * ey + ez * ez + s * s, [
            2.0 * (a0 * ex + b0 * ey + c0 * ez) + k * qx,
            2.0 * (a1 * ex + b1 * ey + c1 * ez) + k * qy,
            2.0 * (a2 * ex + b2 * ey + c2 * ez) + k * qz,
            2.0 * (a3 * ex + b3 * ey + c3 * ez) + k * qw,
        ]

    def canonical(self, rho: list[float]) -> list[float]:
        """``rho`` rescaled to ``|rho| = 2`` (a unit quaternion)."""
        x, y, z, w = rho
        k = _Q_SCALE / math.sqrt(x * x + y * y + z * z + w * w)
        return [k * x, k * y, k * z, k * w]

    def from_rotvec(self, r: np.ndarray) -> np.ndarray:
        """``2 (sin(a/2) axis, cos(a/2))``."""
        angle = np.linalg.norm(r, axis=-1)
        half = 0.5 * angle
        factor = np.where(angle > _SMALL_ANGLE, np.sin(half) / np.maximum(angle, 1e-300), 0.5)
        return _Q_SCALE * np.concatenate([r * factor[:, None], np.cos(half)[:, None]], axis=-1)


class RotationVector(Parametrisation):
    """Rotation vectors ``r = angle * axis`` (solver "axis-angles")."""

    name = "axis-angles"
    size = 3
    bound = 3.6  # > pi, so r may pass a half turn; 3.6 * sqrt(3) < 2 pi, where J_w is singular

    def identity(self) -> np.ndarray:
        """``(0, 0, 0)``."""
        return np.zeros(3)

    def evaluate(self, rho: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rodrigues' formula and the left Jacobian ``I + B [r]x + C [r]x**2`` of SO(3)."""
        t2 = np.sum(rho * rho, axis=-1)
        t = np.sqrt(t2)
        small = t < _SMALL_ANGLE
        ts = np.where(small, 1.0, t)
        a = np.where(small, 1.0 - t2 / 6.0, np.sin(ts) / ts)
        b = np.where(small, 0.5 - t2 / 24.0, (1.0 - np.cos(ts)) / (ts * ts))
        c = np.where(small, 1.0 / 6.0 - t2 / 120.0, (ts - np.sin(ts)) / (ts * ts * ts))
        K = _skew(rho)
        K2 = K @ K
        eye = np.eye(3)
        R = eye + a[:, None, None] * K + b[:, None, None] * K2
        J = eye + b[:, None, None] * K + c[:, None, None] * K2
        return R, J

    def cost(self, rho: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``angle**2``: ``|r|**2`` and ``2 r`` up to a half turn, the wrapped vector beyond."""
        t = np.sqrt(np.sum(rho * rho, axis=-1))
        wrap = t > math.pi
        if not wrap.any():
            return t * t, 2.0 * rho
        e = np.where(
            wrap[:, None], rho * (1.0 - 2.0 * math.pi / np.maximum(t, 1e-300))[:, None], rho
        )
        _, J = self.evaluate(rho)
        grad = 2.0 * (np.swapaxes(J, 1, 2) @ e[:, :, None])[:, :, 0]
        return np.sum(e * e, axis=-1), grad

    def scalar_evaluate(self, rho: list[float]) -> tuple[Matrix3, list[list[float]]]:
        """Scalar twin of :meth:`evaluate`."""
        x, y, z = rho
        t2 = x * x + y * y + z * z
        if t2 < _SMALL_ANGLE * _SMALL_ANGLE:
            a, b, c = 1.0 - t2 / 6.0, 0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0
        else:
            t = math.sqrt(t2)
            st = math.sin(t)
            a, b, c = st / t, (1.0 - math.cos(t)) / t2, (t - st) / (t2 * t)
        # K = [r]x and K @ K = r r^T - |r|**2 I
        xx, yy, zz, xy, xz, yz = x * x - t2, y * y - t2, z * z - t2, x * y, x * z, y * z
        R = (
            (1.0 + b * xx, -a * z + b * xy, a * y + b * xz),
            (a * z + b * xy, 1.0 + b * yy, -a * x + b * yz),
            (-a * y + b * xz, a * x + b * yz, 1.0 + b * zz),
        )
        Jw = [
            [1.0 + c * xx, -b * z + c * xy, b * y + c * xz],
            [b * z + c * xy, 1.0 + c * yy, -b * x + c * yz],
            [-b * y + c * xz, b * x + c * yz, 1.0 + c * zz],
        ]
        return R, Jw

    def scalar_cost(self, rho: list[float], Jw: list[list[float]]) -> tuple[float, list[float]]:
        """Scalar twin of :meth:`cost`."""
        x, y, z = rho
        t2 = x * x + y * y + z * z
        if t2 <= math.pi * math.pi:
            return t2, [2.0 * x, 2.0 * y, 2.0 * z]
        k = 1.0 - 2.0 * math.pi / math.sqrt(t2)
        e = (k * x, k * y, k * z)
        return e[0] * e[0] + e[1] * e[1] + e[2] * e[2], _cost_gradient(Jw, e)

    def canonical(self, rho: list[float]) -> list[float]:
        """A vector past a half turn replaced by the shorter one of the same rotation."""
        x, y, z = rho
        t2 = x * x + y * y + z * z
        if t2 <= math.pi * math.pi:
            return rho
        k = 1.0 - 2.0 * math.pi / math.sqrt(t2)
        return [k * x, k * y, k * z]

    def from_rotvec(self, r: np.ndarray) -> np.ndarray:
        """The rotation vectors themselves."""
        return np.array(r, dtype=float)

    def to_rotvec(self, rho: np.ndarray) -> np.ndarray:
        """Rotation vectors with the angle wrapped into [0, pi]."""
        return matrix_to_rotvec(rotvec_to_matrix(rho))

    def near_edge(self, x: list[float], block: int) -> bool:
        """A rotation vector more than 0.25 rad past a half turn."""
        for k in range(block - 3, len(x), block):
            if x[k] * x[k] + x[k + 1] * x[k + 1] + x[k + 2] * x[k + 2] > _EDGE_SQ:
                return True
        return False

    def recentred(self, rho: np.ndarray) -> np.ndarray | None:
        """Vectors past a half turn replaced by the shorter one of the same rotation."""
        t = np.sqrt(np.sum(rho * rho, axis=-1))
        wrap = t > math.pi
        if not wrap.any():
            return None
        return np.where(
            wrap[:, None], rho * (1.0 - 2.0 * math.pi / np.maximum(t, 1e-300))[:, None], rho
        )


PARAMETRISATIONS: Mapping[str, Parametrisation] = MappingProxyType(
    {p.name: p for p in (Quaternion(), RotationVector())}
)
"""Solver name (``"quaternions"``, ``"axis-angles"``) -> its rotation parametrisation."""
