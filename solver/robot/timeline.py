"""Poses in time: piecewise-linear timelines of moving obstacles and reference trajectories.

A moving obstacle follows a predefined timeline (thesis Section 4.7.2.1), and
a reference trajectory of the controller is given the same way: world poses
at increasing times. Between two keys the translation moves on the straight
line and the rotation turns at a constant rate about one fixed axis (slerp,
``R(s) = R_a exp(s log(R_a^T R_b))``); before the first key the pose is the
first key's, after the last key the last key's.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from cstr.solver.errors import InputError
from cstr.solver.geometry.rotations import matrix_to_rotvec, rotvec_to_matrix

__all__ = ["PoseTimeline"]


class PoseTimeline:
    """World poses at increasing times, interpolated linearly and by slerp.

    Args:
        times: (K,) strictly increasing times (s), K >= 1.
        poses: (K, 4, 4) rigid poses at those times.

    Raises:
        InputError: shapes that do not match, times that do not increase.
    """

    def __init__(self, times: Sequence[float] | np.ndarray, poses: Sequence[Any] | np.ndarray):
        t = np.asarray(times, dtype=float).reshape(-1)
        T = np.asarray(poses, dtype=float)
        if t.size == 0 or T.shape != (t.size, 4, 4):
            raise InputError(
                f"a timeline needs K >= 1 times and (K, 4, 4) poses, got {t.shape} and {T.shape}"
            )
        if np.any(np.diff(t) <= 0) or not np.all(np.isfinite(t)):
            raise InputError(f"timeline times must increase strictly, got {t.tolist()}")
        self.times = t
        self.poses = T.copy()
        self.times.setflags(write=False)
        self.poses.setflags(write=False)
        # the rotation vector from each key to the next, in the earlier key's frame
        self._turn = np.array(
            [matrix_to_rotvec(T[k, :3, :3].T @ T[k + 1, :3, :3]) for k in range(t.size - 1)]
        ).reshape(-1, 3)

    @classmethod
    def from_keys(cls, keys: Sequence[Any]) -> PoseTimeline:
        """A timeline from task-file keys (objects with ``t`` and ``transformation``)."""
        return cls([k.t for k in keys], [np.asarray(k.transformation, float) for k in keys])

    @property
    def end(self) -> float:
        """Time of the last key (s)."""
        return float(self.times[-1])

    def pose(self, t: float) -> np.ndarray:
        """(4, 4) the pose at time ``t`` (s)."""
        times = self.times
        if t <= times[0]:
            return self.poses[0].copy()
        if t >= times[-1]:
            return self.poses[-1].copy()
        k = int(np.searchsorted(times, t, side="right")) - 1
        s = (t - times[k]) / (times[k + 1] - times[k])
        a, b = self.poses[k], self.poses[k + 1]
        out = np.eye(4)
        out[:3, 3] = (1.0 - s) * a[:3, 3] + s * b[:3, 3]
        out[:3, :3] = a[:3, :3] @ rotvec_to_matrix(s * self._turn[k])
        return out

    def poses_at(self, times: Sequence[float] | np.ndarray) -> np.ndarray:
        """(N, 4, 4) the poses at each of ``times`` (N,)."""
        return np.stack([self.pose(float(t)) for t in np.asarray(times, dtype=float).reshape(-1)])
