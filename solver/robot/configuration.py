"""The iterative solver in configuration space (thesis Section 3.5.2, eq. 3.8, Algorithm 2).

The variables are the joint positions ``q`` of every robot of the scene
(:mod:`cstr.solver.robot.scene`). Every constraint is a set of rows
``lb <= g(q) <= ub`` with an analytic Jacobian (:mod:`cstr.solver.robot.joint_rows`):

- **geometric constraints** between object features are the rows of the
  operational-space model (:class:`cstr.solver.iterative.model.Model`),
  evaluated at the object poses that ``q`` gives (tool frames ``FK(q)
  T_flange_tool``, grasped objects with them, the other objects static) and
  chained with the robots' Jacobians: ``dg/dq = dg/d(twist) . [J_v(o); J_w]``,
  ``o`` the object's origin (eqs. 3.6-3.7 with the analytic Jacobian in place
  of central differences);
- **environment constraints** (Table 2.6): collision distances ``d >= d_min``
  (eq. 2.3) from :mod:`cstr.solver.robot.collision`, Cartesian and whole-body
  velocity limits, least manipulability; joint limits and joint velocity
  limits are box bounds of ``q`` (eq. 2.4);
- **goals**: closest joint configuration (eq. 3.8, the default goal),
  smallest Cartesian motion, manipulability maximisation.

Solving (NLopt SLSQP, COBYLA on request): a direct run minimises the goals
subject to every constraint; when some constraint still fails, the priority
levels run in turn (Algorithm 2): level ``i`` minimises the penalty (eq. 3.9)
of its own rows subject to the higher levels, whose unmet bounds are frozen
at the values they reached, and a final run minimises the goals within the
frozen bounds. Several goals are minimised in priority order, each frozen at
its optimum (plus a small slack) for the next, as the thesis freezes
unbounded constraints. ``restarts`` adds runs from random configurations.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from cstr.solver.geometry.rank import rank
from cstr.solver.iterative.solver import settings_from
from cstr.solver.problem import Problem
from cstr.solver.robot.joint_rows import (
    CollisionTerm,
    GeometricRows,
    GeometricTerm,
    Goal,
    ObjectiveOnRobot,
    OnRobot,
    Row,
    independent,
    violation,
)
from cstr.solver.robot.kinematics import Kinematics
from cstr.solver.robot.scene import Scene, frame_ref
from cstr.solver.robot.terms import Objective, Term
from cstr.solver.solution import (
    ConstraintReport,
    EnvironmentReport,
    ObjectSolution,
    RobotSolution,
    Solution,
)

if TYPE_CHECKING:
    from cstr.schemas.robots import EnvironmentConstraint, Obstacle

__all__ = [
    "Row",
    "Goal",
    "ObjectiveOnRobot",
    "violation",
    "ConfigurationProblem",
    "build_configuration_problem",
    "solve",
    "task_nullspaces",
]

_STATIONARY_GRADIENT = 1e-12  # a goal gradient below this (per joint) cannot improve a start
_STALL_EVALS = 150  # SLSQP evaluations without a tenth less violation: the run has stalled
_STALL_FAR = 1e-3  # m or rad: a stalled run this far from feasible is stopped
_GOAL_SLACK = 1e-6  # relative slack of a goal frozen at its optimum for the next goal
_DEFAULT_MAX_TIME = 2.0  # s per NLopt run when the task does not set max-time


class ConfigurationProblem(NamedTuple):
    """Everything one configuration-space solve needs."""

    scene: Scene
    problem: Problem
    rows: tuple[Row, ...]
    goals: tuple[Goal, ...]
    lower: np.ndarray  # (n,) box bounds of q: joint limits, margins, velocity limits
    upper: np.ndarray
    geometry: GeometricRows | None
    collisions: tuple[Any, ...]
    limits: tuple[np.ndarray, np.ndarray] | None = None  # joint limits with margins (n,)
    steps: np.ndarray | None = None  # (n,) largest joint step per period (inf: none)
    start: np.ndarray | None = None  # (n,) the configuration the period starts from

    def advanced(
        self, q_prev: np.ndarray, obstacles: Mapping[str, np.ndarray] | None = None
    ) -> ConfigurationProblem:
        """The same problem for the next control period, starting from ``q_prev``.

        Velocity limits move to ``q_prev`` (joint steps, Cartesian and zone
        speeds), the goals that refer to the start refer to ``q_prev``, and the
        obstacles named in ``obstacles`` move to their new world poses (4, 4).
        The terms are updated in place; the returned problem has the new bounds.
        """
        q_prev = np.asarray(q_prev, dtype=float)
        for row in self.rows:
            inner = getattr(row.term, "inner", None)
            if inner is not None and hasattr(inner, "set_previous"):
                inner.set_previous(q_prev[row.term.where])
        for goal in self.goals:
            if goal.follows_start:
                _retarget(goal.objective, q_prev)
        for term in self.collisions:
            for name, T in (obstacles or {}).items():
                term.collision.move_obstacle(name, T)
            term.forget()  # distances cached for a configuration are stale now
        lower, upper = _box(self.limits, self.steps, q_prev)
        return self._replace(lower=lower, upper=upper, start=q_prev.copy())


# --- building the problem -------------------------------------------------------------------


def build_configuration_problem(
    problem: Problem,
    scene: Scene,
    environment: Sequence[EnvironmentConstraint] = (),
    obstacles: Sequence[Obstacle] = (),
    task_file: Any = None,
) -> ConfigurationProblem:
    """Turn the geometric constraints and the environment entries into rows and goals.

    Args:
        problem: the task's objects and geometric constraints (start poses from the scene).
        scene: robots and bound objects.
        environment: the task's ``environment`` entries.
        obstacles: the task's ``obstacles``.
        task_file: the task file (mesh paths of obstacles are relative to its folder).
    """
    n = scene.n
    kin = [Kinematics(r.robot.model) for r in scene.robots]
    rows: list[Row] = []
    geometry = None
    if problem.constraints:
        geometry = GeometricRows(problem, scene, kin)
        model = geometry.model
        units = _units(geometry)
        for i, spec in enumerate(problem.constraints):
            term = GeometricTerm(geometry, i, spec.name)
            slope = np.maximum(model.tol_ub[term.rows_idx], model.tol_lb[term.rows_idx])
            rows.append(
                Row(spec.name, "geometric", i, spec.type, spec.priority, term, slope, units[i])
            )
    lower, upper = scene.lower.copy(), scene.upper.copy()
    steps = np.full(n, np.inf)
    goals: list[Goal] = []
    collisions = []
    coll_objects = _collision_models(scene, problem, obstacles, task_file)
    for e, env in enumerate(environment):
        r = scene.robot_index(env.robot)
        entry = scene.robots[r]
        where, k = entry.slice, kin[r]
        name = env.name or f"{env.type}{e}"
        q0 = entry.start
        if env.type == "jointLimits":
            m = env.margin or 0.0
            lower[where] = np.maximum(lower[where], entry.robot.lower + m)
            upper[where] = np.minimum(upper[where], entry.robot.upper - m)
        elif env.type == "jointVelocity":
            v = (
                np.asarray(env.max, dtype=float)
                if env.max is not None
                else (entry.robot.velocity * (env.scale or 1.0))
            )
            steps[where] = np.minimum(steps[where], v * env.period)
        elif env.type == "cartesianVelocity":
            from cstr.solver.robot.velocity import CartesianVelocityLimit

            fid = _tool_frame(scene, r, env.frame, kin)
            term = CartesianVelocityLimit(
                k, fid, q0, env.period, linear=env.max, angular=env.max_angular, name=name
            )
            rows.append(_env_row(name, e, env, OnRobot(term, where, n)))
        elif env.type == "zones":
            from cstr.solver.robot.zones import (
                BoxZone,
                MonitoredPoint,
                SphereZone,
                WholeBodyZones,
                body_origins,
            )

            points = (
                [MonitoredPoint(_tool_frame(scene, r, f, kin)) for f in env.frames]
                if env.frames
                else body_origins(k)
            )
            zones = []
            for z, zone in enumerate(env.zones or ()):
                T = np.asarray(zone.transformation, dtype=float)
                label = zone.name or f"zone{z}"
                if zone.shape == "sphere":
                    zones.append(SphereZone(T[:3, 3], zone.radius, zone.max, label))
                else:
                    zones.append(BoxZone(T, 0.5 * np.asarray(zone.size), zone.max, label))
            glob = float(env.max) if env.max is not None else math.inf
            term = WholeBodyZones(k, points, zones, glob, q0, env.period, name=name)
            rows.append(_env_row(name, e, env, OnRobot(term, where, n)))
        elif env.type in ("collision", "selfCollision"):
            collision = coll_objects.build(r, env)
            term = CollisionTerm(collision, env.min, name, where, n)
            collisions.append(term)
            rows.append(_env_row(name, e, env, term))
        elif env.type == "manipulability":
            from cstr.solver.robot.manipulability import (
                ManipulabilityObjective,
                MinManipulability,
            )

            fid = _tool_frame(scene, r, env.frame, kin)
            part = "position" if env.translation_only else "full"
            if env.min is not None:
                term = MinManipulability(k, fid, env.min, part=part, name=name)
                rows.append(_env_row(name, e, env, OnRobot(term, where, n)))
            else:
                obj = ManipulabilityObjective(k, fid, part=part, name=name)
                goals.append(Goal(name, e, env.type, env.priority, ObjectiveOnRobot(obj, where, n)))
        elif env.type == "closestConfiguration":
            from cstr.solver.robot.objectives import ClosestConfiguration

            ref = np.asarray(env.reference, dtype=float) if env.reference is not None else q0
            obj = ClosestConfiguration(ref, env.weights, name=name)
            wrapped = ObjectiveOnRobot(obj, where, n)
            follows = env.reference is None
            goals.append(Goal(name, e, env.type, env.priority, wrapped, follows))
        elif env.type == "smallestMotion":
            from cstr.solver.robot.objectives import SmallestCartesianMotion

            fid = _tool_frame(scene, r, env.frame, kin)
            w = 0.1 if env.rotation_weight is None else env.rotation_weight
            obj = SmallestCartesianMotion(k, fid, k.pose(q0, fid), rotation_weight=w * w, name=name)
            wrapped = ObjectiveOnRobot(obj, where, n)
            goals.append(Goal(name, e, env.type, env.priority, wrapped, True))
    if not any(g.type == "closestConfiguration" for g in goals):
        from cstr.solver.robot.objectives import ClosestConfiguration

        # eq. (3.8): the nearest configuration, after every goal the task gives
        lowest = max([g.priority for g in goals] + [0]) + 1
        obj = ClosestConfiguration(scene.start)
        goals.append(Goal("closest_configuration", -1, "closestConfiguration", lowest, obj, True))
    limits = (lower.copy(), upper.copy())
    box_lo, box_hi = _box(limits, steps, scene.start)
    return ConfigurationProblem(
        scene,
        problem,
        tuple(rows),
        tuple(goals),
        box_lo,
        box_hi,
        geometry,
        tuple(collisions),
        limits,
        steps,
        scene.start.copy(),
    )


def _retarget(objective: Objective, q_prev: np.ndarray) -> None:
    """Point a start-referenced goal at ``q_prev`` (scene joint vector)."""
    where = getattr(objective, "where", slice(None))
    inner = getattr(objective, "inner", objective)
    q = np.asarray(q_prev, dtype=float)[where]
    if hasattr(inner, "q_ref"):  # closest configuration
        inner.q_ref = q.copy()
    elif hasattr(inner, "position_ref"):  # smallest Cartesian motion
        R, p = inner.kinematics.placement(q, inner.frame)
        inner.rotation_ref, inner.position_ref = R.copy(), p.copy()


def _box(
    limits: tuple[np.ndarray, np.ndarray] | None, steps: np.ndarray | None, q_prev: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Box bounds of ``q``: joint limits intersected with the steps around ``q_prev`` (eq. 2.4).

    A start outside the box (it moved past a limit) keeps the box non-empty by
    including the start's nearest point of the limits.
    """
    assert limits is not None  # built by build_configuration_problem
    lo, hi = limits
    if steps is not None:
        lo = np.maximum(lo, np.minimum(q_prev - steps, hi))
        hi = np.minimum(hi, np.maximum(q_prev + steps, lo))
    return lo, np.maximum(lo, hi)


def _units(geometry: GeometricRows) -> list[str]:
    """The unit of each geometric constraint's residual (m or rad)."""
    x0 = geometry.model.x0
    return list(geometry.model.residuals(x0).units)


def _env_row(name: str, index: int, env: EnvironmentConstraint, term: Term) -> Row:
    """An environment row with its slope against the violation in m or rad.

    Distances are in metres already. Speed rows are squared displacements over
    the period (:mod:`cstr.solver.robot.velocity`), ``|dp|^2 <= (v dt)^2``,
    whose slope against ``|dp|`` at the bound is ``2 v dt``.
    """
    slope = np.ones(term.size)
    unit = ""
    if env.type in ("collision", "selfCollision"):
        unit = "m"
    elif env.type in ("cartesianVelocity", "zones"):
        ub = term.upper
        finite = np.isfinite(ub) & (ub > 0)
        slope[finite] = 2.0 * np.sqrt(ub[finite])
        unit = "m" if env.type == "zones" or env.max_angular is None else "m or rad"
    return Row(name, "environment", index, env.type, env.priority, term, slope, unit)


def _tool_frame(scene: Scene, robot: int, name: str | None, kin: Sequence[Kinematics]) -> int:
    """The frame id of an environment entry's frame (tool frames are frames of the model)."""
    return frame_ref(scene, robot, name).frame_id


class _CollisionModels:
    """Builds the distance queries of ``collision``/``selfCollision`` entries."""

    def __init__(
        self, scene: Scene, obstacles: Sequence[Any], grasped: Sequence[tuple] = ()
    ) -> None:
        self.scene, self.obstacles = scene, obstacles
        self.grasped = grasped  # (holding object id, T_tool_object, mesh path, name)

    def build(self, robot: int, env: EnvironmentConstraint) -> Any:
        from cstr.solver.robot.collision import RobotCollision

        entry = self.scene.robots[robot]
        rb = entry.robot
        if env.type == "selfCollision":
            rc = RobotCollision(rb.model, rb.collision_model, (), rb.srdf, self_collision=True)
            # only link-link pairs: obstacles are another entry's business
        else:
            chosen = [o for o in self.obstacles if env.obstacles is None or o.name in env.obstacles]
            collision_model = rb.collision_model
            if env.links is not None:
                collision_model = _links_only(rb, env.links)
            rc = RobotCollision(rb.model, collision_model, chosen, None, self_collision=False)
        self._attach_tools(rc, entry)
        return rc

    def _attach_tools(self, rc: Any, entry: Any) -> None:
        from cstr.solver.robot.shapes import Obstacle as Shape
        from cstr.solver.robot.shapes import obstacle_geometry

        for mount in entry.mounts:
            tool = mount.tool
            if tool is None:
                continue
            for s, (shape, dims, T_tool_shape) in enumerate(getattr(tool, "collision_shapes", ())):
                geometry = obstacle_geometry(Shape("tool", shape, tuple(dims), np.eye(4)))
                T = mount.T_flange_tool @ np.asarray(T_tool_shape, dtype=float)
                rc.attach(mount.frame_id, geometry, T, f"{tool.name}{mount.object_id}_{s}")
        self._attach_grasped(rc, entry)

    def _attach_grasped(self, rc: Any, entry: Any) -> None:
        """Grasped objects with a mesh collide as their convex hull, carried by the tool."""
        from cstr.solver.robot.shapes import convex_from_hull, mesh_hull

        mounts = {m.object_id: m for m in entry.mounts}
        for holder, T_tool_obj, path, name in self.grasped:
            mount = mounts.get(holder)
            if mount is None:
                continue
            geometry = convex_from_hull(mesh_hull(path))
            T = mount.T_flange_tool @ T_tool_obj
            # on the flange's body like the tool: never paired with the tool's shapes
            rc.attach(mount.frame_id, geometry, T, name)


def _links_only(robot: Any, links: Sequence[str]) -> Any:
    """A copy of the robot's collision model with the geometries of the named links only."""
    import pinocchio as pin

    from cstr.solver.errors import UnknownFrame

    gm = pin.GeometryModel()
    names = {robot.model.frames[g.parentFrame].name for g in robot.collision_model.geometryObjects}
    for link in links:
        if link not in names:
            raise UnknownFrame(link, sorted(names), where="environment links")
    for g in robot.collision_model.geometryObjects:
        if robot.model.frames[g.parentFrame].name in links:
            gm.addGeometryObject(g)
    return gm


def _collision_models(
    scene: Scene, problem: Problem, obstacles: Sequence[Any], task_file: Any
) -> _CollisionModels:
    from cstr.solver.robot.shapes import Obstacle as Shape

    shapes = []
    for o in obstacles:
        if o.shape == "box":
            dims: tuple[float, ...] = tuple(o.size)
        elif o.shape == "sphere":
            dims = (o.radius,)
        elif o.shape in ("cylinder", "capsule"):
            dims = (o.radius, o.length)
        else:
            dims = (o.scale,)
        mesh = None
        if o.file is not None:
            base = Path(task_file).parent if task_file is not None else Path(".")
            mesh = (base / o.file).resolve()
        shapes.append(Shape(o.name, o.shape, dims, np.asarray(o.transformation, float), mesh))
    grasped = []
    for obj, (holder, T_tool_obj) in scene.attached.items():
        spec = problem.objects.get(obj)
        if spec is None or spec.file is None:
            continue
        base = Path(task_file).parent if task_file is not None else Path(".")
        path = (base / spec.file).resolve()
        if path.is_file():
            grasped.append((holder, T_tool_obj, path, spec.label))
    return _CollisionModels(scene, shapes, grasped)


# --- NLopt ----------------------------------------------------------------------------------


class _Run(NamedTuple):
    q: np.ndarray
    result: str
    stopped: bool


_STOPPED = {5: "MAXEVAL_REACHED", 6: "MAXTIME_REACHED"}
_FAILED = {"-1", "-4", "-5"}  # NLopt FAILURE, ROUNDOFF_LIMITED; -5: stopped as stalled (ours)
_RETRIES = 3
_RETRY_STEP = 0.05  # rad or m: spread of the perturbed starts after a failed run
_RETRY_SEED = 20261213


class _Clock:
    """A solve's deadline (a ``time.perf_counter()`` value; inf: none) and whether it cut."""

    def __init__(self, deadline: float | None = None) -> None:
        self.deadline = math.inf if deadline is None else float(deadline)
        self.cut = False  # a run was shortened or skipped for the deadline

    def late(self) -> bool:
        """Whether the deadline has passed (noted as a cut)."""
        if self.deadline < math.inf and time.perf_counter() >= self.deadline:
            self.cut = True
            return True
        return False

    def left(self) -> float:
        """Seconds to the deadline (inf: none)."""
        return self.deadline - time.perf_counter() if self.deadline < math.inf else math.inf


def _optimise(
    cp: ConfigurationProblem,
    q0: np.ndarray,
    hard: Sequence[tuple[Row, np.ndarray, np.ndarray]],
    objective: Callable[[np.ndarray], tuple[float, np.ndarray]],
    settings: Any,
    ctol: float,
    clock: _Clock | None = None,
) -> _Run:
    """:func:`_optimise_once`, retried from nearby starts when SLSQP fails at once.

    A start where a row's gradient vanishes (a perpendicularity row at parallel
    directions, a distance at a singular configuration) makes SLSQP's step
    undefined; a small seeded perturbation of the start moves off that point.
    """
    checked = hard
    if cp.geometry is not None:
        hard = independent(cp.geometry, hard)
    clock = _Clock() if clock is None else clock
    run = _optimise_once(cp, q0, hard, objective, settings, ctol, clock)
    rng = np.random.default_rng(_RETRY_SEED)
    for _ in range(_RETRIES):
        if run.result not in _FAILED or all(
            violation(r, run.q, lb, ub) <= ctol for r, lb, ub in checked
        ):
            break
        if clock.late():
            break  # no retry after the deadline
        q1 = np.clip(q0 + rng.normal(scale=_RETRY_STEP, size=len(q0)), cp.lower, cp.upper)
        run = _optimise_once(cp, q1, hard, objective, settings, ctol, clock)
    return run


def _optimise_once(
    cp: ConfigurationProblem,
    q0: np.ndarray,
    hard: Sequence[tuple[Row, np.ndarray, np.ndarray]],
    objective: Callable[[np.ndarray], tuple[float, np.ndarray]],
    settings: Any,
    ctol: float,
    clock: _Clock | None = None,
) -> _Run:
    """Minimise ``objective`` subject to the hard rows (with these bounds) and the box of ``q``.

    The run's time limit is ``settings.max_time`` or the time left to the
    clock's deadline, whichever is shorter; past the deadline no run starts
    (the start is returned, stopped), and a run stops before an evaluation
    that would end past it (:class:`_Pace`). The rows are
    evaluated once per configuration for the objective and both constraints
    (:class:`_HardRows`).
    """
    import nlopt

    max_time, shortened = settings.max_time, False
    if clock is not None and clock.deadline < math.inf:
        left = clock.left()
        if left <= 0.0:
            clock.cut = True
            return _Run(np.clip(q0, cp.lower, cp.upper), "DEADLINE", True)
        if not max_time or left < max_time:  # NLopt's 0 is no limit
            max_time, shortened = left, True

    n = len(q0)
    algorithm = nlopt.LN_COBYLA if settings.algorithm == "cobyla" else nlopt.LD_SLSQP
    opt = nlopt.opt(algorithm, n)
    lo, hi = cp.lower, cp.upper
    opt.set_lower_bounds(lo.tolist())
    opt.set_upper_bounds(hi.tolist())
    rows = _HardRows(hard, ctol)
    best: dict[str, Any] = {"q": q0.copy(), "f": math.inf, "feasible": False}
    # the least violation seen, and at which evaluation it last fell by a tenth
    stall = {"v": math.inf, "q": q0.copy(), "at": 0, "evals": 0}
    window = _STALL_EVALS * (10 if settings.algorithm == "cobyla" else 1)
    # with a deadline, a run stops before an evaluation that would end past it
    pace = _Pace(clock.deadline if clock is not None else math.inf)

    def f(x: np.ndarray, grad: np.ndarray) -> float:
        pace.check()
        rows.at(x)  # every hard row at x, once (the constraints below read them)
        value, g = objective(x)
        if grad.size:
            grad[:] = g
        stall["evals"] += 1
        v = rows.violation()
        if v <= ctol and (value < best["f"] or not best["feasible"]):
            best.update(q=x.copy(), f=value, feasible=True)
        if v < 0.9 * stall["v"]:
            stall.update(v=v, q=x.copy(), at=stall["evals"])
        elif (
            not best["feasible"]
            and stall["v"] > _STALL_FAR
            and stall["evals"] - stall["at"] > window
        ):
            raise nlopt.ForcedStop  # stalled far from feasible: more time will not help
        return value

    def c_eq(result: np.ndarray, x: np.ndarray, grad: np.ndarray) -> None:
        rows.at(x)
        result[:] = rows.eq_values
        if grad.size:
            grad[:] = rows.eq_jacobian()

    def c_in(result: np.ndarray, x: np.ndarray, grad: np.ndarray) -> None:
        rows.at(x)
        result[:] = rows.in_values
        if grad.size:
            grad[:] = rows.in_jacobian()

    if rows.eq_tol:
        opt.add_equality_mconstraint(c_eq, rows.eq_tol)
    if rows.in_tol:
        opt.add_inequality_mconstraint(c_in, rows.in_tol)
    opt.set_min_objective(f)
    opt.set_ftol_rel(settings.f_tol)
    opt.set_ftol_abs(settings.f_tol_abs)
    opt.set_xtol_rel(settings.x_tol)
    opt.set_xtol_abs(settings.x_tol_abs)
    opt.set_maxtime(max_time)
    if settings.max_evals:
        opt.set_maxeval(settings.max_evals)
    if settings.algorithm == "cobyla":
        opt.set_initial_step(0.05)
    start = np.clip(q0, lo, hi)
    try:
        q = opt.optimize(start)
        code = opt.last_optimize_result()
    except nlopt.ForcedStop:
        # stalled (-5), or a non-finite step: failed (-4), retried from a perturbed start;
        # or the deadline is too near for another evaluation: stopped at max-time (6)
        q = best["q"] if best["feasible"] else stall["q"]
        code = 6 if pace.stopped else (-4 if rows.nan else -5)
        if pace.stopped and clock is not None:
            clock.cut = True
    except (nlopt.exception, RuntimeError, ValueError, nlopt.RoundoffLimited):
        q, code = (best["q"] if best["feasible"] else stall["q"]), -4
    if best["feasible"] and rows.violation_at(q) > ctol:
        q = best["q"]
    if shortened and code == 6 and clock is not None:
        clock.cut = True  # the run ended at the deadline, not at its own max-time
    return _Run(np.asarray(q, dtype=float), _STOPPED.get(code, str(code)), code in _STOPPED)


class _Pace:
    """Stops a run before an evaluation that would end past the deadline (``perf_counter``).

    NLopt checks its time limit after each evaluation, so a run may end one
    evaluation past it. This keeps the mean time between the objective's calls
    (an SLSQP iteration: objective, constraints and NLopt's own work) and, when
    less than that is left before the deadline, stops the run before the next
    evaluation (``nlopt.ForcedStop`` with ``stopped`` set).
    """

    def __init__(self, deadline: float) -> None:
        self.deadline, self.stopped = deadline, False
        self._first = 0.0
        self._count = 0

    def check(self) -> None:
        """At an objective call: stop the run when the evaluation would not end in time."""
        if self.deadline == math.inf:
            return
        now = time.perf_counter()
        if self._count:
            mean = (now - self._first) / self._count
            if now + mean > self.deadline:
                import nlopt

                self.stopped = True
                raise nlopt.ForcedStop
        else:
            self._first = now
        self._count += 1


class _HardRows:
    """The hard rows of one NLopt run, evaluated together once per configuration.

    The objective, the equality and the inequality constraints of SLSQP are
    separate callbacks at the same ``x``; each row's term is evaluated once
    there (its values on the first callback, its Jacobian on the first that
    asks for gradients). The equality rows form one NLopt constraint and the
    inequality rows another, in the order of ``hard`` (upper bounds before
    lower bounds of each row), so SLSQP sees the same rows as one constraint
    per row and bound would give it.

    Args:
        hard: (row, lb, ub) with the bounds of each hard row for this run.
        ctol: constraint tolerance (m or rad); NLopt's tolerance of a row is half of it.
    """

    def __init__(self, hard: Sequence[tuple[Row, np.ndarray, np.ndarray]], ctol: float) -> None:
        self.terms = [row.term for row, _, _ in hard]
        self.eq: list[tuple[int, np.ndarray, np.ndarray]] = []  # (term, rows, bound)
        self.ineq: list[tuple[int, np.ndarray, np.ndarray, float]] = []  # (..., sign)
        eq_slope, in_slope = [], []
        self.eq_tol: list[float] = []
        self.in_tol: list[float] = []
        for k, (row, lb, ub) in enumerate(hard):
            eq = np.flatnonzero(lb == ub)
            if len(eq):
                self.eq.append((k, eq, lb[eq]))
                eq_slope.append(row.slope[eq])
                self.eq_tol += (0.5 * ctol * row.slope[eq]).tolist()
            for idx, b, s in (
                (np.flatnonzero((ub < np.inf) & (lb != ub)), ub, 1.0),
                (np.flatnonzero((lb > -np.inf) & (lb != ub)), lb, -1.0),
            ):
                if len(idx):
                    self.ineq.append((k, idx, b[idx], s))
                    in_slope.append(row.slope[idx])
                    self.in_tol += (0.5 * ctol * row.slope[idx]).tolist()
        self._slope = np.concatenate(eq_slope + in_slope) if eq_slope or in_slope else None
        ends = np.cumsum([len(e[1]) for e in self.eq] + [len(e[1]) for e in self.ineq]).tolist()
        self._groups = list(zip([0, *ends][: len(ends)], ends, strict=True))
        self._m_eq = len(self.eq_tol)
        self._key: bytes | None = None
        self._x = np.zeros(0)
        self.nan = False
        self.eq_values = np.zeros(0)
        self.in_values = np.zeros(0)
        self._jacobians: list[np.ndarray | None] = []
        self._violation: float | None = None

    def at(self, x: np.ndarray) -> None:
        """Evaluate every row at ``x`` unless it is the last configuration.

        Raises:
            nlopt.ForcedStop: ``x`` is not finite (SLSQP's degenerate QP gives NaN).
        """
        key = x.tobytes()
        if key == self._key:
            return
        if not np.isfinite(x).all():
            import nlopt

            self.nan = True
            raise nlopt.ForcedStop
        values = [term.value(x) for term in self.terms]
        if self.eq:
            self.eq_values = np.concatenate([values[k][idx] - b for k, idx, b in self.eq])
        if self.ineq:
            self.in_values = np.concatenate(
                [s * (values[k][idx] - b) for k, idx, b, s in self.ineq]
            )
        self._key, self._x = key, x.copy()
        self._jacobians = [None] * len(self.terms)
        self._violation = None

    def _jacobian(self, k: int) -> np.ndarray:
        J = self._jacobians[k]
        if J is None:
            J = self._jacobians[k] = self.terms[k].jacobian(self._x)
        return J

    def eq_jacobian(self) -> np.ndarray:
        """Gradients (m_eq, n) of the equality rows at the last configuration."""
        return np.concatenate([self._jacobian(k)[idx] for k, idx, _ in self.eq])

    def in_jacobian(self) -> np.ndarray:
        """Gradients (m_in, n) of the inequality rows (``<= 0`` form) at the last configuration."""
        return np.concatenate([s * self._jacobian(k)[idx] for k, idx, _, s in self.ineq])

    def violation(self) -> float:
        """Largest excess over a hard row's bound at the last configuration, in m or rad."""
        if self._violation is None:
            if self._slope is None:
                self._violation = 0.0
            else:
                m = self._m_eq
                scaled = np.concatenate([np.abs(self.eq_values[:m]), self.in_values])
                scaled = scaled / self._slope
                worst = 0.0
                for a, b in self._groups:  # per row and bound, as max() of floats would
                    worst = max(worst, float(scaled[a:b].max()))
                self._violation = worst
        return self._violation

    def violation_at(self, x: np.ndarray) -> float:
        """:meth:`violation` at ``x`` (inf where ``x`` is not finite)."""
        x = np.asarray(x, dtype=float)
        if not np.isfinite(x).all():
            return math.inf
        self.at(x)
        return self.violation()


def _penalty(rows: Sequence[tuple[Row, np.ndarray, np.ndarray]]) -> Callable:
    """Eq. (3.9): the squared excess of each row over its bounds, in m or rad."""

    def objective(q: np.ndarray) -> tuple[float, np.ndarray]:
        total, grad = 0.0, np.zeros(len(q))
        for row, lb, ub in rows:
            g = row.term.value(q)
            over = np.where(g > ub, g - ub, np.where(g < lb, g - lb, 0.0)) / row.slope
            if not np.any(over):
                continue
            total += float(over @ over)
            grad += 2.0 * (over / row.slope) @ row.term.jacobian(q)
        return total, grad

    return objective


def _goal_objective(goals: Sequence[Goal]) -> Callable:
    def objective(q: np.ndarray) -> tuple[float, np.ndarray]:
        total, grad = 0.0, np.zeros(len(q))
        for goal in goals:
            value, g = goal.objective.value_and_gradient(q)
            total += value
            grad = grad + g
        return total, grad

    return objective


class _GoalRow(Term):
    """A goal frozen at the value reached: ``f(q) <= f*`` (Algorithm 2's frozen minimisation)."""

    def __init__(self, goal: Goal, limit: float) -> None:
        self.goal, self.name, self.size = goal, goal.name, 1
        self.lower = np.array([-np.inf])
        self.upper = np.array([limit])

    def value(self, q: np.ndarray) -> np.ndarray:
        return np.array([self.goal.objective.value(q)])

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        return self.goal.objective.gradient(q)[None, :]


def _stationary(cp: ConfigurationProblem, q: np.ndarray, ctol: float) -> bool:
    """Whether ``q`` already solves the problem: every row holds and no goal can improve.

    True when every constraint holds at ``q`` and every goal's gradient vanishes
    there (e.g. the nearest configuration to ``q`` itself, a control tick whose
    task still holds): NLopt would return ``q`` after its first iterations.
    """
    if any(np.any(np.abs(g.objective.gradient(q)) > _STATIONARY_GRADIENT) for g in cp.goals):
        return False
    return all(violation(r, q) <= 0.5 * ctol for r in cp.rows)


def _attempt(
    cp: ConfigurationProblem,
    q_start: np.ndarray,
    settings: Any,
    ctol: float,
    clock: _Clock | None = None,
) -> tuple:
    """One start: direct solve, else Algorithm 2's levels; then the goals in priority order.

    Once the clock's deadline has passed no further run starts: the result is
    the best configuration reached so far (:func:`_score`), stopped.
    """
    clock = _Clock() if clock is None else clock
    rows = cp.rows
    bounds = {id(r): (r.term.lower.copy(), r.term.upper.copy()) for r in rows}
    stopped = False

    def hard_of(selected: Sequence[Row]) -> list[tuple[Row, np.ndarray, np.ndarray]]:
        return [(r, *bounds[id(r)]) for r in selected]

    q = q_start
    if _stationary(cp, q, ctol):
        return q, False
    goal_levels = sorted({g.priority for g in cp.goals})
    first_goals = [g for g in cp.goals if g.priority == goal_levels[0]] if goal_levels else []
    run = _optimise(cp, q, hard_of(rows), _goal_objective(first_goals), settings, ctol, clock)
    stopped |= run.stopped
    if any(violation(r, run.q) > ctol for r in rows):
        direct = run.q
        # Algorithm 2: each level's own rows as penalties under the frozen levels above
        for level in sorted({r.priority for r in rows}):
            if clock.late():
                return _best(cp, (q_start, direct, q), ctol), True
            mine = [r for r in rows if r.priority == level]
            if any(violation(r, q, *bounds[id(r)]) > ctol for r in mine):
                above = [r for r in rows if r.priority < level]
                run = _optimise(
                    cp, q, hard_of(above), _penalty(hard_of(mine)), settings, ctol, clock
                )
                stopped |= run.stopped
                q = run.q
            for r in mine:  # freeze what this level reached
                g = r.term.value(q)
                lb, ub = bounds[id(r)]
                bounds[id(r)] = (
                    np.minimum(lb, g - 0.5 * ctol * r.slope),
                    np.maximum(ub, g + 0.5 * ctol * r.slope),
                )
        if clock.late():
            return _best(cp, (q_start, direct, q), ctol), True
        run = _optimise(cp, q, hard_of(rows), _goal_objective(first_goals), settings, ctol, clock)
        stopped |= run.stopped
        if all(violation(r, run.q, *bounds[id(r)]) <= ctol for r in rows):
            q = run.q
    else:
        q = run.q
    # the remaining goals, each frozen at its optimum for the next (lexicographic)
    frozen: list[Row] = []
    for level in goal_levels[1:]:
        if clock.late():
            return q, True  # the later goals are not minimised
        done = [g for g in cp.goals if g.priority < level]
        for g in done:
            value = g.objective.value(q)
            limit = value + _GOAL_SLACK * max(1.0, abs(value))
            term = _GoalRow(g, limit)
            frozen.append(Row(g.name, "goal", g.index, g.type, g.priority, term, np.ones(1)))
        mine = [g for g in cp.goals if g.priority == level]
        hard = hard_of(rows) + [(r, r.term.lower, r.term.upper) for r in frozen]
        run = _optimise(cp, q, hard, _goal_objective(mine), settings, ctol, clock)
        stopped |= run.stopped
        if all(violation(r, run.q, *bounds[id(r)]) <= ctol for r in rows):
            q = run.q
        frozen = []
    return q, stopped


def _best(cp: ConfigurationProblem, candidates: Sequence[np.ndarray], ctol: float) -> np.ndarray:
    """The candidate with the least :func:`_score` (the first of equal ones)."""
    scores = [_score(cp, q, ctol) for q in candidates]
    return candidates[scores.index(min(scores))]


def solve(
    cp: ConfigurationProblem,
    *,
    solver: str = "quaternions",
    seed: int | None = None,
    initial: np.ndarray | None = None,
    details: bool = True,
    manifolds: Mapping[int, Any] | None = None,
    deadline: float | None = None,
) -> Solution:
    """Solve a configuration-space problem (thesis Section 3.5.2, Algorithm 2).

    ``initial`` is where the optimisation starts (default: the start
    configuration ``cp.start``); the goals and velocity limits still refer to
    ``cp.start`` (the hybrid solver passes its seed here). ``details=False``
    skips what a control loop does not read (the DoF rank, reported as 0, and
    the objects' nullspaces, None).
    ``manifolds`` (object id -> PoseManifold) are the tools' nullspaces when the
    caller built them already (the hybrid seed); others are built here.
    ``deadline`` (a ``time.perf_counter()`` value) bounds the whole solve: each
    NLopt run gets its max-time or the time left, whichever is shorter, and no
    run (retry, priority level, goal level, restart) starts after it; the
    result is then the best configuration reached, ``not_converged`` when it
    violates a highest-priority constraint.

    Returns:
        A :class:`Solution` with each robot's configuration, the objects' poses
        (tool-bound and grasped objects through forward kinematics), every
        geometric and environment constraint's residual, and the local DoF of
        the solution set (joints minus the rank of the active equality rows).
    """
    start_time = time.perf_counter()
    params = dict(cp.problem.params or {})
    settings = settings_from(params)
    if "max-time" not in params:  # the task did not set it
        settings = settings._replace(max_time=_DEFAULT_MAX_TIME)
    ctol = settings.constraint_tol
    if initial is None:
        initial = cp.scene.start if cp.start is None else cp.start
    q0 = np.clip(initial, cp.lower, cp.upper)
    clock = _Clock(deadline)
    q, stopped = _attempt(cp, q0, settings, ctol, clock)
    restarts = int(params.get("restarts", 0))
    if restarts:
        rng = np.random.default_rng(seed)
        best_score = _score(cp, q, ctol)
        for _ in range(restarts):
            if clock.late():
                break
            q_rand = rng.uniform(cp.lower, cp.upper)
            other, s2 = _attempt(cp, q_rand, settings, ctol, clock)
            score = _score(cp, other, ctol)
            if score < best_score:
                q, best_score, stopped = other, score, s2
    solution = _solution(cp, q, solver, stopped, ctol, details, manifolds, cut=clock.cut)
    return solution._replace(timing={"solve_ms": (time.perf_counter() - start_time) * 1e3})


def _score(cp: ConfigurationProblem, q: np.ndarray, ctol: float) -> tuple:
    """Levels' violations (highest first), then the goals: smaller is better."""
    levels = sorted({r.priority for r in cp.rows})
    out = []
    for level in levels:
        out.append(sum(max(violation(r, q) - ctol, 0.0) for r in cp.rows if r.priority == level))
    out.append(sum(g.objective.value(q) for g in cp.goals))
    return tuple(out)


def _solution(
    cp: ConfigurationProblem,
    q: np.ndarray,
    solver: str,
    stopped: bool,
    ctol: float,
    details: bool = True,
    manifolds: Mapping[int, Any] | None = None,
    violations: Sequence[float] | None = None,
    cut: bool = False,
    geometric: np.ndarray | None = None,
    poses: Mapping[int, np.ndarray] | None = None,
) -> Solution:
    """The :class:`Solution` at ``q`` (its reports, poses, nullspaces and DoF).

    ``violations`` are the rows' :func:`violation` at ``q`` when the caller
    computed them already (one per row of ``cp.rows``), reused for the
    environment reports; ``geometric`` (each geometric constraint's residual)
    and ``poses`` (every object's world pose) likewise.
    ``cut``: the solve's deadline shortened or skipped runs (said in the message).
    """
    scene, problem = cp.scene, cp.problem
    if geometric is None:
        geometric = cp.geometry.residuals(q) if cp.geometry is not None else np.zeros(0)
    if poses is None:
        poses = (
            cp.geometry.poses(q)
            if cp.geometry is not None
            else {
                **{o: s.T_world_object for o, s in problem.objects.items()},
                **scene.object_poses(q),
            }
        )
    reports, env_reports = [], []
    violated: list[tuple[Row, float]] = []
    for i, row in enumerate(cp.rows):
        if row.kind == "geometric":
            res = float(geometric[row.index])
        else:
            res = violation(row, q) if violations is None else violations[i]
        ok = res <= ctol
        if not ok:
            violated.append((row, res))
        message = None if ok else f"violated by {res:.3g} {row.unit}".rstrip()
        if row.kind == "geometric":
            reports.append(ConstraintReport(row.index, row.name, res, ok, False, message))
        else:
            env_reports.append(
                EnvironmentReport(row.index, row.name, row.type, _measure(row, q), res, ok, message)
            )
    for goal in cp.goals:
        if goal.index >= 0:
            inner = getattr(goal.objective, "inner", goal.objective)
            where = getattr(goal.objective, "where", slice(None))
            # manipulability goals report Yoshikawa's measure, not the minimised form
            value = inner.measure(q[where]) if hasattr(inner, "measure") else inner.value(q[where])
            env_reports.append(
                EnvironmentReport(goal.index, goal.name, goal.type, float(value), 0.0, True, None)
            )
    env_reports.sort(key=lambda r: r.index)
    top = min([r.priority for r in cp.rows], default=1)
    top_violated = [(r, v) for r, v in violated if r.priority == top]
    desc = ", ".join(
        f"'{r.name}' by {v:.3g} {r.unit}".rstrip()
        + (f" (priority {r.priority})" if r.priority != 1 else "")
        for r, v in violated
    )
    if not top_violated:
        status, message = "solved", None
        if violated:
            message = (
                "lower-priority constraints not satisfiable together with higher ones, "
                "violation minimised: " + desc
            )
    elif stopped or cut:
        status = "not_converged"
        why = "the solve's deadline" if cut else "max-time/max-evals"
        message = f"NLopt stopped at {why} with constraints violated: " + desc
    else:
        status = "infeasible"
        message = "no configuration satisfies constraints " + desc
    nullspaces: dict = {}
    if manifolds and details:
        from cstr.solver.exact import _nullspace

        nullspaces = {obj: _nullspace(m) for obj, m in manifolds.items()}
    elif details:
        nullspaces = task_nullspaces(cp.problem, cp.scene, poses)
    objects = tuple(
        ObjectSolution(o.id, o.name, o.fixed, poses[o.id], nullspaces.get(o.id))
        for o in problem.objects.values()
    )
    robots = tuple(
        RobotSolution(r.name, r.model_name, r.robot.joint_names, q[r.slice].copy(), r.start.copy())
        for r in scene.robots
    )
    dof = _dof(cp, q) if details else 0
    return Solution(
        status, solver, objects, tuple(reports), dof, message, {}, robots, tuple(env_reports)
    )


def task_nullspaces(problem: Problem, scene: Scene, poses: Mapping[int, np.ndarray]) -> dict:
    """Each robot-moved object's geometric nullspace at the solution (the exact manifold).

    This is the free motion the geometric constraints leave the tool (thesis
    Table 2.3) in Cartesian space, whatever the robot can reach of it; None for
    objects the exact solver cannot order or has no manifold for.
    """
    from cstr.solver.errors import NoSolution
    from cstr.solver.exact import _compiled_for, _nullspace, object_manifold, solve_order

    moved = set(scene.bound) | set(scene.attached)
    try:
        order = solve_order(problem)
    except NoSolution:
        return {}
    out = {}
    for obj, specs in order:
        if obj not in moved or not specs:
            continue
        try:
            placed = dict(poses)
            compiled = _compiled_for(obj, specs, placed)  # memoised on the other poses
            out[obj] = _nullspace(
                object_manifold(obj, specs, placed, poses[obj], compiled, report=False).manifold
            )
        except NoSolution:
            continue
    return out


def _measure(row: Row, q: np.ndarray) -> float:
    """The value a user reads for an environment row: least distance, least margin, ..."""
    if row.type in ("collision", "selfCollision"):
        return row.term.closest(q)[0]
    g = row.term.value(q)
    if row.type == "manipulability":
        return float(g[0])
    # speed kinds (squared displacements): the largest share of the limit used (1 = at it)
    ub = row.term.upper
    finite = np.isfinite(ub) & (ub > 0)
    if not finite.any():
        return 0.0
    return float(np.sqrt(np.max(np.maximum(g[finite], 0.0) / ub[finite])))


def _dof(cp: ConfigurationProblem, q: np.ndarray) -> int:
    """Joints minus the rank of the satisfied equality rows' Jacobian at ``q``."""
    J, geometric = [], []
    for row in cp.rows:
        term = row.term
        if type(term) is GeometricTerm:  # rows of the geometry's one Jacobian
            if len(term.equality_rows):
                geometric.append(term.equality_rows)
            continue
        eq = term.lower == term.upper
        if eq.any():
            J.append(term.jacobian(q)[eq])
    if geometric:
        assert cp.geometry is not None  # geometric rows come with it
        J.append(cp.geometry.rows(q)[1][np.concatenate(geometric)])
    if not J:
        return cp.scene.n
    return cp.scene.n - rank(np.concatenate(J))
