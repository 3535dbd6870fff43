"""Numerical tolerances, kept in one documented place.

- ``ANGLE_TOL`` (rad): two directions closer than this are parallel; a
  rotation constraint off by less than this is redundant, not contradictory.
- ``LENGTH_TOL`` (m): two points closer than this coincide; an affine
  intersection whose residual is below this is consistent.
- ``REPORT_TOL``: default threshold under which a constraint's residual is
  reported as satisfied (overridden by ``solver-params.constraint-tol``).
- ``DEGENERATE_NORM``: vectors shorter than this cannot be normalised.
- ``MIXED_ROTATION_WEIGHT`` (m/rad): on a mixed (non-separable) manifold the
  projection minimises ``weight * angle + distance moved by the anchor``; 0.1
  makes one radian of turning cost as much as 10 cm of travel, the size of a
  hand tool.
"""

from __future__ import annotations

__all__ = ["ANGLE_TOL", "LENGTH_TOL", "REPORT_TOL", "DEGENERATE_NORM", "MIXED_ROTATION_WEIGHT"]

ANGLE_TOL = 1e-9
LENGTH_TOL = 1e-9
REPORT_TOL = 1e-6
DEGENERATE_NORM = 1e-12
MIXED_ROTATION_WEIGHT = 0.1
