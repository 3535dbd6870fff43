"""The real-time constraint controller: one configuration-space solve per control tick.

Thesis Chapter 4 (Sections 4.5, 4.7.2 and 5.5.1) runs the constraint solver
as a controller: every period ``1 / rate`` it reads the scene at time ``t``
(obstacles moved along their timelines, Section 4.7.2.1), starts from the
configuration of the previous tick, and solves the task's constraints with
the joint velocity limits of one period (eq. 2.4) as box bounds, so the
commanded motion is always executable.

:func:`run_controller` does this on a loaded task:

- tick ``k`` is at ``t = k / rate`` for ``k = 0 .. floor(duration * rate)``;
- obstacles with a ``timeline`` are moved to their pose at ``t``
  (:class:`cstr.solver.robot.timeline.PoseTimeline`), the reference pose of
  ``control.reference`` too; ``ConfigurationProblem.advanced(q_prev, poses)``
  moves the velocity boxes, the start-referenced goals and the obstacles;
- the joint velocity limit of each robot is its ``jointVelocity`` entry
  (``max``, or ``scale`` times the model's limits), else the model's limits,
  applied over the control period (the entry's own ``period`` is replaced by
  ``1 / rate``);
- the reference trajectory is a goal, :class:`ReferenceGoal` (the squared
  distance of the frame to the reference pose at ``t``, with rotations in
  metres by ``rotationWeight``), below every goal of the task and above the
  default closest-configuration goal (eq. 3.8), unless ``priority`` says
  otherwise;
- each NLopt run of a tick is limited to ``max_time`` (default
  :data:`MAX_TIME_SHARE` of the period; ``solver-params.max-time`` when the
  task sets it), without restarts, and the tick's whole solve has a deadline
  (a hybrid seed draws no samples past half of it), :data:`SOLVE_SHARE` of the period less
  :data:`LOOKAHEAD_RESERVE` when the look-ahead runs (no shorter than
  ``max_time``): later runs (priority levels, retries, goal levels) are
  shortened to it or skipped, keeping the best configuration reached;
- with few DoF in the task's solution set (or when asked), the look-ahead of
  :mod:`cstr.solver.robot.lookahead` reads the obstacles' timelines ahead of
  ``t`` and, when the configuration would lose its clearance, sets a target
  configuration on a clear part of the solution set (hybrid seeds,
  Algorithm 4) as the highest goal of the following ticks;
- the solve time of a tick is measured with ``time.perf_counter`` around the
  tick's solve and look-ahead (everything the tick computes before its
  command is known), not around the recording.

When the start configuration violates a priority-1 constraint at ``t = 0``,
one untimed solve without velocity limits (and without the reference) moves
it onto the constraints first (``ControlRun.settled``); a controller cannot
do better than the task's start.
"""

from __future__ import annotations

import gc
import inspect
import math
import time
from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

import numpy as np

from cstr.solver.errors import InvalidTask, UnknownName, ValidationIssue
from cstr.solver.robot.configuration import (
    ConfigurationProblem,
    Goal,
    ObjectiveOnRobot,
    _dof,
    build_configuration_problem,
)
from cstr.solver.robot.configuration import solve as solve_configuration
from cstr.solver.robot.kinematics import Kinematics
from cstr.solver.robot.lookahead import Lookahead, LookaheadStats
from cstr.solver.robot.objectives import SmallestCartesianMotion
from cstr.solver.robot.scene import Scene, build_scene, frame_ref
from cstr.solver.robot.timeline import PoseTimeline
from cstr.solver.robot.velocity import rotation_error
from cstr.solver.solution import Solution

__all__ = [
    "DEFAULT_RATE",
    "DEFAULT_DURATION",
    "MAX_TIME_SHARE",
    "LOOKAHEAD_SHARE",
    "LOOKAHEAD_MAX_DOF",
    "SOLVE_SHARE",
    "LOOKAHEAD_RESERVE",
    "CONTROL_SOLVERS",
    "COLLISION_MARGIN",
    "RowInfo",
    "ControlReport",
    "ControlRun",
    "ReferenceGoal",
    "Controller",
    "build_controller",
    "run_controller",
]

DEFAULT_RATE = 100.0
"""Control rate (Hz) when neither the task nor the caller gives one."""
DEFAULT_DURATION = 1.0
"""Run length (s) of a task without timelines, reference and ``duration``."""
MAX_TIME_SHARE = 0.5
"""Default time limit of each NLopt run of a tick, as a share of the period."""
LOOKAHEAD_SHARE = 0.4
"""Share of the period after which a tick's look-ahead draws no more seeds."""
LOOKAHEAD_MAX_DOF = 1
"""Joint DoF of the task's solution set up to which the look-ahead runs by default."""
SOLVE_SHARE = 0.6
"""Share of the period a tick's solve may take in all: its deadline."""
LOOKAHEAD_RESERVE = 0.2
"""Share of the period kept from the tick's solve for the look-ahead, when it runs."""
CONTROL_SOLVERS = ("quaternions", "axis-angles", "hybrid")
"""Solvers a tick may run."""
COLLISION_MARGIN = 0.1
"""Distance (m) beyond a collision entry's ``min`` up to which a tick reads a pair's
witness points and gradient back; farther pairs are inactive rows with coal's distance."""

_TICK_EPS = 1e-9  # s: a duration within this of a whole number of periods gets its last tick


class RowInfo(NamedTuple):
    """One constraint recorded per tick (a column of ``ControlRun.residuals``)."""

    name: str
    kind: str  # geometric or environment
    index: int  # position in the task's constraints or environment list
    type: str
    priority: int
    unit: str


class ControlReport(NamedTuple):
    """The summary of a run (what ``cstr control`` prints).

    Attributes:
        ticks: number of ticks.
        rate: control rate (Hz).
        period: 1 / rate (s).
        duration: time of the last tick (s).
        deadline_misses: ticks whose solve took longer than the period.
        median_solve_time: s.
        p95_solve_time: 95th percentile of the solve times, s.
        worst_solve_time: s.
        worst_violation: priority -> the largest residual of its constraints
            over the run (m or rad; 0 when they always held).
        violated_ticks: priority -> ticks at which some constraint of it failed.
        min_distance: least link–obstacle distance over the run and every
            ``collision`` entry (m; inf without).
        distances: per ``collision`` entry (by name): its least distance over
            the run and its required ``min`` (m).
        max_velocity_share: largest ``|q_k - q_(k-1)| rate / v_max`` over joints and ticks.
        statuses: status -> number of ticks.
        solver: the solver that ran.
        notes: remarks for the user (a fallback solver, a settle solve, ...).
    """

    ticks: int
    rate: float
    period: float
    duration: float
    deadline_misses: int
    median_solve_time: float
    p95_solve_time: float
    worst_solve_time: float
    worst_violation: Mapping[int, float]
    violated_ticks: Mapping[int, int]
    min_distance: float
    distances: Mapping[str, tuple[float, float]]
    max_velocity_share: float
    statuses: Mapping[str, int]
    solver: str
    notes: tuple[str, ...]


class ControlRun(NamedTuple):
    """Everything recorded by :func:`run_controller`, one row per tick (K ticks).

    Attributes:
        times: (K,) tick times (s).
        configurations: (K, n) joint positions after each tick's solve (rad or m).
        joint_names: (n,) ``robot/joint`` names of the scene's joint vector.
        start: (n,) the task's start configuration.
        initial: (n,) the configuration the first tick starts from.
        settled: whether an untimed solve moved the start onto the constraints.
        velocity_limits: (n,) joint velocity limits applied (rad/s or m/s).
        tool_names: (M,) labels of the tool frames (tool-bound objects).
        tool_poses: (K, M, 4, 4) their world poses.
        obstacle_names: (O,) every obstacle of the task.
        obstacle_poses: (K, O, 4, 4) their world poses at each tick.
        reference_poses: (K, 4, 4) the reference pose per tick, or None.
        reference_error: (K, 2) position (m) and rotation (rad) error of the
            reference frame, or None.
        min_distance: (K,) least link–obstacle distance per tick (m; inf without).
        distance_names: (C,) names of the ``collision`` entries.
        distances: (K, C) least distance of each entry per tick (m).
        required_distances: (C,) each entry's ``min`` (m).
        rows: the recorded constraints (columns of ``residuals``).
        residuals: (K, R) each constraint's violation (m or rad; 0 when held).
        satisfied: (K, R) whether each held.
        statuses: (K,) the solve status of each tick.
        solve_times: (K,) s.
        report: the summary.
    """

    times: np.ndarray
    configurations: np.ndarray
    joint_names: tuple[str, ...]
    start: np.ndarray
    initial: np.ndarray
    settled: bool
    velocity_limits: np.ndarray
    tool_names: tuple[str, ...]
    tool_poses: np.ndarray
    obstacle_names: tuple[str, ...]
    obstacle_poses: np.ndarray
    reference_poses: np.ndarray | None
    reference_error: np.ndarray | None
    min_distance: np.ndarray
    distance_names: tuple[str, ...]
    distances: np.ndarray
    required_distances: np.ndarray
    rows: tuple[RowInfo, ...]
    residuals: np.ndarray
    satisfied: np.ndarray
    statuses: tuple[str, ...]
    solve_times: np.ndarray
    report: ControlReport


class ReferenceGoal(ObjectiveOnRobot):
    """Distance of one robot frame to a moving reference pose, on the scene's joint vector.

    ``1/2 |p(q) - p_ref|^2 + 1/2 w^2 |log(R_ref^T R(q))|^2``
    (:class:`cstr.solver.robot.objectives.SmallestCartesianMotion` with its
    reference moved every tick by :meth:`move`), ``w`` in metres per radian.

    Args:
        kinematics: kinematics of the robot (its own state).
        frame: frame id in the robot's model.
        where: the robot's joints in the scene's joint vector.
        n: length of the scene's joint vector.
        reference: (4, 4) the first reference pose.
        rotation_weight: ``w`` (m/rad).
    """

    def __init__(
        self,
        kinematics: Kinematics,
        frame: int,
        where: slice,
        n: int,
        reference: np.ndarray,
        rotation_weight: float,
    ) -> None:
        inner = SmallestCartesianMotion(
            kinematics, frame, reference, rotation_weight=rotation_weight**2, name="reference"
        )
        super().__init__(inner, where, n)
        self.inner: SmallestCartesianMotion = inner

    def move(self, T_world_ref: np.ndarray) -> None:
        """Set the reference pose (4, 4)."""
        T = np.asarray(T_world_ref, dtype=float)
        self.inner.rotation_ref = T[:3, :3].copy()
        self.inner.position_ref = T[:3, 3].copy()

    def error(self, q: np.ndarray) -> tuple[float, float]:
        """Position (m) and rotation (rad) error of the frame at scene configuration ``q``."""
        inner = self.inner
        R, p = inner.kinematics.placement(np.asarray(q, float)[self.where], inner.frame)
        return (
            float(np.linalg.norm(p - inner.position_ref)),
            float(np.linalg.norm(rotation_error(inner.rotation_ref, R))),
        )


class Controller(NamedTuple):
    """A task prepared for control: the problem, its timelines and the tick's solve.

    Build one with :func:`build_controller`; :func:`run_controller` runs it.
    """

    cp: ConfigurationProblem
    scene: Scene
    rate: float
    duration: float
    solver: str
    solve: Callable[..., Solution]  # (cp, deadline=None) -> Solution
    obstacles: Mapping[str, PoseTimeline]
    obstacle_names: tuple[str, ...]
    static_poses: Mapping[str, np.ndarray]
    reference: ReferenceGoal | None
    reference_timeline: PoseTimeline | None
    velocity_limits: np.ndarray
    notes: tuple[str, ...]


def _file(loaded: Any) -> str:
    return str(getattr(loaded, "path", None) or "<task>")


def build_controller(
    loaded: Any,
    rate: float | None = None,
    duration: float | None = None,
    solver: str | None = None,
    seed: int | None = None,
    max_time: float | None = None,
) -> Controller:
    """Prepare a loaded task (:class:`cstr.schemas.loader.LoadedTask`) for control.

    Args:
        loaded: the task, its path and scene.
        rate: control rate (Hz; default ``control.rate``, else :data:`DEFAULT_RATE`).
        duration: run length (s; default ``control.duration``, else the last
            timeline or reference key, else :data:`DEFAULT_DURATION`).
        solver: one of :data:`CONTROL_SOLVERS` (default ``control.solver``,
            else the task's solver when it is one of them, else ``quaternions``).
        seed: seed of the solver's random choices.
        max_time: time limit (s) of each NLopt run of a tick (default
            ``solver-params.max-time`` when the task sets it, else
            :data:`MAX_TIME_SHARE` of the period).

    Raises:
        InvalidTask: a task without robots, or a reference frame that is not a
            frame of its robot (located at ``control.reference.frame``).
        InputError: a non-positive rate or duration, an unknown solver.
    """
    from cstr.solver.errors import InputError
    from cstr.solver.problem import build_problem

    task = loaded.task
    control = task.control
    if not task.robots:
        raise InvalidTask(_file(loaded), [ValidationIssue("robots", "cstr control needs robots")])
    scene = loaded.scene if loaded.scene is not None else build_scene(task, _file(loaded))
    rate = float(rate if rate is not None else (control.rate if control else DEFAULT_RATE))
    if not rate > 0 or not math.isfinite(rate):
        raise InputError(f"the control rate must be a positive number of Hz, got {rate:g}")
    period = 1.0 / rate
    notes: list[str] = []

    timelines = {o.name: PoseTimeline.from_keys(o.timeline) for o in task.obstacles if o.timeline}
    reference_spec = control.reference if control else None
    ref_timeline = PoseTimeline.from_keys(reference_spec.waypoints) if reference_spec else None
    if duration is None:
        duration = control.duration if control and control.duration else None
    if duration is None:
        ends = [tl.end for tl in timelines.values()]
        ends += [ref_timeline.end] if ref_timeline is not None else []
        duration = max(ends, default=0.0) or DEFAULT_DURATION
    duration = float(duration)
    if not duration > 0 or not math.isfinite(duration):
        raise InputError(f"the run duration must be a positive number of s, got {duration:g}")

    name = solver or (control.solver if control and control.solver else None)
    if name is None:
        name = task.solver if task.solver in CONTROL_SOLVERS else "quaternions"
    if name not in CONTROL_SOLVERS:
        raise InputError(f"unknown control solver '{name}' (solvers: {', '.join(CONTROL_SOLVERS)})")

    problem = build_problem(task, loaded.path, scene)
    params = dict(problem.params or {})
    if max_time is None:
        explicit = "max_time" in task.solver_params.model_fields_set
        max_time = float(params["max-time"]) if explicit else MAX_TIME_SHARE * period
    params["max-time"] = float(max_time)
    params["restarts"] = 0
    problem = problem._replace(params=params)
    cp = build_configuration_problem(problem, scene, task.environment, task.obstacles, loaded.path)

    for term in cp.collisions:
        # a tick moves the robot by one period's joint steps: pairs farther than the
        # margin cannot become active in one solve, their distances suffice
        if term.cutoff is None:
            term.cutoff = float(term.lower.min(initial=0.0)) + COLLISION_MARGIN
        term.remember = True  # a tick returns to configurations it evaluated
    velocity = _velocity_limits(task, scene)
    cp = cp._replace(steps=velocity * period)
    for e, env in enumerate(task.environment):
        own_period = env.type != "jointVelocity" and env.period is not None
        if own_period and abs(env.period - period) > 1e-12:
            notes.append(
                f"environment[{e}] ({env.type}) keeps its own period {env.period:g} s, "
                f"not the control period {period:g} s"
            )

    reference = None
    if reference_spec is not None:
        reference, cp = _add_reference(cp, scene, reference_spec, ref_timeline, loaded)

    solve_tick, used = _tick_solver(name, seed, notes)
    static = {o.name: np.asarray(o.transformation, dtype=float) for o in task.obstacles}
    return Controller(
        cp,
        scene,
        rate,
        duration,
        used,
        solve_tick,
        timelines,
        tuple(o.name for o in task.obstacles),
        static,
        reference,
        ref_timeline,
        velocity,
        tuple(notes),
    )


def _velocity_limits(task: Any, scene: Scene) -> np.ndarray:
    """(n,) joint velocity limits: the ``jointVelocity`` entries', else the models' (eq. 2.4)."""
    v = np.concatenate([r.robot.velocity for r in scene.robots]).astype(float)
    for env in task.environment:
        if env.type != "jointVelocity":
            continue
        r = scene.robot_index(env.robot)
        entry = scene.robots[r]
        own = (
            np.asarray(env.max, dtype=float)
            if env.max is not None
            else entry.robot.velocity * (env.scale or 1.0)
        )
        v[entry.slice] = np.minimum(v[entry.slice], own)
    return v


def _add_reference(
    cp: ConfigurationProblem,
    scene: Scene,
    spec: Any,
    timeline: PoseTimeline | None,
    loaded: Any,
) -> tuple[ReferenceGoal, ConfigurationProblem]:
    """The reference goal, placed below the task's goals and above the default goal."""
    r = scene.robot_index(spec.robot)
    entry = scene.robots[r]
    try:
        ref = frame_ref(scene, r, spec.frame)
    except UnknownName as err:
        raise InvalidTask(
            _file(loaded),
            [
                ValidationIssue(
                    "control.reference.frame",
                    f"unknown {err.kind} '{err.name}' (available: {', '.join(err.available)})",
                )
            ],
        ) from err
    assert timeline is not None  # built with the spec
    kin = Kinematics(entry.robot.model)
    goal_obj = ReferenceGoal(
        kin, ref.frame_id, entry.slice, scene.n, timeline.pose(0.0), spec.rotation_weight
    )
    own = [g for g in cp.goals if g.index >= 0]
    priority = spec.priority or (max([g.priority for g in own], default=0) + 1)
    goals = list(cp.goals)
    below = max([g.priority for g in goals if g.index >= 0] + [priority]) + 1
    goals = [
        g._replace(priority=below) if g.index < 0 and g.type == "closestConfiguration" else g
        for g in goals
    ]
    goals.append(Goal("reference", -1, "reference", priority, goal_obj, False))
    return goal_obj, cp._replace(goals=tuple(goals))


def _tick_solver(
    name: str, seed: int | None, notes: list[str]
) -> tuple[Callable[[ConfigurationProblem], Solution], str]:
    """The per-tick solve for ``name`` and the solver's name as run."""
    if name == "hybrid":
        try:
            from cstr.solver.robot import hybrid
        except ImportError:
            hybrid = None
        solve = getattr(hybrid, "solve", None)
        if solve is not None and "seed_value" in inspect.signature(solve).parameters:
            return (
                lambda cp, deadline=None: solve(
                    cp, seed_value=seed, details=False, deadline=deadline
                )
            ), "hybrid"
        notes.append(
            "the hybrid solver has no per-tick solve here (cstr.solver.robot.hybrid.solve); "
            "each tick ran the configuration-space iterative solver (quaternions)"
        )
        name = "quaternions"

    def tick(cp: ConfigurationProblem, deadline: float | None = None) -> Solution:
        return solve_configuration(cp, solver=name, seed=seed, details=False, deadline=deadline)

    return tick, name


def _poses_at(ctl: Controller, t: float) -> dict[str, np.ndarray]:
    return {name: tl.pose(t) for name, tl in ctl.obstacles.items()}


def _row_values(cp: ConfigurationProblem, solution: Solution) -> tuple[np.ndarray, np.ndarray]:
    """(R,) residuals and satisfaction of every row of ``cp``, read from the solution."""
    geometric = {c.index: c for c in solution.constraints}
    environment = {e.index: e for e in solution.environment}
    res, ok = np.zeros(len(cp.rows)), np.ones(len(cp.rows), dtype=bool)
    for i, row in enumerate(cp.rows):
        report = (geometric if row.kind == "geometric" else environment).get(row.index)
        if report is not None:
            res[i], ok[i] = report.residual, report.satisfied
    return res, ok


def _configuration(scene: Scene, solution: Solution) -> np.ndarray:
    return np.concatenate([np.asarray(r.configuration, dtype=float) for r in solution.robots])


def _distances(cp: ConfigurationProblem, q: np.ndarray) -> np.ndarray:
    """(C,) least link–obstacle distance of each ``collision`` entry at ``q`` (m)."""
    return np.array([r.term.closest(q)[0] for r in cp.rows if r.type == "collision"])


def _settle(ctl: Controller, q: np.ndarray, solve: Callable) -> tuple[np.ndarray, bool]:
    """An untimed solve without velocity limits when the start violates priority 1."""
    cp = ctl.cp.advanced(q, {**_poses_at(ctl, 0.0)})
    top = min([r.priority for r in cp.rows], default=1)
    ctol = float((cp.problem.params or {}).get("constraint-tol", 1e-6))
    if all(
        float(np.max(r.term.violation(q) / r.slope, initial=0.0)) <= ctol
        for r in cp.rows
        if r.priority == top
    ):
        return q, False
    assert cp.limits is not None  # built by build_configuration_problem
    lo, hi = cp.limits
    goals = tuple(g for g in cp.goals if g.type != "reference")
    free = cp._replace(lower=lo.copy(), upper=hi.copy(), goals=goals)
    params = dict(cp.problem.params or {})
    params["max-time"] = max(float(params.get("max-time", 0.0)), 1.0)
    free = free._replace(problem=free.problem._replace(params=params))
    return _configuration(ctl.scene, solve(free)), True


def _lookahead(ctl: Controller, seed: int | None) -> Lookahead | None:
    """The look-ahead of a controller with moving obstacles and collision rows, else None."""
    if not ctl.obstacles or not any(r.type == "collision" for r in ctl.cp.rows):
        return None
    name = ctl.solver if ctl.solver != "hybrid" else "quaternions"

    def solve_from(cp: ConfigurationProblem, q0: np.ndarray) -> Solution:
        return solve_configuration(cp, solver=name, seed=seed, initial=q0, details=False)

    rng = np.random.default_rng(0 if seed is None else seed)
    return Lookahead(ctl.cp, ctl.obstacles, ctl.velocity_limits, solve_from, rng)


def _tick_budget(ctl: Controller) -> float:
    """Time (s) from a tick's start after which the look-ahead draws no more seeds.

    :data:`LOOKAHEAD_SHARE` of the period, or the NLopt time limit of a tick when larger
    (a caller that gives every run a generous limit gets every seed).
    """
    max_time = float((ctl.cp.problem.params or {}).get("max-time", 0.0))
    return max(LOOKAHEAD_SHARE / ctl.rate, max_time)


def _solve_share(ctl: Controller, lookahead: bool) -> float:
    """Time (s) from a tick's start by which its solve ends (the solve's deadline).

    :data:`SOLVE_SHARE` of the period, less :data:`LOOKAHEAD_RESERVE` of it when the
    look-ahead runs after the solve, or the NLopt time limit of a run when larger
    (a caller that gives every run a generous limit keeps every run).
    """
    max_time = float((ctl.cp.problem.params or {}).get("max-time", 0.0))
    share = SOLVE_SHARE - (LOOKAHEAD_RESERVE if lookahead else 0.0)
    return max(share / ctl.rate, max_time)


def _lookahead_note(stats: LookaheadStats) -> str:
    return (
        f"look-ahead: threatened at {stats.threatened_ticks} ticks, {stats.candidates} "
        f"manifold seeds over {stats.search_ticks} ticks, {stats.targets} targets set "
        f"({stats.dropped} dropped), {stats.reseeded_ticks} ticks re-seeded towards the target"
    )


def run_controller(
    loaded: Any,
    rate: float | None = None,
    duration: float | None = None,
    solver: str | None = None,
    seed: int | None = None,
    max_time: float | None = None,
    lookahead: bool | None = None,
) -> ControlRun:
    """Run the controller on a loaded task and record every tick (module docstring).

    Args:
        loaded: a :class:`cstr.schemas.loader.LoadedTask` with robots.
        rate: control rate (Hz), see :func:`build_controller`.
        duration: run length (s), see :func:`build_controller`.
        solver: the tick's solver, see :func:`build_controller`.
        seed: seed of the solver's random choices.
        max_time: time limit (s) of each NLopt run of a tick, see :func:`build_controller`.
        lookahead: read the obstacles' timelines ahead and move to a clear part of
            the solution set in time (:class:`cstr.solver.robot.lookahead.Lookahead`);
            False runs the purely reactive tick; None (default) looks ahead when the
            solution set at the first tick has at most :data:`LOOKAHEAD_MAX_DOF` joint
            DoF (with more, the reactive step can go around an obstacle; with one it
            can only move along a curve, and the side it takes may be a dead end).

    Returns:
        The recorded run and its report.

    Raises:
        InvalidTask, InputError: see :func:`build_controller`.
    """
    ctl = build_controller(loaded, rate, duration, solver, seed, max_time)
    scene, period = ctl.scene, 1.0 / ctl.rate
    count = int(math.floor(ctl.duration * ctl.rate + _TICK_EPS)) + 1
    times = np.arange(count) * period
    notes = list(ctl.notes)

    start = scene.start.copy()
    q_prev, settled = _settle(ctl, start, ctl.solve)
    if settled:
        notes.append(
            "the start violated priority-1 constraints at t = 0: an untimed solve without "
            f"velocity limits moved it by up to {np.max(np.abs(q_prev - start)):.3g} rad/m first"
        )
    initial = q_prev.copy()
    mounts = sorted(scene.bound.items())
    n, n_tools, n_obstacles = scene.n, len(mounts), len(ctl.obstacle_names)
    qs = np.zeros((count, n))
    tools = np.zeros((count, n_tools, 4, 4))
    obstacles = np.zeros((count, n_obstacles, 4, 4))
    ref_poses = np.zeros((count, 4, 4)) if ctl.reference is not None else None
    ref_error = np.zeros((count, 2)) if ctl.reference is not None else None
    collision_rows = [r for r in ctl.cp.rows if r.type == "collision"]
    dist = np.zeros((count, len(collision_rows)))
    R = len(ctl.cp.rows)
    residuals, satisfied = np.zeros((count, R)), np.ones((count, R), dtype=bool)
    statuses: list[str] = []
    solve_times = np.zeros(count)
    cp = ctl.cp
    if lookahead is None:
        dof = _dof(ctl.cp.advanced(q_prev, _poses_at(ctl, 0.0)), q_prev)
        lookahead = dof <= LOOKAHEAD_MAX_DOF
        if lookahead and ctl.obstacles:
            notes.append(f"look-ahead on: the solution set has {dof} joint DoF at the start")
    ahead = _lookahead(ctl, seed) if lookahead else None
    if ahead is not None:
        ahead.warm_up(q_prev)
    budget = _tick_budget(ctl)
    share = _solve_share(ctl, ahead is not None)
    # what the run built so far lives on: the garbage collector's passes in the
    # ticks (a full pass over the models and task is milliseconds) skip it
    gc.freeze()
    try:
        for k, t in enumerate(times):
            poses = _poses_at(ctl, float(t))
            if ctl.reference is not None:
                assert ctl.reference_timeline is not None and ref_poses is not None
                ref_poses[k] = ctl.reference_timeline.pose(float(t))
                ctl.reference.move(ref_poses[k])
            cp = cp.advanced(q_prev, poses)
            tic = time.perf_counter()
            tick_cp = ahead.goals(cp) if ahead is not None else cp
            solution = ctl.solve(tick_cp, deadline=tic + share)
            q = _configuration(scene, solution)
            if ahead is not None:
                q, solution = ahead.reseed(tick_cp, q_prev, q, solution, tic + 0.5 * budget)
                ahead.plan(cp, q, float(t), tic + budget)
            solve_times[k] = time.perf_counter() - tic
            qs[k] = q
            statuses.append(solution.status)
            residuals[k], satisfied[k] = _row_values(cp, solution)
            dist[k] = _distances(cp, q)
            for m, (_, mount) in enumerate(mounts):
                tools[k, m] = scene.tool_pose(mount, q)
            for o, name in enumerate(ctl.obstacle_names):
                obstacles[k, o] = poses.get(name, ctl.static_poses[name])
            if ref_error is not None and ctl.reference is not None:
                ref_error[k] = ctl.reference.error(q)
            q_prev = q
    finally:
        gc.unfreeze()
    if ahead is not None and ahead.stats().threatened_ticks:
        notes.append(_lookahead_note(ahead.stats()))
    rows = tuple(RowInfo(r.name, r.kind, r.index, r.type, r.priority, r.unit) for r in ctl.cp.rows)
    dmin = dist.min(axis=1, initial=math.inf)
    names = tuple(r.name for r in collision_rows)
    required = np.array([float(r.term.lower.min(initial=math.inf)) for r in collision_rows])
    report = _report(
        ctl,
        times,
        qs,
        initial,
        (names, dist, required),
        rows,
        residuals,
        satisfied,
        statuses,
        solve_times,
        tuple(notes),
    )
    joint_names = tuple(f"{r.name}/{j}" for r in scene.robots for j in r.robot.joint_names)
    tool_names = tuple(f"{scene.robots[m.robot].name}/tool{obj}" for obj, m in mounts)
    return ControlRun(
        times,
        qs,
        joint_names,
        start,
        initial,
        settled,
        ctl.velocity_limits.copy(),
        tool_names,
        tools,
        ctl.obstacle_names,
        obstacles,
        ref_poses,
        ref_error,
        dmin,
        names,
        dist,
        required,
        rows,
        residuals,
        satisfied,
        tuple(statuses),
        solve_times,
        report,
    )


def _report(
    ctl: Controller,
    times: np.ndarray,
    qs: np.ndarray,
    initial: np.ndarray,
    distances: tuple[tuple[str, ...], np.ndarray, np.ndarray],
    rows: tuple[RowInfo, ...],
    residuals: np.ndarray,
    satisfied: np.ndarray,
    statuses: list[str],
    solve_times: np.ndarray,
    notes: tuple[str, ...],
) -> ControlReport:
    period = 1.0 / ctl.rate
    levels = sorted({r.priority for r in rows})
    worst = {p: 0.0 for p in levels}
    violated = {p: 0 for p in levels}
    for p in levels:
        cols = [i for i, r in enumerate(rows) if r.priority == p]
        worst[p] = float(residuals[:, cols].max(initial=0.0))
        violated[p] = int(np.sum(~satisfied[:, cols].all(axis=1)))
    steps = np.abs(np.diff(np.vstack([initial, qs]), axis=0)) * ctl.rate
    share = float(np.max(steps / ctl.velocity_limits, initial=0.0))
    names, dist, required = distances
    least = dist.min(axis=0, initial=math.inf) if dist.size else np.zeros(0)
    counts: dict[str, int] = {}
    for s in statuses:
        counts[s] = counts.get(s, 0) + 1
    return ControlReport(
        ticks=len(times),
        rate=ctl.rate,
        period=period,
        duration=float(times[-1]),
        deadline_misses=int(np.sum(solve_times > period)),
        median_solve_time=float(np.median(solve_times)),
        p95_solve_time=float(np.percentile(solve_times, 95)),
        worst_solve_time=float(solve_times.max()),
        worst_violation=worst,
        violated_ticks=violated,
        min_distance=float(dist.min(initial=math.inf)),
        distances={n: (float(d), float(m)) for n, d, m in zip(names, least, required, strict=True)},
        max_velocity_share=share,
        statuses=counts,
        solver=ctl.solver,
        notes=notes,
    )
