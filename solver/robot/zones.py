"""Whole-body velocity zones (thesis Section 2.5.3, Fig. 2.4, Table 2.6).

Regions of the workcell (spheres, boxes) carry their own Cartesian speed
limit: in Fig. 2.4 the robot's own zone allows faster motion than the
interaction zone where a human may stand. Every monitored robot point (a
frame origin, or a point fixed to a link) moving during one control period
``dt`` is limited by

``||p_k(q) - p_k(q_prev)||^2 <= (v_k dt)^2``,

``v_k`` being the limit of the zone that contains the point, the smallest one
if several zones contain it, and the global limit if none does.

Membership is decided at ``q_prev``, the configuration at the start of the
period, and held for the whole period: the bounds then do not jump while the
solver moves ``q``, so each row stays smooth within a step. A point that
leaves or enters a zone during a period is re-classified at the next
:meth:`WholeBodyZones.set_previous`. Rows are squared for the reason given in
:mod:`cstr.solver.robot.velocity`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from cstr.solver.errors import InputError
from cstr.solver.geometry.rotations import cross
from cstr.solver.robot.kinematics import Kinematics
from cstr.solver.robot.terms import Term

__all__ = ["MonitoredPoint", "SphereZone", "BoxZone", "Zone", "WholeBodyZones", "body_origins"]


class MonitoredPoint(NamedTuple):
    """A point fixed to a robot frame whose speed is limited.

    ``offset`` is the point's position (3,) in the frame's axes (m), from its origin.
    """

    frame: str | int
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)


class SphereZone:
    """A ball ``||x - center|| <= radius`` with speed limit ``velocity``.

    Args:
        center: (3,) world position (m).
        radius: (m), >= 0.
        velocity: speed limit inside (m/s), >= 0.
        name: the zone's name.
    """

    def __init__(self, center: np.ndarray, radius: float, velocity: float, name: str = "") -> None:
        self.center = np.asarray(center, dtype=float).reshape(3)
        if not radius >= 0 or not velocity >= 0:
            raise InputError(f"zone {name!r}: radius and velocity must be >= 0")
        self.radius = float(radius)
        self.velocity = float(velocity)
        self.name = name

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Which of ``points`` (N, 3) lie in the ball (boundary included): (N,) bool."""
        d = np.asarray(points, dtype=float) - self.center
        return np.einsum("ij,ij->i", d, d) <= self.radius**2


class BoxZone:
    """An oriented box ``|R^T (x - c)| <= half_extents`` with speed limit ``velocity``.

    Args:
        pose: (4, 4) ``T_world_box``; the box is centred on its origin, along its axes.
        half_extents: (3,) half side lengths (m), >= 0.
        velocity: speed limit inside (m/s), >= 0.
        name: the zone's name.
    """

    def __init__(
        self, pose: np.ndarray, half_extents: np.ndarray, velocity: float, name: str = ""
    ) -> None:
        pose = np.asarray(pose, dtype=float)
        if pose.shape != (4, 4):
            raise InputError(f"zone {name!r}: pose has shape {pose.shape}, expected (4, 4)")
        self.rotation = pose[:3, :3].copy()
        self.center = pose[:3, 3].copy()
        self.half_extents = np.asarray(half_extents, dtype=float).reshape(3)
        if np.any(~(self.half_extents >= 0)) or not velocity >= 0:
            raise InputError(f"zone {name!r}: half extents and velocity must be >= 0")
        self.velocity = float(velocity)
        self.name = name

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Which of ``points`` (N, 3) lie in the box (boundary included): (N,) bool."""
        local = (np.asarray(points, dtype=float) - self.center) @ self.rotation
        return np.all(np.abs(local) <= self.half_extents, axis=1)


Zone = SphereZone | BoxZone


def body_origins(kinematics: Kinematics) -> list[MonitoredPoint]:
    """The origin of every link (body frame) moved by a joint, as monitored points."""
    model = kinematics.model
    return [
        MonitoredPoint(i)
        for i, frame in enumerate(model.frames)
        if frame.type == pin.FrameType.BODY and frame.parentJoint > 0
    ]


class WholeBodyZones(Term):
    """Speed limits of monitored robot points, by the zone each is in at ``q_prev``.

    One row per monitored point: ``||p_k(q) - p_k(q_prev)||^2`` (m^2), bounds
    ``-inf <= g_k <= (v_k dt)^2``.

    Args:
        kinematics: the robot's shared kinematics state.
        points: the monitored points (e.g. :func:`body_origins`).
        zones: the zones, each with its own speed limit.
        velocity: the global speed limit outside every zone (m/s; ``inf`` for none).
        q_prev: (n,) configuration at the start of the control period.
        dt: control period (s), > 0.
        name: the name reported for the term.

    Attributes:
        limits: (size,) speed limit of each point for this period (m/s).
        zone_index: (size,) index in ``zones`` of the zone that set each
            point's limit, -1 for the global limit.

    Raises:
        InputError: no points, ``dt <= 0`` or a negative global limit.
        UnknownFrame: a point's frame is not a frame of the model.
    """

    def __init__(
        self,
        kinematics: Kinematics,
        points: Sequence[MonitoredPoint],
        zones: Sequence[Zone],
        velocity: float,
        q_prev: np.ndarray,
        dt: float,
        name: str = "whole_body_zones",
    ) -> None:
        if not points:
            raise InputError("whole-body zones need at least one monitored point")
        if not dt > 0:
            raise InputError(f"control period dt must be positive, got {dt}")
        if not velocity >= 0:
            raise InputError(f"global speed limit must be >= 0, got {velocity}")
        self.kinematics = kinematics
        self.frames = tuple(kinematics.frame_id(p.frame) for p in points)
        self.offsets = np.array([np.asarray(p.offset, dtype=float).reshape(3) for p in points])
        self._has_offsets = bool(np.any(self.offsets))
        self.zones = tuple(zones)
        self.velocity = float(velocity)
        self.dt = float(dt)
        self.name = name
        self.size = len(points)
        self.lower = np.full(self.size, -np.inf)
        self.set_previous(q_prev)

    def positions(self, q: np.ndarray) -> np.ndarray:
        """World positions (size, 3) of the monitored points at ``q`` (m)."""
        return self._points(q)[0]

    def _points(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions (size, 3) and world offsets from their frames (size, 3), once per ``q``."""

        def compute() -> tuple[np.ndarray, np.ndarray]:
            rotations, origins = self.kinematics.placements(q, self.frames)
            offsets_world = np.einsum("kij,kj->ki", rotations, self.offsets)
            return origins + offsets_world, offsets_world

        return self.kinematics.memo(q, (self, "points"), compute)

    def set_previous(self, q_prev: np.ndarray) -> None:
        """Start a new period at ``q_prev`` (n,): record the points and their zones."""
        self.q_prev = np.array(q_prev, dtype=float)
        self.positions_prev = self.positions(self.q_prev).copy()
        limits = np.full(self.size, self.velocity)
        index = np.full(self.size, -1)
        for z, zone in enumerate(self.zones):
            tighter = zone.contains(self.positions_prev) & (zone.velocity < limits)
            limits[tighter] = zone.velocity
            index[tighter] = z
        self.limits = limits
        self.zone_index = index
        self.upper = (limits * self.dt) ** 2

    def value(self, q: np.ndarray) -> np.ndarray:
        """Squared displacement of each point since ``q_prev`` (m^2): (size,)."""
        delta = self.positions(q) - self.positions_prev
        return np.einsum("ij,ij->i", delta, delta)

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """(size, n): ``2 (p_k(q) - p_k(q_prev))^T J_k`` with ``J_k`` the point's Jacobian."""
        positions, offsets_world = self._points(q)
        jacobians = self.kinematics.jacobians(q, self.frames)  # (size, 6, n)
        # J_k = J_lin - [o_k]x J_ang, so d^T J_k = d^T J_lin + (o_k x d)^T J_ang.
        delta = 2.0 * (positions - self.positions_prev)
        lever = cross(offsets_world, delta) if self._has_offsets else None
        out = np.einsum("ki,kin->kn", delta, jacobians[:, :3])
        if lever is not None:
            out += np.einsum("ki,kin->kn", lever, jacobians[:, 3:])
        return out
