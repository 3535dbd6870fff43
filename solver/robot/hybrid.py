"""The hybrid solver: exact nullspace manifolds seed the configuration-space solver (Section 3.6).

Algorithm 3 (constraint processing) is the exact solver's separation and
combination of each moving object's geometric constraints into one pose
manifold (:func:`cstr.solver.exact.object_manifold`). Algorithm 4 (the seed):

1. project the object's current pose onto its manifold (the nearest pose
   that satisfies its geometric constraints, the exact solver's metric);
2. inverse kinematics of the robot flange for that pose
   (:mod:`cstr.solver.robot.ik`, seeded with the current configuration; the
   closed form of :mod:`cstr.solver.robot.analytic_ik` where the arm admits
   one, as Section 4.7.3 suggests, and no numerical fallback then: a pose
   the closed form cannot reach goes on to the samples);
3. if the pose is out of reach, draw poses on the manifold (its parametric
   form, ``PoseManifold.sample``) and try inverse kinematics for each, up to
   ``solver-params.samples`` draws; the first reachable one gives the seed.

The configuration-space solver (:mod:`cstr.solver.robot.configuration`)
then starts from that seed with every constraint: the geometric rows (the
independent row selection plays the role of Algorithm 3's composite
constraint), the environment constraints, the goals and the priorities. The
task's own goals keep their references; the default goal (eq. 3.8, the
nearest configuration) refers to the seed, which inverse kinematics found
from the start configuration, so a seed that meets every constraint is
returned as it is.

Objects are seeded in the exact solver's order (:func:`cstr.solver.exact.solve_order`).
Only objects a robot moves (tool-bound or grasped ones) are seeded; joints a
previous object's inverse kinematics set (a dual arm's torso) stay locked for
the next. Constraint graphs the exact solver cannot order (loops) and
constraint sets it has no manifold for are left to the iterative stage from
the start configuration, with the reason in the solution's message.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np

from cstr.solver.errors import NoSolution
from cstr.solver.exact import _compiled_for, _residuals, object_manifold, solve_order
from cstr.solver.robot.configuration import (
    ConfigurationProblem,
    _retarget,
    _solution,
    violation,
)
from cstr.solver.robot.configuration import solve as solve_configuration
from cstr.solver.solution import Solution

__all__ = ["SEED_SHARE", "Seed", "seed", "solve", "solve_exact_ik"]

SEED_SHARE = 0.5
"""Share of the time to a solve's deadline in which the seed may draw samples."""
_SAMPLE_EXTENT = 1.0  # m: direct samples of unbounded manifolds lie within this of the anchor
_ON_MANIFOLD = 1e-9  # a current pose this close to its projection is on the manifold already
_EYE4 = np.eye(4)
_EYE4.setflags(write=False)


class Seed(NamedTuple):
    """Outcome of Algorithm 4.

    Attributes:
        q: (n,) the seed configuration (the start where no object could be seeded).
        reached: object ids whose manifold pose the robot reaches at ``q``.
        unreached: object id -> why it has no seed (out of reach after the samples,
            no manifold).
        samples: direct samples drawn in all.
        ik_calls: inverse-kinematics solves run.
        manifolds: object id -> its nullspace :class:`~cstr.solver.manifolds.pose.PoseManifold`.
        specs: object id -> the constraints that place it, for each reached object.
    """

    q: np.ndarray
    reached: tuple[int, ...]
    unreached: Mapping[int, str]
    samples: int
    ik_calls: int
    manifolds: Mapping[int, Any] = {}  # object id -> its PoseManifold (reported as nullspace)
    specs: Mapping[int, Any] = {}  # object id -> its constraint specs (reached objects)


def _driver(cp: ConfigurationProblem, obj: int) -> tuple[Any, np.ndarray] | None:
    """The mount that moves object ``obj`` and ``T_tool_object``; None for a static object."""
    scene = cp.scene
    if obj in scene.bound:
        return scene.bound[obj], _EYE4
    if obj in scene.attached:
        holder, T_rel = scene.attached[obj]
        return scene.bound[holder], T_rel
    return None


_SOLVERS: dict[tuple, Any] = {}  # IK solvers by (model, frame, bounds); kept small
_SOLVERS_SIZE = 16
_MOVES: dict[tuple[int, int], np.ndarray] = {}  # (id(model), frame) -> joints that move the frame


class _LazyRng:
    """A random generator made on first use.

    ``default_rng`` costs about 40 us to seed, and a seed found by closed-form
    IK without samples draws nothing.
    """

    def __init__(self, rng: np.random.Generator | int | None) -> None:
        self._rng = rng if isinstance(rng, np.random.Generator) else None
        self._seed = None if self._rng is not None else rng

    def __call__(self) -> np.random.Generator:
        if self._rng is None:
            self._rng = np.random.default_rng(self._seed)
        return self._rng


_NO_LOCKS: dict[int, np.ndarray] = {}  # n -> read-only all-False mask
_SCENE_MOVES: dict[tuple, tuple[Any, np.ndarray]] = {}  # see _scene_moves


def _no_locks(n: int) -> np.ndarray:
    """(n,) read-only mask with no joint locked."""
    mask = _NO_LOCKS.get(n)
    if mask is None:
        mask = _NO_LOCKS[n] = np.zeros(n, dtype=bool)
        mask.setflags(write=False)
    return mask


def _scene_moves(scene: Any, mount: Any) -> np.ndarray:
    """(n,) read-only mask of the scene joints that move a mount's flange (memoised).

    Kept by the robot model (held by the entry, so its id is not reused), the
    frame, the robot's place in the scene vector and the scene's size.
    """
    entry = scene.robots[mount.robot]
    model = entry.robot.model
    key = (id(model), mount.frame_id, entry.slice.start, scene.n)
    hit = _SCENE_MOVES.get(key)
    if hit is not None and hit[0] is model:
        return hit[1]
    mask = np.zeros(scene.n, dtype=bool)
    mask[entry.slice] = _moving_joints(entry.robot, mount.frame_id)
    mask.setflags(write=False)
    if len(_SCENE_MOVES) >= _SOLVERS_SIZE:
        _SCENE_MOVES.pop(next(iter(_SCENE_MOVES)))
    _SCENE_MOVES[key] = (model, mask)
    return mask


def _moving_joints(robot: Any, frame_id: int) -> np.ndarray:
    """(n_robot,) mask of the joints between the root and a frame (they move it)."""
    key = (id(robot.model), frame_id)
    mask = _MOVES.get(key)
    if mask is None:
        model = robot.model
        mask = np.zeros(model.nv, dtype=bool)
        j = model.frames[frame_id].parentJoint
        while j > 0:
            joint = model.joints[j]
            mask[joint.idx_v : joint.idx_v + joint.nv] = True
            j = model.parents[j]
        mask.setflags(write=False)
        _MOVES[key] = mask
    return mask


class _IK:
    """Inverse kinematics of each mount's flange, one solver per (model, frame, bounds)."""

    def __init__(self, cp: ConfigurationProblem, budget: float, rng: _LazyRng) -> None:
        self.cp, self.budget, self.rng = cp, budget, rng
        self._solvers = _SOLVERS
        self.calls = 0

    def __call__(
        self, mount: Any, T_flange: np.ndarray, q: np.ndarray, locked: np.ndarray
    ) -> tuple[np.ndarray, bool]:
        entry = self.cp.scene.robots[mount.robot]
        where = entry.slice
        lo, hi = self.cp.lower[where], self.cp.upper[where]
        q_r = q[where]
        lock = locked[where]
        if lock.any():
            lo, hi = lo.copy(), hi.copy()
            lo[lock] = hi[lock] = q_r[lock]
        key = (id(entry.robot.model), mount.frame_id, lo.tobytes(), hi.tobytes())
        solver = self._solvers.get(key)
        if solver is None or solver.model is not entry.robot.model:
            from cstr.solver.robot.ik import IKSolver

            solver = IKSolver(entry.robot.model, mount.frame_id, lo, hi)  # copies them
            if len(self._solvers) >= _SOLVERS_SIZE:
                self._solvers.pop(next(iter(self._solvers)))
            self._solvers[key] = solver
        self.calls += 1
        out = q.copy()
        analytic = solver.analytic
        if analytic is not None:
            # IKSolver.closed_form without its input checks: the pose is a manifold member
            # (a rotation) times the fixed flange offset. A closed form that finds no
            # solution ends the solve: the caller draws another pose.
            found = analytic.nearest(
                T_flange, np.minimum(np.maximum(q_r, solver.lower), solver.upper)
            )
            if found is not None:
                out[where] = found
            return out, found is not None
        result = solver.solve(
            T_flange, np.clip(q_r, lo, hi), budget=self.budget, rng=self.rng(), fallback=False
        )
        if result.success:
            out[where] = result.q
        return out, bool(result.success)


_INVERSES: dict[bytes, np.ndarray] = {}  # T_flange_object bytes -> its inverse; kept small


def _flange_from_object(T_flange_obj: np.ndarray) -> np.ndarray:
    """``inv(T_flange_object)`` (4, 4), memoised: a mount's tool offset does not change."""
    key = T_flange_obj.tobytes()
    inverse = _INVERSES.get(key)
    if inverse is None:
        if len(_INVERSES) >= _SOLVERS_SIZE:
            _INVERSES.pop(next(iter(_INVERSES)))
        inverse = np.linalg.inv(T_flange_obj)
        inverse.setflags(write=False)
        _INVERSES[key] = inverse
    return inverse


class _Pass(NamedTuple):
    """One pass of Algorithm 4 over the objects (see :func:`seed`)."""

    q: np.ndarray
    reached: list[int]
    unreached: dict[int, str]
    drawn: int
    manifolds: dict[int, Any]
    placed: dict[int, Any]
    blockers: frozenset[int]  # reached objects whose locked joints an unreached one needs
    contested: np.ndarray  # (n,) mask of those joints


def seed(
    cp: ConfigurationProblem,
    q_start: np.ndarray,
    *,
    samples: int = 100,
    budget: float = 0.005,
    rng: np.random.Generator | int | None = None,
    deadline: float | None = None,
) -> Seed:
    """Algorithm 4: a configuration whose robot-moved objects lie on their manifolds.

    Objects are placed in the exact solver's order; the joints that move an
    object stay locked for the next ones (a dual arm's torso). When a later
    object is out of reach only because of joints an earlier one locked, the
    pass is repeated (up to :data:`_RETRIES` times) with those earlier objects
    at a pose drawn on their manifolds instead of their projection, their
    inverse kinematics started with the contested joints drawn within their
    limits (another torso angle, say). Each pass gives an object that needs
    such joints ``samples // (_RETRIES + 1)`` draws, so the draws per object
    stay within ``samples``. The pass that reaches the most objects is returned.

    Args:
        cp: the configuration-space problem (its geometric constraints and scene).
        q_start: (n,) the current configuration.
        samples: direct samples per object when the projection is out of reach.
        budget: time budget (s) of each inverse-kinematics solve.
        rng: random generator of the samples and of the IK restarts, or its seed
            (made when first needed; None: fresh entropy).
        deadline: a ``time.perf_counter()`` value after which no further sample is
            drawn (None: only ``samples`` bounds them).
    """
    rng = _LazyRng(rng)
    q = np.asarray(q_start, dtype=float).copy()
    if not cp.problem.constraints:
        return Seed(q, (), {}, 0, 0)
    try:
        order = solve_order(cp.problem)
    except NoSolution as err:
        return Seed(q, (), {-1: str(err)}, 0, 0)
    ik = _IK(cp, budget, rng)
    best = _seed_pass(cp, order, q, ik, rng, samples, deadline, frozenset(), None)
    drawn = best.drawn
    for _ in range(_RETRIES):
        if not best.unreached or not best.blockers:
            break
        if deadline is not None and time.perf_counter() >= deadline:
            break
        again = _seed_pass(
            cp, order, q, ik, rng, samples, deadline, best.blockers, best.contested
        )
        drawn += again.drawn
        if len(again.reached) > len(best.reached):
            best = again
    return Seed(
        best.q,
        tuple(best.reached),
        best.unreached,
        drawn,
        ik.calls,
        best.manifolds,
        best.placed,
    )


_RETRIES = 5  # passes after the first when locked joints keep an object out of reach


def _seed_pass(
    cp: ConfigurationProblem,
    order: list,
    q_start: np.ndarray,
    ik: _IK,
    rng: _LazyRng,
    samples: int,
    deadline: float | None,
    draw: frozenset[int],
    contested: np.ndarray | None,
) -> _Pass:
    """Place every robot-moved object once.

    Objects in ``draw`` start from a manifold sample, with the ``contested``
    joints of the IK's start configuration drawn uniformly within the limits.
    """
    problem, scene = cp.problem, cp.scene
    q = q_start.copy()
    unreached: dict[int, str] = {}
    reached: list[int] = []
    manifolds: dict[int, Any] = {}
    placed: dict[int, Any] = {}
    locked = _no_locks(scene.n)  # joints set by the objects placed so far
    owner: np.ndarray | None = None  # the object whose placement locked each joint
    blockers: set[int] = set()
    needed = _no_locks(scene.n)
    drawn = 0
    shared_budget = max(1, samples // (_RETRIES + 1))
    for obj, specs in order:
        if not specs:
            continue
        driver = _driver(cp, obj)
        if driver is None:
            continue  # a static object: its constraints are checked, not solved
        mount, T_tool_obj = driver
        poses = {o: s.T_world_object for o, s in problem.objects.items()}
        poses.update(scene.object_poses(q))
        try:
            compiled = _compiled_for(obj, specs, poses)  # memoised on the static poses
            om = object_manifold(obj, specs, poses, poses[obj], compiled, report=False)
            manifolds[obj] = om.manifold
        except NoSolution as err:
            unreached[obj] = str(err)
            continue
        moves = _scene_moves(scene, mount)
        held = None if owner is None else locked & moves  # set earlier, needed here too
        shared = held is not None and bool(held.any())
        budget = shared_budget if shared else samples
        T_obj_flange = _flange_from_object(mount.T_flange_tool @ T_tool_obj)
        tries = 0
        q_ik = q
        if obj in draw:  # drawn on its manifold, from another choice of the shared joints
            q_new, ok = q, False
            if contested is not None:
                q_ik = q.copy()
                q_ik[contested] = rng().uniform(cp.lower[contested], cp.upper[contested])
        elif np.abs(om.T_solved - poses[obj]).max() <= _ON_MANIFOLD:
            q_new, ok = q, True  # already on the manifold (a warm start): nothing to seed
        else:
            q_new, ok = ik(mount, om.T_solved @ T_obj_flange, q, locked)
        while not ok and tries < budget:
            if deadline is not None and time.perf_counter() >= deadline:
                break
            T = om.manifold.sample(1, rng(), _SAMPLE_EXTENT)[0]
            q_new, ok = ik(mount, T @ T_obj_flange, q_ik, locked)
            tries += 1
        drawn += tries
        if not ok:
            unreached[obj] = (
                f"no pose on its nullspace manifold ({om.manifold.dof} DoF) within the robot's "
                f"reach after the projection and {tries} samples"
            )
            if shared:
                assert owner is not None and held is not None  # shared implies both
                blockers.update(int(o) for o in np.unique(owner[held]))
                needed = needed | held
            continue
        q = q_new
        reached.append(obj)
        placed[obj] = specs
        if owner is None:
            owner = np.where(moves, obj, -1)
        else:
            owner[moves & ~locked] = obj
        locked = locked | moves
    return _Pass(q, reached, unreached, drawn, manifolds, placed, frozenset(blockers), needed)


def _seed_from_params(
    cp: ConfigurationProblem,
    q_start: np.ndarray,
    params: Mapping[str, Any],
    seed_value: Any,
    deadline: float | None = None,
) -> Seed:
    """:func:`seed` with ``solver-params.samples`` and ``ik-budget`` (defaults 100, 5 ms)."""
    return seed(
        cp,
        q_start,
        samples=int(params.get("samples", 100)),
        budget=float(params.get("ik-budget", 0.005)),
        rng=seed_value,
        deadline=deadline,
    )


def _seed_residuals(
    cp: ConfigurationProblem, s: Seed
) -> tuple[np.ndarray, dict[int, np.ndarray]] | None:
    """Every geometric constraint's residual at the seed, and the objects' poses there.

    Each constraint that places a reached object is evaluated on the parts the
    exact solver separated for that object (:func:`cstr.solver.exact._residuals`)
    at the object's pose by forward kinematics at ``s.q``: the same quantities as
    the configuration-space rows' residuals (``GeometricRows.residuals``, equal
    to round-off), without evaluating the rows. None when some constraint places
    no reached object (a static object's, or an unreached one's).
    """
    problem = cp.problem
    if not s.specs:
        return None
    poses = {o: spec.T_world_object for o, spec in problem.objects.items()}
    poses.update(cp.scene.object_poses(s.q))
    values: list[float | None] = [None] * len(problem.constraints)
    for obj, specs in s.specs.items():
        k = _compiled_for(obj, specs, poses)  # the seed's (memoised) unless a reference moved
        for i, v in _residuals(
            poses[obj], k.rot_parts, k.rot_owner, k.terms, k.term_owner, k.term_points
        ).items():
            values[i] = v
    if any(v is None for v in values):
        return None
    return np.array(values), poses


def _seed_checks(
    cp: ConfigurationProblem, s: Seed
) -> tuple[list[float], np.ndarray | None, dict[int, np.ndarray] | None]:
    """Each row's check at the seed, with the geometric residuals and poses when known.

    A geometric row's check is its constraint's residual from the exact solver's
    parts (:func:`_seed_residuals`, as the report gives it) where every constraint
    places a seeded object; any other row's is its :func:`violation`.
    """
    exact = _seed_residuals(cp, s)
    geometric, poses = exact if exact is not None else (None, None)
    checks = [
        float(geometric[r.index])
        if geometric is not None and r.kind == "geometric"
        else violation(r, s.q)
        for r in cp.rows
    ]
    return checks, geometric, poses


def _at_seed(
    cp: ConfigurationProblem, s: Seed, ctol: float, details: bool, seen: tuple
) -> Solution:
    """The solution at the seed from its :func:`_seed_checks`."""
    checks, geometric, poses = seen
    return _solution(
        cp,
        s.q,
        "hybrid",
        False,
        ctol,
        details,
        s.manifolds,
        violations=checks,
        geometric=geometric,
        poses=poses,
    )


def _seed_if_it_holds(
    cp: ConfigurationProblem, s: Seed, ctol: float, details: bool
) -> Solution | None:
    """The solution at the seed when it meets every highest-priority row, else None."""
    seen = _seed_checks(cp, s)
    top = min((r.priority for r in cp.rows), default=1)
    if any(v > ctol for r, v in zip(cp.rows, seen[0], strict=True) if r.priority == top):
        return None
    solution = _at_seed(cp, s, ctol, details, seen)
    note = "the iterative stage did not keep the seed's constraints: the seed is returned"
    if cp.goals:
        note += " (its goals not optimised)"
    message = f"{solution.message}; {note}" if solution.message else note
    return solution._replace(message=message)


def _unreached(cp: ConfigurationProblem, s: Seed) -> str:
    """Why objects have no seed, by object label."""
    labels = {o: cp.problem.objects[o].label for o in s.unreached if o in cp.problem.objects}
    return "; ".join(f"{labels.get(o, 'seed')}: {text}" for o, text in s.unreached.items())


def solve(
    cp: ConfigurationProblem,
    *,
    seed_value: int | None = None,
    details: bool = True,
    deadline: float | None = None,
) -> Solution:
    """Hybrid solve (Algorithms 3 and 4, then the configuration-space solver).

    ``details=False`` leaves out of the result what a control loop or a
    benchmark of the solver's runtime does not read: the DoF rank (reported
    as 0) and the objects' nullspaces (see :func:`configuration.solve`).
    ``deadline`` (a ``time.perf_counter()`` value) bounds the whole solve: the
    seed draws no sample after half the time to it (:data:`SEED_SHARE`), and
    the iterative stage keeps to it as in :func:`configuration.solve`.

    Returns:
        The configuration-space solution started from the seed, with solver
        ``hybrid``; timing holds ``seed_ms`` and ``solve_ms`` (both stages).
        When no seed could be found for some object, the iterative stage still
        runs from the start and the reason is added to the message if the
        result is not solved.
    """
    start_time = time.perf_counter()
    params = dict(cp.problem.params or {})
    q_start = cp.scene.start if cp.start is None else cp.start
    sampling = None if deadline is None else start_time + SEED_SHARE * (deadline - start_time)
    s = _seed_from_params(cp, q_start, params, seed_value, sampling)
    seed_ms = (time.perf_counter() - start_time) * 1e3
    default = [g for g in cp.goals if g.index < 0 and g.follows_start]
    ctol = float(params.get("constraint-tol", 1e-6))
    only_default = len(default) == len(cp.goals)
    seen = _seed_checks(cp, s) if only_default else None
    if seen is not None and all(v <= ctol for v in seen[0]):
        # the seed meets everything and is the default goal's optimum: nothing to iterate
        solution = _at_seed(cp, s, ctol, details, seen)
    else:
        # the default goal (eq. 3.8) is the nearest configuration to the seed, which IK
        # found from the start: the iterative stage then only enforces what the seed misses
        for goal in default:
            _retarget(goal.objective, s.q)
        try:
            solution = solve_configuration(
                cp,
                solver="hybrid",
                seed=seed_value,
                initial=s.q,
                details=details,
                manifolds=s.manifolds,
                deadline=deadline,
            )
        finally:
            for goal in default:
                _retarget(goal.objective, q_start)
        if solution.status != "solved" and not s.unreached:
            # the iterative stage lost a highest-priority constraint the seed may meet: the
            # seed is then the better answer, its goals not optimised
            kept = _seed_if_it_holds(cp, s, ctol, details)
            if kept is not None:
                solution = kept
    message = solution.message
    if s.unreached and solution.status != "solved":
        why = _unreached(cp, s)
        message = f"{message} (hybrid seed: {why})" if message else f"hybrid seed: {why}"
    total = (time.perf_counter() - start_time) * 1e3
    return solution._replace(message=message, timing={"seed_ms": seed_ms, "solve_ms": total})


def solve_exact_ik(cp: ConfigurationProblem, *, seed_value: int | None = None) -> Solution:
    """The exact solver with robots: Algorithm 4's seed alone (exact pose + inverse kinematics).

    Each robot-moved object goes to the projection of its current pose onto
    its nullspace manifold (or a reachable sample of it), reached by
    inverse kinematics; no iterative stage follows, so environment
    constraints and goals are only checked at that configuration, not
    optimised (``hybrid`` optimises them). This is the "exact + IK" column
    of thesis Table 4.8.
    """
    start_time = time.perf_counter()
    params = dict(cp.problem.params or {})
    q_start = cp.scene.start if cp.start is None else cp.start
    s = _seed_from_params(cp, q_start, params, seed_value)
    ctol = float(params.get("constraint-tol", 1e-6))
    solution = _solution(cp, s.q, "exact", False, ctol, manifolds=s.manifolds)
    message = solution.message
    if any(not e.satisfied for e in solution.environment):
        hint = "the exact solver only checks environment constraints; 'hybrid' optimises them"
        message = f"{message} ({hint})" if message else hint
    if s.unreached:
        why = _unreached(cp, s)
        message = f"{message} ({why})" if message else why
        if solution.status == "solved":
            solution = solution._replace(status="infeasible")
    total = (time.perf_counter() - start_time) * 1e3
    return solution._replace(message=message, timing={"solve_ms": total})
