"""Geometric features of objects: point, line, plane, circle, cylinder, sphere, frame.

A feature is stored in one frame (an object's, or the world); ``transformed``
moves it to another. Directions are unit vectors; ``axis`` is the line
direction, the plane/circle normal or the cylinder axis (thesis Fig. 2.1).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from cstr.solver.geometry.rotations import normalize

__all__ = ["Feature", "feature"]


class Feature(NamedTuple):
    """One primitive shape.

    Attributes:
        kind: ``point``, ``line``, ``plane``, ``circle``, ``cylinder``, ``sphere`` or ``frame``.
        point: (3,) a point of the feature (centre for circle/cylinder/sphere,
            origin for a frame).
        axis: (3,) unit direction/normal, or None for point and sphere; for a
            frame, its z axis.
        radius: metres, for circle, cylinder and sphere.
        height: metres, optional for a cylinder (centred on ``point``).
        rotation: (3, 3) orientation, for a frame only.
    """

    kind: str
    point: np.ndarray
    axis: np.ndarray | None = None
    radius: float | None = None
    height: float | None = None
    rotation: np.ndarray | None = None

    def transformed(self, T: np.ndarray) -> Feature:
        """The same feature expressed through pose ``T`` (4, 4): ``x -> R x + t``."""
        R, t = T[:3, :3], T[:3, 3]
        return self._replace(
            point=R @ self.point + t,
            axis=None if self.axis is None else R @ self.axis,
            rotation=None if self.rotation is None else R @ self.rotation,
        )

    @property
    def pose(self) -> np.ndarray:
        """(4, 4) pose of a frame feature (identity rotation for other kinds)."""
        T = np.eye(4)
        if self.rotation is not None:
            T[:3, :3] = self.rotation
        T[:3, 3] = self.point
        return T


def feature(
    kind: str,
    point: np.ndarray | None = None,
    axis: np.ndarray | None = None,
    radius: float | None = None,
    height: float | None = None,
    transformation: np.ndarray | None = None,
) -> Feature:
    """Build a :class:`Feature`, normalising its direction (must be non-zero)."""
    if kind == "frame":
        T = np.asarray(transformation, dtype=float)
        return Feature("frame", T[:3, 3].copy(), T[:3, 2].copy(), rotation=T[:3, :3].copy())
    p = np.asarray(point, dtype=float)
    a = None if axis is None else normalize(np.asarray(axis, dtype=float))
    return Feature(
        kind,
        p,
        a,
        None if radius is None else float(radius),
        None if height is None else float(height),
    )
