"""Look-ahead for the controller: leave an obstacle's future path early, on the right side.

The reactive tick solve (:mod:`cstr.solver.robot.controller`) is local: it
starts from the previous configuration and follows the collision gradient.
With a small task nullspace (the cylinder grasp on a 6-DoF arm has one DoF)
the side it dodges to can be a dead end: clearance runs out along that part
of the solution set while another part would have stayed clear. The thesis
chooses its obstacle trajectories so that avoidance is possible
(Section 4.7.2.1); the controller knows those timelines, so it can look at
where the obstacles will be and move in time.

:class:`Lookahead` does three things each tick, after the tick's solve:

1. *Threat*: the clearance ``d - d_min`` of the current configuration
   against the moving obstacles at ``t + h`` for ``h`` in ``0, step, ...,
   horizon`` (the timelines, linear interpolation). Each tick computes the
   clearance now and at one of the later times in turn, so the others are a
   few ticks old. When some later clearance is below ``margin`` and below
   the clearance now, the configuration is threatened: standing still it
   would come too close.
2. *Search*: candidates on the task manifold, drawn with the hybrid seed
   (Algorithm 4, :func:`cstr.solver.robot.hybrid.seed`: project the tool
   pose of a start configuration onto the object's nullspace manifold, then
   inverse kinematics) from starts near the current configuration and
   uniform in the joint limits, at most ``samples`` per tick and only while
   the tick's time lasts (after a tick without a target the search waits
   :data:`BACKOFF` ticks). Revolute joints of more than a full turn are
   moved by whole turns towards the current configuration. A candidate counts
   when it keeps the other constraints of the top level, its clearance stays
   at least ``target_margin`` at every time up to ``2 horizon`` ahead
   (static obstacles and self-collision pairs included), and the joints can
   reach it within ``horizon`` at their velocity limits; of those the one
   reached soonest (largest ``|dq_j| / v_j``) becomes the target.
3. *Target*: a goal ``1/2 |q - q_target|^2`` (eq. 3.8 with a fixed
   reference) at the level of the task's highest goal; the tick solve still
   keeps every constraint and the velocity box, so the arm moves along the
   solution set towards the target at most at its joint speed limits. When
   the warm-started solve makes no progress (a singular crossing between two
   branches of the solution set stalls SLSQP), the tick is solved again from
   the point of the velocity box nearest the target, and that result is kept
   when it holds every top-level constraint and is nearer the target
   (:meth:`Lookahead.reseed`).

On the way to a target there is no threat check and no search. The target
is dropped when it is reached and no threat is left, when its own clearance
(checked every few ticks, up to ``2 horizon`` ahead) falls below ``margin``,
or after :data:`STALL_TICKS` ticks without progress (a target on a branch
of the solution set the arm cannot reach while it keeps the task); then the
search starts again.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

import numpy as np

from cstr.solver.robot.configuration import ConfigurationProblem, Goal, violation
from cstr.solver.robot.objectives import ClosestConfiguration
from cstr.solver.robot.timeline import PoseTimeline
from cstr.solver.solution import Solution

__all__ = [
    "HORIZON",
    "STEP",
    "MARGIN",
    "TARGET_MARGIN",
    "SAMPLES",
    "STALL_TICKS",
    "BACKOFF",
    "LookaheadStats",
    "Lookahead",
]

HORIZON = 1.5
"""How far ahead (s) the obstacles' timelines are read."""
STEP = 0.25
"""Spacing (s) of the look-ahead times."""
MARGIN = 0.005
"""Clearance (m) above ``d_min`` below which the current configuration is threatened."""
TARGET_MARGIN = 0.01
"""Clearance (m) above ``d_min`` a target keeps over the whole horizon."""
SAMPLES = 4
"""Hybrid seeds drawn per tick while searching."""
STALL_TICKS = 25
"""Ticks without progress towards a target before it is dropped."""
BACKOFF = 10
"""Ticks without a search after a search tick that found no target."""
_REACHED = 1e-3  # rad or m: a target this close (every joint) is reached
_PROGRESS = 1e-5  # rad or m: less approach than this in a tick is no progress
_RECHECK = 10  # ticks between re-checks of the target's clearance over the moving horizon
_NEAR_SIGMA = 0.5  # rad or m: spread of the starts drawn around the current configuration
_IK_BUDGET = 0.002  # s per inverse-kinematics solve of a seed
_SEED_SAMPLES = 3  # direct manifold samples per seed when the projection is out of reach
_POSE_CACHE = 4096  # cached look-ahead times before the cache is emptied


class LookaheadStats(NamedTuple):
    """What the look-ahead did over a run.

    Attributes:
        threatened_ticks: ticks at which the current configuration was threatened.
        search_ticks: ticks that drew candidates.
        candidates: hybrid seeds drawn.
        targets: targets set.
        reseeded_ticks: ticks whose result came from the re-seeded solve.
        dropped: targets dropped without being reached (stalled or no longer clear).
    """

    threatened_ticks: int
    search_ticks: int
    candidates: int
    targets: int
    reseeded_ticks: int
    dropped: int


class Lookahead:
    """Threat check, manifold search and target goal for one controller (module docstring).

    Args:
        cp: the controller's configuration problem (collision rows, limits, goals).
        timelines: obstacle name -> its timeline (the moving obstacles).
        velocity: (n,) joint velocity limits (rad/s or m/s).
        solve_from: ``solve_from(cp, q_initial)`` solves a tick from ``q_initial``
            (the re-seeded solve).
        rng: random generator of the seeds' starts and samples.
        horizon: :data:`HORIZON` (s).
        step: :data:`STEP` (s).
        margin: :data:`MARGIN` (m).
        target_margin: :data:`TARGET_MARGIN` (m).
        samples: :data:`SAMPLES` seeds per tick.
    """

    def __init__(
        self,
        cp: ConfigurationProblem,
        timelines: Mapping[str, PoseTimeline],
        velocity: np.ndarray,
        solve_from: Callable[[ConfigurationProblem, np.ndarray], Solution],
        rng: np.random.Generator,
        horizon: float = HORIZON,
        step: float = STEP,
        margin: float = MARGIN,
        target_margin: float = TARGET_MARGIN,
        samples: int = SAMPLES,
    ) -> None:
        self.timelines = dict(timelines)
        self.velocity = np.asarray(velocity, dtype=float)
        self.solve_from, self.rng = solve_from, rng
        self.offsets = np.arange(0.0, horizon + 1e-9, step)
        self.target_offsets = np.arange(0.0, 2.0 * horizon + 1e-9, step)
        self.max_travel = horizon
        self.wrap = _wrappable(cp)
        self.margin, self.target_margin, self.samples = margin, target_margin, samples
        self.collision_rows = [r for r in cp.rows if r.type == "collision"]
        # per collision row: its pairs with a moving obstacle, and the others
        self._pairs = []
        for row in self.collision_rows:
            names = row.term.collision.pairs
            moving = np.array([a in self.timelines or b in self.timelines for a, b in names])
            self._pairs.append((row, np.flatnonzero(moving), np.flatnonzero(~moving)))
        self.top = min([r.priority for r in cp.rows], default=1)
        # what a candidate must keep besides clearance: the top level's rows that do not refer
        # to the previous tick (speed rows, moved by ConfigurationProblem.advanced, do)
        self.other_rows = [
            r
            for r in cp.rows
            if r.priority == self.top
            and r.type != "collision"
            and not hasattr(getattr(r.term, "inner", None), "set_previous")
        ]
        self.ctol = float((cp.problem.params or {}).get("constraint-tol", 1e-6))
        assert cp.limits is not None  # built by build_configuration_problem
        lo, hi = cp.limits
        self.lower, self.upper = lo, hi
        self._full = cp._replace(lower=lo.copy(), upper=hi.copy())  # seeds use the joint limits
        # at the level of the task's highest goal: one NLopt run per tick fewer than a level
        # of its own, and the pull towards the target dominates the small tool-motion goals
        level = min([g.priority for g in cp.goals], default=1)
        self.objective = ClosestConfiguration(np.zeros(cp.scene.n), name="lookahead_target")
        self.goal = Goal("lookahead_target", -1, "closestConfiguration", level, self.objective)
        self.target: np.ndarray | None = None
        self._last_gap = math.inf
        self._stalled = 0
        self._since_check = 0
        self._wait = 0  # ticks left before the next search
        self._pose_cache: dict[int, dict[str, np.ndarray]] = {}
        self._ahead = np.full(len(self.offsets), math.inf)  # clearance at each offset
        self._turn = 0  # the offset checked at the last tick
        self._seed_cost = 0.0  # s: running mean of the time one seed and its checks take
        self._counts = dict.fromkeys(LookaheadStats._fields, 0)

    @property
    def active(self) -> bool:
        """Whether a target goal is set."""
        return self.target is not None

    def stats(self) -> LookaheadStats:
        """Counts over the run so far."""
        return LookaheadStats(**self._counts)

    def goals(self, cp: ConfigurationProblem) -> ConfigurationProblem:
        """``cp`` with the target goal first when a target is set.

        The target then replaces the default goal (eq. 3.8, the nearest configuration
        to the previous tick's): a tick has one NLopt run fewer, and the velocity box
        keeps the motion executable.
        """
        base = tuple(g for g in cp.goals if g is not self.goal)
        if not self.active:
            return cp._replace(goals=base)
        own = tuple(g for g in base if not (g.index < 0 and g.type == "closestConfiguration"))
        return cp._replace(goals=(self.goal,) + own)

    # --- clearance over the horizon ---------------------------------------------------

    def _poses(self, t: float) -> dict[str, np.ndarray]:
        """The moving obstacles' poses at ``t``, cached (ticks share look-ahead times)."""
        key = round(t * 1e6)
        poses = self._pose_cache.get(key)
        if poses is None:
            if len(self._pose_cache) > _POSE_CACHE:
                self._pose_cache.clear()
            poses = {name: tl.pose(t) for name, tl in self.timelines.items()}
            self._pose_cache[key] = poses
        return poses

    def _move(self, t: float) -> None:
        poses = self._poses(t)
        for row in self.collision_rows:
            for name, T in poses.items():
                row.term.collision.move_obstacle(name, T)
            row.term.forget()

    def clearance(
        self, qs: np.ndarray, t: float, offsets: np.ndarray | None = None, static: bool = False
    ) -> np.ndarray:
        """(N, H) least ``d - d_min`` of configurations ``qs`` (N, n) at ``t + offsets`` (m).

        Only the pairs with a moving obstacle are computed at each look-ahead time;
        with ``static`` every other pair's least distance (at ``t``) counts too.
        ``offsets`` (H,) are the look-ahead times (s), by default ``0, step, ..., horizon``.
        Pairs farther than ``d_min + 2 target_margin`` are bounded, not computed
        (coal's bounding-sphere cutoff), so a clearance above that is a lower bound.
        The obstacles are left at their poses at ``t`` (and cached distances dropped).
        """
        reach = 2.0 * self.target_margin
        qs = np.atleast_2d(qs)
        offsets = self.offsets if offsets is None else offsets
        out = np.full((len(qs), len(offsets)), math.inf)
        try:
            for h, dt in enumerate(offsets):
                self._move(t + float(dt))
                for row, pairs, _ in self._pairs:
                    if pairs.size:
                        self._least(out[:, h], qs, row, pairs, reach)
        finally:
            self._move(t)
        if static:
            still = np.full(len(qs), math.inf)
            for row, _, others in self._pairs:
                if others.size:
                    self._least(still, qs, row, others, reach)
            out = np.minimum(out, still[:, None])
        return out

    @staticmethod
    def _least(out: np.ndarray, qs: np.ndarray, row: Any, pairs: np.ndarray, reach: float) -> None:
        """Lower ``out`` (N,) to each configuration's least ``d - d_min`` over ``pairs``."""
        term = row.term
        need = float(term.lower.min(initial=math.inf))
        for i, q in enumerate(qs):
            found = term.collision.distances(q[term.where], cutoff=need + reach, pairs=pairs)
            out[i] = min(out[i], float(found.distance.min(initial=math.inf)) - need)

    # --- the tick ---------------------------------------------------------------------

    def reseed(
        self,
        cp: ConfigurationProblem,
        q_prev: np.ndarray,
        q: np.ndarray,
        solution: Solution,
        deadline: float = math.inf,
    ) -> tuple[np.ndarray, Solution]:
        """The tick's result, re-solved from the box point nearest the target when stalled.

        No second solve starts after ``deadline`` (a ``time.perf_counter()`` value).
        """
        if self.target is None or time.perf_counter() >= deadline:
            return q, solution
        gap = float(np.max(np.abs(q - self.target)))
        before = float(np.max(np.abs(q_prev - self.target)))
        if gap <= _REACHED or before - gap > _PROGRESS:
            return q, solution
        start = np.clip(self.target, cp.lower, cp.upper)
        other = self.solve_from(cp, start)
        q2 = np.concatenate([np.asarray(r.configuration, float) for r in other.robots])
        holds = all(violation(r, q2) <= self.ctol for r in cp.rows if r.priority == self.top)
        if holds and float(np.max(np.abs(q2 - self.target))) < gap - _PROGRESS:
            self._counts["reseeded_ticks"] += 1
            return q2, other
        return q, solution

    def plan(self, cp: ConfigurationProblem, q: np.ndarray, t: float, deadline: float) -> None:
        """After the tick at ``t`` ended at ``q``: update the threat, the search and the target.

        Args:
            cp: the tick's problem (obstacles at ``t``).
            q: (n,) the tick's configuration.
            t: the tick's time (s).
            deadline: ``time.perf_counter()`` value after which no seed is drawn.
        """
        if not self.collision_rows or not self.timelines:
            return
        if self.target is not None and float(np.max(np.abs(q - self.target))) > _REACHED:
            self._approach(q, t)  # on the way to a target: no threat check, no search
            return
        # the clearance now and at one look-ahead time per tick (in turn): the others are
        # the values of the last ticks, a few hundredths of a second old
        self._turn = self._turn % (len(self.offsets) - 1) + 1 if len(self.offsets) > 1 else 0
        now = self.clearance(q, t, self.offsets[[0, self._turn]])[0]
        self._ahead[0], self._ahead[self._turn] = now
        ahead = self._ahead
        # threatened: the obstacles' next poses bring it below the margin, closer than now
        threat = float(ahead.min()) < min(self.margin, float(ahead[0]) - _PROGRESS)
        self._counts["threatened_ticks"] += int(threat)
        if self.target is not None and not threat:
            self.target = None  # reached, and the obstacles' next poses leave it clear
        elif self.target is not None:
            self._approach(q, t)
        if threat and self.target is None:
            if self._wait > 0:
                self._wait -= 1
            else:
                self._search(q, t, deadline, int(np.argmin(ahead)))

    def _approach(self, q: np.ndarray, t: float) -> None:
        """Count the progress towards the target; drop it when stalled or no longer clear."""
        assert self.target is not None
        gap = float(np.max(np.abs(q - self.target)))
        self._stalled = 0 if self._last_gap - gap > _PROGRESS else self._stalled + 1
        self._last_gap = gap
        self._since_check += 1
        if self._stalled >= STALL_TICKS:
            self._drop()
        elif self._since_check >= _RECHECK:
            self._since_check = 0
            if float(self.clearance(self.target, t, self.target_offsets).min()) < self.margin:
                self._drop()

    def _cost(self, seconds: float) -> None:
        self._seed_cost = seconds if not self._seed_cost else 0.7 * self._seed_cost + 0.3 * seconds

    def warm_up(self, q: np.ndarray) -> None:
        """One untimed seed from ``q`` (builds the manifold and IK caches before the run)."""
        from cstr.solver.robot.hybrid import seed

        rng = np.random.default_rng(0)
        seed(self._full, q, samples=1, budget=_IK_BUDGET, rng=rng)
        start = rng.uniform(self.lower, self.upper)
        s = seed(self._full, start, samples=1, budget=_IK_BUDGET, rng=rng)
        self.clearance(s.q, 0.0, self.target_offsets, static=True)

    def _drop(self) -> None:
        self.target = None
        self._counts["dropped"] += 1

    def _search(self, q: np.ndarray, t: float, deadline: float, worst: int) -> None:
        """Draw up to ``samples`` seeds (while the tick's time lasts) and set the best target.

        ``worst`` is the look-ahead offset at which the current configuration is least
        clear: a candidate is checked there first.
        """
        from cstr.solver.robot.hybrid import seed

        self._counts["search_ticks"] += 1
        best: tuple[float, np.ndarray] | None = None
        danger = self.offsets[worst : worst + 1]
        for i in range(self.samples):
            tic = time.perf_counter()
            if tic >= deadline or (i and tic + self._seed_cost >= deadline):
                break  # the first seed of a search tick is drawn while the tick has time
            if i % 2 == 0:
                near = q + self.rng.normal(0.0, _NEAR_SIGMA, q.size)
                start = np.clip(near, self.lower, self.upper)
            else:
                start = self.rng.uniform(self.lower, self.upper)
            s = seed(self._full, start, samples=_SEED_SAMPLES, budget=_IK_BUDGET, rng=self.rng)
            self._counts["candidates"] += 1
            self._cost(time.perf_counter() - tic)
            if s.unreached or not s.reached:
                continue
            if any(violation(r, s.q) > self.ctol for r in self.other_rows):
                continue
            candidate = _wrapped_toward(s.q, q, self.wrap, self.lower, self.upper)
            travel = float(np.max(np.abs(candidate - q) / self.velocity))
            if travel > self.max_travel or (best is not None and travel >= best[0]):
                continue
            if float(self.clearance(candidate, t, danger).min()) < self.target_margin:
                continue
            clear = float(self.clearance(candidate, t, self.target_offsets, static=True).min())
            self._cost(time.perf_counter() - tic)
            if clear >= self.target_margin:
                best = (travel, candidate)
        if best is not None:
            self.target = best[1].copy()
            self.objective.q_ref = self.target.copy()
            self._counts["targets"] += 1
            self._last_gap = float(np.max(np.abs(q - self.target)))
            self._stalled = self._since_check = 0
        else:
            self._wait = BACKOFF


def _wrappable(cp: ConfigurationProblem) -> np.ndarray:
    """(n,) mask of the revolute joints whose limits span more than a full turn."""
    mask = np.zeros(cp.scene.n, dtype=bool)
    lo, hi = cp.limits if cp.limits is not None else (cp.lower, cp.upper)
    for entry in cp.scene.robots:
        model = entry.robot.model
        for joint in model.joints[1:]:
            kind = joint.shortname().removeprefix("JointModel")
            if joint.nq == 1 and kind.startswith("R"):
                mask[entry.slice.start + joint.idx_q] = True
    return mask & (hi - lo > 2.0 * math.pi)


def _wrapped_toward(
    q: np.ndarray, ref: np.ndarray, wrap: np.ndarray, lower: np.ndarray, upper: np.ndarray
) -> np.ndarray:
    """``q`` with each wrappable joint moved by whole turns towards ``ref``, within the limits."""
    out = q.copy()
    turns = np.round((ref - q) / (2.0 * math.pi))
    moved = q + 2.0 * math.pi * turns
    ok = wrap & (moved >= lower) & (moved <= upper)
    out[ok] = moved[ok]
    return out
