"""The rows of the configuration-space problem: constraints and goals as functions of ``q``.

Every constraint the configuration-space solver (:mod:`cstr.solver.robot.configuration`)
hands to NLopt is a :class:`Row`: a :class:`~cstr.solver.robot.terms.Term` on the
scene's joint vector ``q`` (the robots' joints concatenated), with its slope
against the violation in metres or radians. This module adapts the sources of
rows to that shape:

- the geometric constraints between object features (:class:`GeometricRows`):
  the operational-space model's rows (:class:`cstr.solver.iterative.model.Model`)
  at the object poses ``q`` gives, chained with the robots' Jacobians
  (thesis eqs. 3.6-3.7 with analytic Jacobians);
- collision distances ``d >= d_min`` (eq. 2.3, :class:`CollisionTerm`);
- terms and objectives on one robot's joints (:class:`OnRobot`,
  :class:`ObjectiveOnRobot`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from cstr.solver.geometry.rotations import matrix_to_rotvec
from cstr.solver.iterative.model import Model, _world_side
from cstr.solver.iterative.parametrisation import PARAMETRISATIONS
from cstr.solver.problem import Problem
from cstr.solver.robot.kinematics import Kinematics
from cstr.solver.robot.objectives import SmallestCartesianMotion
from cstr.solver.robot.scene import Scene
from cstr.solver.robot.terms import Objective, Term
from cstr.solver.robot.velocity import rotation_error

__all__ = [
    "Row",
    "Goal",
    "OnRobot",
    "ObjectiveOnRobot",
    "GeometricRows",
    "GeometricTerm",
    "CollisionTerm",
    "independent",
    "violation",
]

_COLLISION_MARGIN = 0.1  # m beyond d_min within which pair distances are computed exactly
_KEEP = 32  # configurations whose rows a term keeps (see _remember)
_COLLISION_CUTOFF_PAIRS = 40  # from this many pairs on, far pairs have no witness points


class Row(NamedTuple):
    """One constraint as the solver sees it: rows of ``g`` on the scene's joint vector.

    Attributes:
        name: constraint name.
        kind: ``geometric`` or ``environment``.
        index: position in the task's ``constraints`` or ``environment`` list.
        type: constraint type (``coincident``, ``collision``, ...).
        priority: 1 is the highest.
        term: the rows ``lower <= g(q) <= upper``.
        slope: (size,) row units per metre or radian of violation (for tolerances).
        unit: ``m``, ``rad`` or the term's own unit, for messages.
    """

    name: str
    kind: str
    index: int
    type: str
    priority: int
    term: Term
    slope: np.ndarray
    unit: str = "m"


class Goal(NamedTuple):
    """An objective to minimise, with its priority and where it came from (-1: default)."""

    name: str
    index: int
    type: str
    priority: int
    objective: Objective
    follows_start: bool = False  # its reference is the period's start (see advanced())


class OnRobot(Term):
    """A term on one robot's joints, seen on the scene's joint vector."""

    def __init__(self, term: Term, where: slice, n: int) -> None:
        self.inner, self.where, self.n = term, where, n
        self.name, self.size = term.name, term.size
        self.lower, self.upper = term.lower, term.upper

    def value(self, q: np.ndarray) -> np.ndarray:
        """The inner term's rows at this robot's part of ``q``."""
        return self.inner.value(q[self.where])

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """The inner Jacobian in this robot's columns, zero elsewhere: (size, n)."""
        J = np.zeros((self.size, self.n))
        J[:, self.where] = self.inner.jacobian(q[self.where])
        return J


class ObjectiveOnRobot(Objective):
    """An objective on one robot's joints, seen on the scene's joint vector.

    Args:
        objective: the objective on the robot's own joint vector.
        where: the robot's joints in the scene's joint vector.
        n: length of the scene's joint vector.
    """

    def __init__(self, objective: Objective, where: slice, n: int) -> None:
        self.inner, self.where, self.n = objective, where, n
        self.name = objective.name

    def value(self, q: np.ndarray) -> float:
        """The objective at scene configuration ``q`` (n,)."""
        return float(self.inner.value(q[self.where]))

    def gradient(self, q: np.ndarray) -> np.ndarray:
        """Its gradient (n,) on the scene's joint vector (zero off the robot's joints)."""
        g = np.zeros(self.n)
        g[self.where] = self.inner.gradient(q[self.where])
        return g

    def value_and_gradient(self, q: np.ndarray) -> tuple[float, np.ndarray]:
        """:meth:`value` and :meth:`gradient` at once (a Cartesian motion's pose error once)."""
        inner, qr = self.inner, q[self.where]
        g = np.zeros(self.n)
        if type(inner) is SmallestCartesianMotion:
            value, g[self.where] = _cartesian_motion(inner, qr)
            return value, g
        value, g[self.where] = inner.value_and_gradient(qr)
        return float(value), g


def _cartesian_motion(goal: SmallestCartesianMotion, q: np.ndarray) -> tuple[float, np.ndarray]:
    """``goal.value(q)`` and ``goal.gradient(q)`` with one pose error (the same figures)."""
    rotation, position = goal.kinematics.placement(q, goal.frame)
    jac = goal.kinematics.jacobian(q, goal.frame)
    d = position - goal.position_ref
    cost = 0.5 * float(d @ d)
    grad = d @ jac[:3]
    if goal.rotation_weight:
        r = rotation_error(goal.rotation_ref, rotation)
        cost += 0.5 * goal.rotation_weight * float(r @ r)
        grad = grad + goal.rotation_weight * (rotation @ r) @ jac[3:]
    return cost, grad


class GeometricRows:
    """The geometric constraints' rows as functions of ``q`` (cached per configuration).

    The operational-space model's variables for object ``k`` are the motion of
    its origin and a rotation vector, both from its start pose; at any ``q``
    they are computed from the poses the scene gives, so the model's rows and
    twist Jacobian apply unchanged.
    """

    def __init__(self, problem: Problem, scene: Scene, kinematics: Sequence[Kinematics]) -> None:
        self.problem, self.scene, self.kin = problem, scene, kinematics
        self.model = Model(problem, PARAMETRISATIONS["axis-angles"])
        self.param = self.model.param
        K = len(self.model.moving)
        self.R0 = self.model.R0[:K].copy()
        self.t0 = np.stack([problem.objects[o].T_world_object[:3, 3] for o in self.model.moving])
        self._key: bytes | None = None  # the configuration of the rows' values
        self._jkey: bytes | None = None  # the configuration of their Jacobian
        self._q = np.zeros(scene.n)
        self._G = np.zeros(self.model.n_rows)
        self._G_list: list[float] = [0.0] * self.model.n_rows
        self._J = np.zeros((self.model.n_rows, scene.n))
        self._poses: list[np.ndarray] = []
        self._out: list[tuple] = []  # per plan entry: (its sides, the kernel's rows)
        self._residuals: np.ndarray | None = None
        self._cache: dict[bytes, tuple] = {}  # earlier configurations' rows (_remember)
        self._plan: tuple = ()
        self._T_rel = {}  # object -> (holder, T_tool_object or None)
        for obj in self.model.moving:
            holder, T_rel = obj, None
            if obj in scene.attached:
                holder, T_rel = scene.attached[obj]
            self._T_rel[obj] = (holder, T_rel)

    def _pose(self, obj: int, q: np.ndarray) -> np.ndarray:
        """World pose (4, 4) of object ``obj`` at ``q``."""
        holder, T_rel = self._T_rel[obj]
        mount = self.scene.bound.get(holder)
        if mount is None:
            return self.problem.objects[obj].T_world_object
        entry = self.scene.robots[mount.robot]
        T = self.kin[mount.robot].pose(q[entry.slice], mount.frame_id) @ mount.T_flange_tool
        return T if T_rel is None else T @ T_rel

    def _object_jacobian(self, k: int, obj: int, q: np.ndarray) -> np.ndarray | None:
        """Twist Jacobian (6, n) of object ``obj`` (pose ``self._poses[k]``), None if static."""
        scene = self.scene
        holder, _ = self._T_rel[obj]
        mount = scene.bound.get(holder)
        if mount is None:
            return None
        entry = scene.robots[mount.robot]
        kin = self.kin[mount.robot]
        qr = q[entry.slice]
        p_flange = kin.placement(qr, mount.frame_id)[1]
        J6 = kin.jacobian(qr, mount.frame_id)
        lx, ly, lz = (self._poses[k][:3, 3] - p_flange).tolist()
        wx, wy, wz = J6[3], J6[4], J6[5]
        J = np.zeros((6, scene.n))
        cols = J[:, entry.slice]
        cols[:] = J6
        # v_o = v_f + w x (o - p_f)
        cols[0] += wy * lz - wz * ly
        cols[1] += wz * lx - wx * lz
        cols[2] += wx * ly - wy * lx
        return J

    def update(self, q: np.ndarray) -> None:
        """Evaluate every row at ``q`` (once per distinct ``q``; the Jacobian on demand).

        The rows come from the model's per-block kernels in plain floats (its
        scalar plan: each block's ``g`` with the gradients against the
        constrained side's translation ``JU`` and both sides' directions
        ``JD``); the kernels' outputs are kept for :meth:`_jacobian` and
        :meth:`residuals`.
        """
        key = q.tobytes()
        if key == self._key:
            return
        model = self.model
        if self._key is not None:  # keep the last configuration's rows for a return to it
            _remember(self._cache, self._key, self._state())
        hit = self._cache.get(key)
        # the rows of the model's plan at its entries then (a rotation goal may re-plan)
        plan = tuple(model._plan)
        if hit is not None and all(a is b for a, b in zip(hit[-1], plan, strict=True)):
            G, G_list, out, poses, q_hit, residuals, J, has_jacobian, _ = hit
            self._G, self._G_list, self._out, self._poses = G, G_list, out, poses
            self._q, self._residuals, self._J, self._key = q_hit, residuals, J, key
            self._jkey = key if has_jacobian else None
            self._plan = plan
            return
        K = len(model.moving)
        states = []
        poses = []
        for k, obj in enumerate(model.moving):
            T = self._pose(obj, q)
            Rd = T[:3, :3] @ self.R0[k].T
            a, b, c = Rd.tolist()
            states.append(((a, b, c), tuple(T[:3, 3].tolist()), None))
            poses.append(T)
        G = [0.0] * model.n_rows
        out = []
        for kernel, r0, fside, cside in model._plan:
            fs = fside[1] if fside[0] >= K else _world_side(fside, states[fside[0]])
            cs = cside[1] if cside[0] >= K else _world_side(cside, states[cside[0]])
            rows = kernel(fs, cs)  # a new list of the block's rows
            for r, row in enumerate(rows, start=r0):
                G[r] = row[0]
            out.append((fs, cs, rows))
        self._G, self._G_list, self._out = np.array(G), G, out
        self._poses, self._key, self._jkey = poses, key, None
        self._q = q.copy()
        self._residuals = None
        self._plan = plan

    def _state(self) -> tuple:
        """What :meth:`update` computed at the current configuration (and the lazy parts)."""
        return (
            self._G,
            self._G_list,
            self._out,
            self._poses,
            self._q,
            self._residuals,
            self._J,
            self._jkey == self._key,
            self._plan,
        )

    def _jacobian(self) -> np.ndarray:
        """``dg/dq`` (M, n) at the configuration of the last :meth:`update`.

        A side's twist gradient is ``[s JU, L x s JU + JD]`` with ``s = +1`` for
        the constrained and ``-1`` for the fixed side and ``L`` its point's lever
        from the object's origin; the twists are chained with the objects'
        Jacobians ``[J_v(o); J_w]`` (6, n).
        """
        if self._jkey == self._key:
            return self._J
        model, q = self.model, self._q
        K = len(model.moving)
        M = model.n_rows
        J_obj = np.zeros((6 * K, self.scene.n))
        for k, obj in enumerate(model.moving):
            J = self._object_jacobian(k, obj, q)
            if J is not None:
                J_obj[6 * k : 6 * k + 6] = J
        Jt = [[0.0] * (6 * K) for _ in range(M)]
        for (_, r0, fside, cside), (fs, cs, rows) in zip(model._plan, self._out, strict=True):
            for r, (_, JU, JDf, JDc) in enumerate(rows, start=r0):
                row = Jt[r]
                if cside[0] < K:
                    _add_twist(row, 6 * cside[0], JU, cs.L, JDc, 1.0)
                if fside[0] < K:
                    _add_twist(row, 6 * fside[0], JU, fs.L, JDf, -1.0)
        self._J = np.array(Jt) @ J_obj if M else np.zeros((0, self.scene.n))
        self._jkey = self._key
        return self._J

    def _x(self) -> np.ndarray:
        """The model's variables for the poses of the last :meth:`update`."""
        model = self.model
        bs = model.block_size
        x = np.empty(len(model.moving) * bs)
        for k, T in enumerate(self._poses):
            x[k * bs : k * bs + 3] = T[:3, 3] - self.t0[k]
            x[k * bs + 3 : (k + 1) * bs] = self.param.from_rotvec(
                matrix_to_rotvec(T[:3, :3] @ self.R0[k].T)
            )
        return x

    def rows(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """All rows ``g`` (M,) and ``dg/dq`` (M, n) at ``q``."""
        self.update(q)
        return self._G, self._jacobian()

    def values(self, q: np.ndarray) -> np.ndarray:
        """All rows ``g`` (M,) at ``q`` (no Jacobian)."""
        self.update(q)
        return self._G

    def value_list(self, q: np.ndarray) -> list[float]:
        """All rows ``g`` at ``q`` as floats (M values; do not modify)."""
        self.update(q)
        return self._G_list

    def residuals(self, q: np.ndarray) -> np.ndarray:
        """Each geometric constraint's violation (m or rad) at ``q``.

        Small models (the scalar plan) take each block's residual from the
        sides and rows :meth:`update` computed; others evaluate the model at
        the variables of the poses.
        """
        self.update(q)
        if self._residuals is not None:
            return self._residuals
        model = self.model
        if not model.scalar:
            self._residuals = model.residuals(self._x()).values
            return self._residuals
        values = [0.0] * len(self.problem.constraints)
        best = [-1.0] * len(values)
        lb, ub = model._lb_list, model._ub_list
        owner, blocks = model._inst_constraint_list, model._inst_block
        for i, ((_, r0, _, _), (fs, cs, rows)) in enumerate(
            zip(model._plan, self._out, strict=True)
        ):
            pos = owner[i]
            if pos < 0:
                continue
            r1 = r0 + len(rows)
            res = blocks[i].scalar_residual(fs, cs, [r[0] for r in rows], lb[r0:r1], ub[r0:r1])
            if res > best[pos]:
                best[pos] = values[pos] = res
        self._residuals = np.array(values)
        return self._residuals

    def poses(self, q: np.ndarray) -> dict[int, np.ndarray]:
        """World poses of every object of the problem at ``q``."""
        self.update(q)
        scene = self.scene
        out = {o: spec.T_world_object for o, spec in self.problem.objects.items()}
        moved = set(scene.bound) | set(scene.attached)
        for k, obj in enumerate(self.model.moving):
            if obj in moved:
                out[obj] = self._poses[k].copy()
        missing = moved - set(self._T_rel)  # robot-moved objects without a constraint
        if missing:
            extra = scene.object_poses(q)
            for obj in missing:
                out[obj] = extra[obj]
        return out


class AllGeometricRows(Term):
    """Every row of the geometric model (including combined-rotation rows), for NLopt."""

    def __init__(self, rows: GeometricRows) -> None:
        self.source = rows
        self.name, self.size = "geometry", rows.model.n_rows
        self.lower, self.upper = rows.model.lb.copy(), rows.model.ub.copy()

    def value(self, q: np.ndarray) -> np.ndarray:
        return self.source.values(q)

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        return self.source.rows(q)[1]


def independent(
    geometry: GeometricRows, hard: Sequence[tuple[Row, np.ndarray, np.ndarray]]
) -> list[tuple[Row, np.ndarray, np.ndarray]]:
    """Replace the geometric rows of ``hard`` by an independent selection of them.

    SLSQP fails on linearly dependent equality rows (two constraints that both
    align one axis); :func:`cstr.solver.iterative.reduction.select_rows` keeps
    an independent set, as the operational-space solver does. Rows it leaves
    out get open bounds here.
    """
    from cstr.solver.iterative.reduction import select_rows

    model = geometry.model
    geometric = [(r, lb, ub) for r, lb, ub in hard if r.kind == "geometric"]
    if not geometric:
        return list(hard)
    lb_all, ub_all = model.lb.copy(), model.ub.copy()
    for row, lb, ub in geometric:
        lb_all[row.term.rows_idx] = lb
        ub_all[row.term.rows_idx] = ub
    sel = select_rows(model, [r.index for r, _, _ in geometric], lb_all, ub_all)
    lb_sel = np.full(model.n_rows, -np.inf)
    ub_sel = np.full(model.n_rows, np.inf)
    lb_sel[sel.eq] = ub_sel[sel.eq] = sel.lb[sel.eq]
    ub_sel[sel.upper] = sel.ub[sel.upper]
    lb_sel[sel.lower] = sel.lb[sel.lower]
    term = AllGeometricRows(geometry)
    slope = np.maximum(model.tol_lb, model.tol_ub)
    merged = Row("geometry", "geometric", -1, "geometry", 1, term, slope)
    return [(r, lb, ub) for r, lb, ub in hard if r.kind != "geometric"] + [(merged, lb_sel, ub_sel)]


def _add_twist(row: list[float], c0: int, JU: tuple, L: tuple, JD: tuple, sign: float) -> None:
    """Add one side's twist gradient ``[s JU, L x s JU + JD]`` to a Jacobian row."""
    ux, uy, uz = sign * JU[0], sign * JU[1], sign * JU[2]
    row[c0] += ux
    row[c0 + 1] += uy
    row[c0 + 2] += uz
    row[c0 + 3] += L[1] * uz - L[2] * uy + JD[0]
    row[c0 + 4] += L[2] * ux - L[0] * uz + JD[1]
    row[c0 + 5] += L[0] * uy - L[1] * ux + JD[2]


class GeometricTerm(Term):
    """The rows of one geometric constraint (a view of :class:`GeometricRows`)."""

    def __init__(self, rows: GeometricRows, index: int, name: str) -> None:
        self.source = rows
        self.rows_idx = rows.model.rows_of([index])
        self.name, self.size = name, len(self.rows_idx)
        self.lower = rows.model.lb[self.rows_idx].copy()
        self.upper = rows.model.ub[self.rows_idx].copy()
        self._idx_list = self.rows_idx.tolist()
        self.equality_rows = self.rows_idx[self.lower == self.upper]  # of the model's rows
        self._lower_list, self._upper_list = self.lower.tolist(), self.upper.tolist()
        self._slope: np.ndarray | None = None
        self._slope_list: list[float] = []

    def value(self, q: np.ndarray) -> np.ndarray:
        """This constraint's rows of :meth:`GeometricRows.rows`."""
        return self.source.values(q)[self.rows_idx]

    def excess(self, q: np.ndarray, slope: np.ndarray) -> float:
        """:func:`violation` of these rows with their own bounds, in plain floats."""
        if self._slope is not slope:
            self._slope, self._slope_list = slope, slope.tolist()
        g = self.source.value_list(q)
        worst = 0.0
        for i, lo, hi, s in zip(
            self._idx_list, self._lower_list, self._upper_list, self._slope_list, strict=True
        ):
            v = g[i]
            over = lo - v if lo - v >= v - hi else v - hi  # max(lo - v, v - hi)
            if over > 0.0 and over / s > worst:
                worst = over / s
        return worst

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """Their Jacobian against ``q``: (size, n)."""
        return self.source.rows(q)[1][self.rows_idx]


class CollisionTerm(Term):
    """Distances of a set of pairs, ``d >= d_min`` (eq. 2.3), with their gradient."""

    def __init__(self, collision: Any, minimum: float, name: str, where: slice, n: int) -> None:
        self.collision, self.where, self.n = collision, where, n
        self.name = name
        self.size = len(collision.pairs)
        self.lower = np.full(self.size, float(minimum))
        self.upper = np.full(self.size, np.inf)
        # far pairs without witness points pay off for many pairs; a small scene reads
        # every pair back (the controller sets a cutoff: its steps are small)
        many = self.size >= _COLLISION_CUTOFF_PAIRS
        self.cutoff: float | None = float(minimum) + _COLLISION_MARGIN if many else None
        # keep earlier configurations' distances too (False: the last only). Coal's GJK
        # starts from the previous query's guess, so a distance computed again differs
        # within its tolerance (1e-10 m); a solve that must repeat exactly keeps one.
        self.remember = False
        self._key: bytes | None = None
        self._cache: dict[bytes, tuple] = {}  # earlier configurations' rows (_remember)

    def _update(self, q: np.ndarray) -> None:
        key = q.tobytes()
        if key == self._key:
            return
        hit = self._cache.get(key)
        if hit is None:
            # pairs farther than the cutoff: coal's distance, no witness points (inactive
            # rows, zero gradient)
            d, G, exact = self.collision.distance_rows(q[self.where], self.cutoff)
            J = np.zeros((self.size, self.n))
            J[:, self.where] = G
            J.flags.writeable = False
            hit = (d, J, exact)
            if self.remember:
                _remember(self._cache, key, hit)
        self._distance, self._J, self._exact = hit
        self._key = key

    def value(self, q: np.ndarray) -> np.ndarray:
        """Every pair's signed distance (m)."""
        self._update(q)
        return self._distance

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """The distances' gradient (size, n) in the robot's columns.

        Rows beyond the cutoff are zero; the array is read-only, cached for ``q``.
        """
        self._update(q)
        return self._J

    def forget(self) -> None:
        """Drop the distances cached for earlier configurations (the obstacles moved)."""
        self._key = None
        self._cache.clear()

    def exact(self, q: np.ndarray) -> np.ndarray:
        """(size,) mask of the pairs computed exactly at ``q`` (the others are bounds)."""
        self._update(q)
        return self._exact

    def closest(self, q: np.ndarray) -> tuple[float, tuple[str, str] | None]:
        """The least distance (m, exact over every pair) and its pair at ``q``."""
        if not self.size:
            return math.inf, None
        self._update(q)  # every pair's distance is coal's, also beyond the cutoff
        i = int(np.argmin(self._distance))
        return float(self._distance[i]), self.collision.pairs[i]


def _remember(cache: dict[bytes, tuple], key: bytes, value: tuple) -> None:
    """Keep ``value`` for configuration ``key``, forgetting the oldest beyond :data:`_KEEP`.

    A solve returns to configurations it evaluated before (the best point of an
    NLopt run, checked again by the priority levels and the report), which then
    cost no evaluation.
    """
    cache.pop(key, None)
    cache[key] = value
    if len(cache) > _KEEP:
        del cache[next(iter(cache))]


def violation(
    row: Row, q: np.ndarray, lb: np.ndarray | None = None, ub: np.ndarray | None = None
) -> float:
    """Largest excess of a row over its bounds, in m or rad (row units / slope)."""
    if lb is None and ub is None and type(row.term) is GeometricTerm:
        return row.term.excess(q, row.slope)  # the same figure in plain floats
    g = row.term.value(q)
    lb = row.term.lower if lb is None else lb
    ub = row.term.upper if ub is None else ub
    over = np.maximum(np.maximum(lb - g, g - ub), 0.0) / row.slope
    return float(over.max(initial=0.0))
