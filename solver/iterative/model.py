"""The optimisation problem of eqs. (3.4)/(3.5) over the poses of all moving objects.

The variable ``x`` holds, for every moving object ``k`` (every object that a
constraint involves, except the fixed one), a translation ``du_k`` (3) and
rotation parameters ``rho_k`` (:mod:`cstr.solver.iterative.parametrisation`),
both relative to the object's initial pose:

- ``R_k = R_delta(rho_k) @ R_k0``;
- ``u_k = u_k0 + du_k``, where ``u = R r + t`` is the world position of the
  object's *reference point* ``r`` (body frame; the origin by default).

``x = 0`` (with identity rotation parameters) is the initial pose, and the
objective ``||delta x||**2 = sum_k |du_k|**2 + w**2 cost(rho_k)`` (eq. 3.5,
``cost`` about the squared rotation angle, ``w`` in metres per radian) is the
distance from it. With ``r`` the exact solver's anchor point this is the
metric whose minimiser the exact projection returns (see
:mod:`cstr.solver.exact`), which lets the two solvers be compared.

:meth:`Model.evaluate` computes every constraint row ``g`` (M,) and, if
asked, its Jacobian (M, n) in one pass: the world data of all constraint
sides are computed with a few batched matmuls, each block kind evaluates all
its instances at once (:mod:`cstr.solver.iterative.blocks`), and the twist
gradients are chained through the parametrisation's angular Jacobian.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np

from cstr.solver.geometry.rotations import matrix_to_rotvec
from cstr.solver.iterative.blocks import BLOCKS, Block, ScalarSide, Side, cross
from cstr.solver.iterative.functions import formulate
from cstr.solver.iterative.parametrisation import Parametrisation
from cstr.solver.problem import Problem

__all__ = ["Instance", "Group", "Residuals", "Model", "SCALAR_MAX_INSTANCES"]

_COMPILED: OrderedDict[tuple, tuple[tuple, dict]] = OrderedDict()
_COMPILED_SIZE = 32  # constraint sets whose compiled rows are kept (least recently used out)
_COMPILED_ATTRS = (
    "instances",
    "n_instances",
    "_side_obj",
    "_p_rel",
    "_D_body",
    "aux",
    "groups",
    "n_rows",
    "lb",
    "ub",
    "tol_lb",
    "tol_ub",
    "row_constraint",
    "inst_constraint",
    "_row_inst",
    "instance_rows",
    "_scatter",
    "x0",
    "_lb_list",
    "_ub_list",
    "_inst_constraint_list",
    "_inst_block",
    "_row0",
    "selections",
    "_goals",
    "_fixed_sides",
    "equality_rows",
)
"""What :meth:`Model._compiled` shares between models of one constraint set (read-only)."""

_FIXED_SIDES_SIZE = 8  # fixed-object poses whose plan sides are kept per constraint set
SCALAR_MAX_INSTANCES = 32
"""Up to this many blocks, rows are evaluated in plain floats (numpy's per-call cost would
dominate); beyond, in batched numpy."""


class Instance(NamedTuple):
    """One block of one constraint: its rows' bounds and the data of its two sides.

    ``constraint`` is the position in ``problem.constraints`` (-1 for the
    combined-rotation rows of an object pair). A side is ``(object slot,
    point (3,), direction rows (3, 3))`` in the object's frame.
    """

    block: str
    constraint: int
    lb: np.ndarray
    ub: np.ndarray
    fixed: tuple[int, np.ndarray, np.ndarray]
    constrained: tuple[int, np.ndarray, np.ndarray]


class Group(NamedTuple):
    """All instances of one block kind: instance slice ``[start, stop)``, row slice ``[r0, r1)``."""

    block: Block
    start: int
    stop: int
    r0: int
    r1: int


class Residuals(NamedTuple):
    """Each constraint's violation (m or rad) and the unit of its largest part."""

    values: np.ndarray  # (C,) one per constraint of the problem, in problem order
    units: tuple[str, ...]


class Model:
    """Rows ``lb <= g(x) <= ub`` of every constraint of a problem, and the objective (3.5).

    Args:
        problem: the task.
        parametrisation: rotation parametrisation of the moving objects.
        reference: body-frame reference point of each moving object (default: origin).
        rotation_weight: ``w`` of the objective, metres per radian.

    Attributes:
        moving: ids of the moving objects, in the order of their blocks of ``x``.
        size: length of ``x``.
        lb, ub: (M,) row bounds (``-inf``/``inf`` where a side is open).
        row_constraint: (M,) position in ``problem.constraints`` of each row's constraint.
        equality_rows: the rows with ``lb == ub``, in order (a list).
        free_dof: 6 per object that is not fixed (the DoF before any constraint).
        tol_lb, tol_ub: (M,) the rows' slopes against their violation in m/rad at the lower
            and upper bound; ``constraint-tol`` times these are NLopt's row tolerances.
    """

    def __init__(
        self,
        problem: Problem,
        parametrisation: Parametrisation,
        reference: Mapping[int, np.ndarray] | None = None,
        rotation_weight: float = 1.0,
    ) -> None:
        self.problem = problem
        self.param = parametrisation
        self.weight2 = float(rotation_weight) ** 2
        involved = {s.fixed_object for s in problem.constraints}
        involved |= {s.constrained_object for s in problem.constraints}
        self.moving = tuple(sorted(involved - {problem.fixed_id}))
        K = len(self.moving)
        slot = {obj: i for i, obj in enumerate(self.moving)}
        slot[problem.fixed_id] = K
        self.slot = slot
        self.block_size = 3 + parametrisation.size
        self.size = K * self.block_size
        reference = reference or {}
        ref = np.zeros((K + 1, 3))
        for obj, i in slot.items():
            if obj != problem.fixed_id and obj in reference:
                ref[i] = np.asarray(reference[obj], dtype=float)
        self.ref = ref
        T0 = np.stack(
            [problem.objects[obj].T_world_object for obj in (*self.moving, problem.fixed_id)]
        )
        self.R0 = T0[:, :3, :3].copy()
        self.u0 = (self.R0 @ ref[:, :, None])[:, :, 0] + T0[:, :3, 3]
        self._u0_list = self.u0.tolist()
        self._R = self.R0.copy()
        self._u = self.u0.copy()
        self._compiled(problem, slot)
        self.free_dof = 6 * sum(1 for o in problem.objects.values() if not o.fixed)
        self._D_body = self._D_body.copy()  # the combined-rotation goals are per model
        for i, goal in self._goals.items():  # the last ones set on this constraint set
            self._D_body[i] = goal
        self.scalar = self.n_instances <= SCALAR_MAX_INSTANCES
        self._plan = self._plan_entries(range(self.n_instances))

    def _compiled(self, problem: Problem, slot: Mapping[int, int]) -> None:
        """Set the pose-independent rows, from the cache when this constraint set was seen.

        The key holds the constraints tuple's identity (the entry keeps the tuple alive, so
        the identity stays valid), the fixed object, the parametrisation and the reference
        points. A problem derived with ``_replace`` (new initial poses) hits the cache.
        """
        key = (id(problem.constraints), problem.fixed_id, self.param.name, self.ref.tobytes())
        entry = _COMPILED.get(key)
        if entry is not None and entry[0] is problem.constraints:
            _COMPILED.move_to_end(key)
            self.__dict__.update(entry[1])
            return
        self._build_rows(problem, slot)
        self.x0 = np.tile(np.concatenate([np.zeros(3), self.param.identity()]), len(self.moving))
        self._lb_list, self._ub_list = self.lb.tolist(), self.ub.tolist()
        self._inst_constraint_list = self.inst_constraint.tolist()
        self._inst_block = [BLOCKS[inst.block] for inst in self.instances]
        self._row0 = [int(rows[0]) for rows in self.instance_rows]
        self.equality_rows = np.flatnonzero(self.lb == self.ub).tolist()
        self.selections: dict = {}
        self._goals: dict[int, np.ndarray] = {}
        self._fixed_sides: dict[tuple, list] = {}
        _COMPILED[key] = (problem.constraints, {k: self.__dict__[k] for k in _COMPILED_ATTRS})
        if len(_COMPILED) > _COMPILED_SIZE:
            _COMPILED.popitem(last=False)

    # --- set-up -----------------------------------------------------------------------------

    def _build_rows(self, problem: Problem, slot: Mapping[int, int]) -> None:
        items: list[Instance] = []
        rotation_pairs: set[tuple[int, int]] = set()
        for pos, spec in enumerate(problem.constraints):
            form = formulate(spec)
            a, b = slot[spec.fixed_object], slot[spec.constrained_object]
            for part in form.parts:
                D_c = form.constrained.D.copy()
                if part.negate_c:
                    D_c[0] = -D_c[0]
                items.append(
                    Instance(
                        part.block,
                        pos,
                        np.array(part.lb, dtype=float),
                        np.array(part.ub, dtype=float),
                        (a, form.fixed.point, form.fixed.D),
                        (b, form.constrained.point, D_c),
                    )
                )
                if part.block in ("parallel", "same_frame"):
                    rotation_pairs.add((min(a, b), max(a, b)))
        # one combined-rotation instance per object pair whose rotation blocks may pin the
        # relative rotation (reduction.py sets its goal when they do)
        eye = np.eye(3)
        for a, b in sorted(rotation_pairs):
            items.append(
                Instance(
                    "same_frame",
                    -1,
                    np.zeros(3),
                    np.zeros(3),
                    (a, np.zeros(3), eye),
                    (b, np.zeros(3), eye),
                )
            )
        order = list(BLOCKS)
        items.sort(key=lambda it: (order.index(it.block), it.constraint < 0))
        self.instances = tuple(items)
        N = len(items)
        self.n_instances = N
        sides = [inst.fixed for inst in items] + [inst.constrained for inst in items]
        side_obj = np.array([s[0] for s in sides], dtype=int)
        p_rel = np.array([s[1] for s in sides], dtype=float).reshape(-1, 3) - self.ref[side_obj]
        D_body = np.array([s[2] for s in sides], dtype=float).reshape(-1, 3, 3)
        self._side_obj, self._p_rel, self._D_body = side_obj, p_rel[:, :, None], D_body
        self.aux = {
            (inst.fixed[0], inst.constrained[0]): i
            for i, inst in enumerate(items)
            if inst.constraint < 0
        }
        lb, ub, row_con, row_inst, tol_lb, tol_ub = [], [], [], [], [], []
        groups: list[Group] = []
        r = 0
        self.instance_rows = []
        for i, inst in enumerate(items):
            block = BLOCKS[inst.block]
            if not groups or groups[-1].block is not block:
                groups.append(Group(block, i, i, r, r))
            groups[-1] = groups[-1]._replace(stop=i + 1, r1=r + block.rows)
            lb += inst.lb.tolist()
            ub += inst.ub.tolist()
            tol_lb += [block.scale(b) for b in lb[-block.rows :]]
            tol_ub += [block.scale(b) for b in ub[-block.rows :]]
            row_con += [inst.constraint] * block.rows
            row_inst += [i] * block.rows
            self.instance_rows.append(np.arange(r, r + block.rows))
            r += block.rows
        self.groups = tuple(groups)
        self.n_rows = r
        self.lb, self.ub = np.array(lb, dtype=float), np.array(ub, dtype=float)
        self.tol_lb = np.maximum(np.array(tol_lb), 1e-3)
        self.tol_ub = np.maximum(np.array(tol_ub), 1e-3)
        self.row_constraint = np.array(row_con, dtype=int)
        self.inst_constraint = np.array([inst.constraint for inst in items], dtype=int)
        self._row_inst = np.array(row_inst, dtype=int)
        # per side: the rows whose side object moves, and where their gradients go in J
        self._scatter = []
        for side in (0, 1):
            objs = side_obj[self._row_inst + side * N]
            rows = np.flatnonzero(objs < len(self.moving))
            cols = objs[rows][:, None] * self.block_size + np.arange(self.block_size)
            self._scatter.append((side, rows, objs[rows], rows[:, None], cols))

    def set_rotation_goal(self, pair: tuple[int, int], R_ab: np.ndarray) -> np.ndarray:
        """Point the combined-rotation rows of object slots ``pair = (a, b)`` at ``R_b = R_a R_ab``.

        Returns the rows (indices) of that combined instance. The goal depends on the
        constraints only, so later models of the same constraint set start from it (and
        skip recomputing the instance when their selection asks for it again).
        """
        i = self.aux[pair]
        goal = np.asarray(R_ab, dtype=float).T
        if not np.array_equal(self._D_body[i], goal):
            self._D_body[i] = goal
            self._plan[i] = self._plan_entries([i])[0]
            goal = goal.copy()
            goal.setflags(write=False)
            self._goals[i] = goal
        return self.instance_rows[i]

    def _plan_entries(self, which: Sequence[int]) -> list[tuple]:
        """Instances for the scalar path: kernel, first row, and their two sides.

        A side on a moving object holds its point and directions turned by the object's
        initial rotation (the solver applies ``R_delta`` and the reference point); one on
        the fixed object holds its world data. Those depend only on the fixed object's pose
        and the constraints, so the full plan's are kept with the compiled rows (starts
        that move only the moving objects share them).
        """
        K, N = len(self.moving), self.n_instances
        which = list(which)
        n = len(which)
        fixed = None
        if n == N:  # every instance, in order (the model's own plan)
            slots, p_rel, D_body = self._side_obj, self._p_rel, self._D_body
            key = (self.R0[K].tobytes(), self.u0[K].tobytes(), D_body.tobytes())
            fixed = self._fixed_sides.get(key)
        else:
            idx = which + [i + N for i in which]
            slots, p_rel, D_body = self._side_obj[idx], self._p_rel[idx], self._D_body[idx]
        R0 = self.R0[slots]
        p = (R0 @ p_rel)[:, :, 0]
        P = (p + self.u0[slots]).tolist()
        D = (D_body @ np.swapaxes(R0, 1, 2)).tolist()
        p = p.tolist()
        slots = slots.tolist()
        blocks = [self._inst_block[i] for i in which]
        sides = []
        for k, (slot, pk, Dk) in enumerate(zip(slots, p, D, strict=True)):
            if slot < K:
                read = blocks[k % n].reads[k // n]
                sides.append((slot, tuple(pk), tuple(map(tuple, Dk[:read]))))
            elif fixed is not None:
                sides.append(fixed[k])
            else:
                sides.append((slot, ScalarSide(tuple(P[k]), tuple(pk), tuple(map(tuple, Dk)))))
        if n == N and fixed is None:
            if len(self._fixed_sides) >= _FIXED_SIDES_SIZE:
                self._fixed_sides.clear()
            self._fixed_sides[key] = [side if side[0] >= K else None for side in sides]
        return [
            (block.scalar_rows, self._row0[i], sides[j], sides[n + j])
            for j, (i, block) in enumerate(zip(which, blocks, strict=True))
        ]

    def _inst_block_of(self, i: int) -> Block:
        return BLOCKS[self.instances[i].block]

    # --- evaluation -------------------------------------------------------------------------

    def _state(self, x: np.ndarray) -> np.ndarray:
        """Update the world rotations/reference points for ``x``; returns ``J_w`` (K, 3, n)."""
        K = len(self.moving)
        X = x.reshape(K, self.block_size)
        Rd, Jw = self.param.evaluate(X[:, 3:])
        self._R[:K] = Rd @ self.R0[:K]
        self._u[:K] = self.u0[:K] + X[:, :3]
        return Jw

    def _sides(self) -> tuple[Side, Side]:
        Rs = self._R[self._side_obj]
        L = (Rs @ self._p_rel)[:, :, 0]
        P = L + self._u[self._side_obj]
        D = self._D_body @ np.swapaxes(Rs, 1, 2)
        N = self.n_instances
        return Side(P[:N], L[:N], D[:N]), Side(P[N:], L[N:], D[N:])

    def evaluate(
        self, x: np.ndarray, jacobian: bool = True
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """All rows ``g`` (M,) at ``x`` and, if asked, ``dg/dx`` (M, n)."""
        Jw = self._state(x)
        f, c = self._sides()
        M = self.n_rows
        G = np.empty(M)
        if not jacobian:
            for grp in self.groups:
                rows = grp.block.evaluate(_slice(f, grp), _slice(c, grp))
                G[grp.r0 : grp.r1] = rows.g.ravel()
            return G, None
        JU = np.empty((M, 3))
        JD = (np.empty((M, 3)), np.empty((M, 3)))
        for grp in self.groups:
            rows = grp.block.evaluate(_slice(f, grp), _slice(c, grp))
            G[grp.r0 : grp.r1] = rows.g.ravel()
            JU[grp.r0 : grp.r1] = rows.JU.reshape(-1, 3)
            JD[0][grp.r0 : grp.r1] = rows.JD_f.reshape(-1, 3)
            JD[1][grp.r0 : grp.r1] = rows.JD_c.reshape(-1, 3)
        J = np.zeros((M, self.size))
        levers = (f.L, c.L)
        for side, rows, objs, r_idx, c_idx in self._scatter:
            if not len(rows):
                continue
            ju = JU[rows] if side else -JU[rows]
            L = levers[side][self._row_inst[rows]]
            jphi = cross(L, ju) + JD[side][rows]
            jrho = (jphi[:, None, :] @ Jw[objs])[:, 0, :]
            J[r_idx, c_idx] += np.concatenate([ju, jrho], axis=1)
        return G, J

    def evaluate_full(
        self, x: np.ndarray, jacobian: bool = True, active: Sequence[int] | None = None
    ) -> tuple[float, np.ndarray, np.ndarray, np.ndarray | None]:
        """Objective (3.5), its gradient, the rows and their Jacobian at ``x``, in one pass.

        Small problems (at most ``SCALAR_MAX_INSTANCES`` blocks) take the scalar path, whose
        results equal :meth:`distance` and :meth:`evaluate` (tested); it evaluates only the
        ``active`` instances (default all) and leaves the other rows at 0.
        """
        if not self.scalar:
            f, grad = self.distance(x)
            G, J = self.evaluate(x, jacobian)
            return f, grad, G, J
        return self._scalar(x, jacobian, range(self.n_instances) if active is None else active)

    def evaluate_lists(
        self, x: np.ndarray, jacobian: bool = True, active: Sequence[int] | None = None
    ) -> tuple[float, list[float], list[float], list[list[float]] | None]:
        """:meth:`evaluate_full` as Python lists (what the NLopt callbacks consume)."""
        if self.scalar:
            return self._scalar(
                x, jacobian, range(self.n_instances) if active is None else active, lists=True
            )
        f, grad, G, J = self.evaluate_full(x, jacobian)
        return f, grad.tolist(), G.tolist(), None if J is None else J.tolist()

    def block_of_row(self, r: int) -> Block:
        """The block kind of row ``r``."""
        return self._inst_block[int(self._row_inst[r])]

    def active_instances(self, rows: np.ndarray) -> list[int]:
        """The instances owning these rows, in order."""
        return sorted(set(self._row_inst[np.asarray(rows, dtype=int)].tolist()))

    def _scalar(
        self, x: np.ndarray, jacobian: bool, active: Sequence[int], lists: bool = False
    ) -> tuple:
        K, bs, nr = len(self.moving), self.block_size, self.param.size
        X = x.tolist()
        w2 = self.weight2
        states = []
        f = 0.0
        fgrad: list[float] = []
        for k in range(K):
            x0 = k * bs
            du = X[x0 : x0 + 3]
            rho = X[x0 + 3 : x0 + bs]
            R, Jw = self.param.scalar_evaluate(rho)
            cost, dcost = self.param.scalar_cost(rho, Jw)
            f += du[0] * du[0] + du[1] * du[1] + du[2] * du[2] + w2 * cost
            fgrad += [2.0 * du[0], 2.0 * du[1], 2.0 * du[2]] + [w2 * d for d in dcost]
            u0 = self._u0_list[k]
            states.append((R, (u0[0] + du[0], u0[1] + du[1], u0[2] + du[2]), Jw))
        G, J = self._scalar_rows(states, active, jacobian, bs, nr)
        if lists:
            return f, fgrad, G, J
        return f, np.array(fgrad), np.array(G), None if J is None else np.array(J)

    def _scalar_rows(
        self, states: list, active: Sequence[int], jacobian: bool, bs: int, nr: int
    ) -> tuple[list[float], list[list[float]] | None]:
        """Rows and Jacobian (lists) of the ``active`` instances, from the objects' states.

        ``states[k] = (R rows, reference point, chain rows)``: the Jacobian columns of object
        ``k`` are ``[k bs, (k + 1) bs)``, its translation first, then the world rotation
        gradient times the ``3 x nr`` chain rows (``J_w``; the identity gives twists).
        """
        K = len(states)
        M, n = self.n_rows, K * bs
        single = n == bs  # one moving object: a row's gradient is its block
        G = [0.0] * M
        J = [(0.0,) * n] * M if jacobian else None  # (rows of instances not evaluated stay 0)
        plan = self._plan
        for i in active:
            kernel, r0, fside, cside = plan[i]
            fk, ck = fside[0], cside[0]
            fs = fside[1] if fk >= K else _world_side(fside, states[fk])
            cs = cside[1] if ck >= K else _world_side(cside, states[ck])
            rows = kernel(fs, cs)
            if J is None:
                for r, row in enumerate(rows, start=r0):
                    G[r] = row[0]
                continue
            if ck < K:  # (written out: the constrained side moves in almost every block)
                c0, c3 = ck * bs, ck * bs + 3
                lx, ly, lz = cs.L
                J0, J1, J2 = states[ck][2]
            if fk < K:
                f_col, f_lever, f_jw = fk * bs, fs.L, states[fk][2]
            for r, (g, JU, JDf, JDc) in enumerate(rows, start=r0):
                G[r] = g
                if ck < K:  # [JU, (L x JU + JD_c) J_w] in the constrained object's columns
                    ux, uy, uz = JU
                    px = ly * uz - lz * uy + JDc[0]
                    py = lz * ux - lx * uz + JDc[1]
                    pz = lx * uy - ly * ux + JDc[2]
                    a = px * J0[0] + py * J1[0] + pz * J2[0]
                    b = px * J0[1] + py * J1[1] + pz * J2[1]
                    c = px * J0[2] + py * J1[2] + pz * J2[2]
                    if single:
                        if nr == 4:
                            J[r] = [ux, uy, uz, a, b, c, px * J0[3] + py * J1[3] + pz * J2[3]]
                        else:
                            J[r] = [ux, uy, uz, a, b, c]
                    else:
                        row = [0.0] * n
                        row[c0], row[c0 + 1], row[c0 + 2] = ux, uy, uz
                        row[c3], row[c3 + 1], row[c3 + 2] = a, b, c
                        if nr == 4:
                            row[c3 + 3] = px * J0[3] + py * J1[3] + pz * J2[3]
                        J[r] = row
                elif fk < K:
                    J[r] = [0.0] * n
                if fk < K:
                    _chain(J[r], f_col, nr, JU, f_lever, JDf, f_jw, -1.0)
        return G, J

    def evaluate_twist(
        self, x: np.ndarray, active: Sequence[int] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Rows ``g`` (M,) and ``dg / d(du, phi)`` (M, 6K) at ``x``, before the parametrisation.

        Column block ``k`` (6 columns) belongs to ``moving[k]``: the world velocity of its
        reference point (3) and its world angular velocity (3). This is what a solver over
        other variables (e.g. robot joints) chains with its own Jacobian of those twists.
        Small problems take the scalar path and evaluate only ``active`` instances (default
        all; other rows 0); larger ones evaluate every row (:meth:`twist_jacobian`).
        """
        if not self.scalar:
            G, _ = self.evaluate(x, jacobian=False)
            return G, self.twist_jacobian(x)
        K, bs = len(self.moving), self.block_size
        X = x.tolist()
        states = []
        for k in range(K):
            R, _ = self.param.scalar_evaluate(X[k * bs + 3 : (k + 1) * bs])
            u0 = self._u0_list[k]
            u = (u0[0] + X[k * bs], u0[1] + X[k * bs + 1], u0[2] + X[k * bs + 2])
            states.append((R, u, _IDENTITY_ROWS))
        G, J = self._scalar_rows(
            states, range(self.n_instances) if active is None else active, True, 6, 3
        )
        return np.array(G), np.array(J).reshape(self.n_rows, 6 * K)

    def x_at(self, poses: Mapping[int, np.ndarray]) -> np.ndarray:
        """The variables (n,) that place the moving objects at these world poses.

        Args:
            poses: object id -> world pose (4, 4); moving objects not given keep their
                initial pose.

        Returns:
            ``x`` with ``self.poses(x)[obj] == poses[obj]`` (to round-off).
        """
        K, bs = len(self.moving), self.block_size
        X = self.x0.reshape(K, bs).copy()
        given = [k for k, obj in enumerate(self.moving) if obj in poses]
        if given:
            T = np.stack([np.asarray(poses[self.moving[k]], dtype=float) for k in given])
            R = T[:, :3, :3]
            u = (R @ self.ref[given][:, :, None])[:, :, 0] + T[:, :3, 3]
            X[given, :3] = u - self.u0[given]
            R_delta = R @ np.swapaxes(self.R0[given], 1, 2)
            X[given, 3:] = self.param.from_rotvec(matrix_to_rotvec(R_delta))
        return X.ravel()

    def twist_jacobian(self, x: np.ndarray) -> np.ndarray:
        """``dg / d(du, phi)`` of every row (M, 6K): world translation and rotation per object."""
        self._state(x)
        f, c = self._sides()
        K = len(self.moving)
        J = np.zeros((self.n_rows, 6 * K))
        for grp in self.groups:
            fs, cs = _slice(f, grp), _slice(c, grp)
            rows = grp.block.evaluate(fs, cs)
            n = grp.stop - grp.start
            for side, S, JD in ((0, fs, rows.JD_f), (1, cs, rows.JD_c)):
                ju = rows.JU if side else -rows.JU
                jphi = cross(np.broadcast_to(S.L[:, None, :], ju.shape), ju) + JD
                objs = self._side_obj[
                    grp.start + side * self.n_instances : grp.stop + side * self.n_instances
                ]
                for i in range(n):
                    if objs[i] < K:
                        r = grp.r0 + i * grp.block.rows
                        cols = slice(6 * objs[i], 6 * objs[i] + 6)
                        J[r : r + grp.block.rows, cols] += np.concatenate([ju[i], jphi[i]], 1)
        return J

    def distance(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        """The objective ``||delta x||**2`` (3.5) and its gradient (n,)."""
        X = x.reshape(len(self.moving), self.block_size)
        du = X[:, :3]
        cost, dcost = self.param.cost(X[:, 3:])
        f = float(np.sum(du * du) + self.weight2 * np.sum(cost))
        grad = np.concatenate([2.0 * du, self.weight2 * dcost], axis=1).ravel()
        return f, grad

    # --- results ----------------------------------------------------------------------------

    def poses(self, x: np.ndarray) -> dict[int, np.ndarray]:
        """World poses (4, 4) of every object of the problem at ``x``."""
        bs = self.block_size
        X = x.tolist()
        out = {obj: o.T_world_object for obj, o in self.problem.objects.items()}
        for i, obj in enumerate(self.moving):
            T = np.eye(4)
            R = np.array(self.param.scalar_evaluate(X[i * bs + 3 : (i + 1) * bs])[0]) @ self.R0[i]
            T[:3, :3] = R
            T[:3, 3] = self.u0[i] + x[i * bs : i * bs + 3] - R @ self.ref[i]
            out[obj] = T
        return out

    def residuals(self, x: np.ndarray) -> Residuals:
        """Each constraint's violation at ``x`` in metres or radians (max over its blocks)."""
        if self.scalar:
            return self._scalar_residuals(x)
        self._state(x)
        f, c = self._sides()
        C = len(self.problem.constraints)
        values = np.zeros(C)
        units = ["m"] * C
        best = np.full(C, -1.0)
        for grp in self.groups:
            fs, cs = _slice(f, grp), _slice(c, grp)
            rows = grp.block.evaluate(fs, cs)
            m = grp.block.rows
            lb = self.lb[grp.r0 : grp.r1].reshape(-1, m)
            ub = self.ub[grp.r0 : grp.r1].reshape(-1, m)
            res = grp.block.residual(fs, cs, rows.g, lb, ub)
            for i, r in zip(range(grp.start, grp.stop), res, strict=True):
                pos = self.inst_constraint[i]
                if pos >= 0 and r > best[pos]:
                    best[pos] = r
                    values[pos] = r
                    units[pos] = grp.block.unit
        return Residuals(values, tuple(units))

    def _scalar_residuals(self, x: np.ndarray) -> Residuals:
        K, bs = len(self.moving), self.block_size
        X = x.tolist()
        states = []
        for k in range(K):
            R, _ = self.param.scalar_evaluate(X[k * bs + 3 : (k + 1) * bs])
            u0 = self._u0_list[k]
            states.append(
                (R, (u0[0] + X[k * bs], u0[1] + X[k * bs + 1], u0[2] + X[k * bs + 2]), None)
            )
        C = len(self.problem.constraints)
        values = [0.0] * C
        units = ["m"] * C
        best = [-1.0] * C
        lb, ub = self._lb_list, self._ub_list
        for i, (kernel, r0, fside, cside) in enumerate(self._plan):
            pos = self._inst_constraint_list[i]
            if pos < 0:
                continue
            fs = fside[1] if fside[0] >= K else _world_side(fside, states[fside[0]])
            cs = cside[1] if cside[0] >= K else _world_side(cside, states[cside[0]])
            g = [row[0] for row in kernel(fs, cs)]
            r1 = r0 + len(g)
            block = self._inst_block[i]
            res = block.scalar_residual(fs, cs, g, lb[r0:r1], ub[r0:r1])
            if res > best[pos]:
                best[pos] = values[pos] = res
                units[pos] = block.unit
        return Residuals(np.array(values), tuple(units))

    def rows_of(self, constraints: Sequence[int]) -> np.ndarray:
        """Indices of the rows of the constraints at these positions: (k,) ints."""
        return np.flatnonzero(np.isin(self.row_constraint, list(constraints)))


_ZERO3 = (0.0, 0.0, 0.0)
_IDENTITY_ROWS = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))  # J_w of twists
_PAD = ((_ZERO3,) * 3, (_ZERO3,) * 2, (_ZERO3,), ())  # rows a block does not read, by count
_new_side = tuple.__new__  # ScalarSide without its generated __new__ (hot path)


def _world_side(side: tuple, state: tuple) -> ScalarSide:
    """World data of one side on a moving object (see :meth:`Model._plan_entries`).

    ``state`` holds the object's rotation rows and reference point at this ``x``.
    """
    (a, b, c), (ux, uy, uz), _ = state
    a0, a1, a2 = a
    b0, b1, b2 = b
    c0, c1, c2 = c
    px, py, pz = side[1]
    lx = a0 * px + a1 * py + a2 * pz
    ly = b0 * px + b1 * py + b2 * pz
    lz = c0 * px + c1 * py + c2 * pz
    rows = side[2]
    if rows:
        D = tuple(
            [
                (a0 * x + a1 * y + a2 * z, b0 * x + b1 * y + b2 * z, c0 * x + c1 * y + c2 * z)
                for x, y, z in rows
            ]
        ) + _PAD[len(rows)]
    else:
        D = _PAD[0]
    return _new_side(ScalarSide, ((lx + ux, ly + uy, lz + uz), (lx, ly, lz), D))


def _chain(
    row: list[float], c0: int, nr: int, JU: tuple, L: tuple, JD: tuple, Jw: list, sign: float
) -> None:
    """Add one side's gradient to a Jacobian row: ``sign JU`` and ``(L x sign JU + JD) J_w``."""
    ux, uy, uz = sign * JU[0], sign * JU[1], sign * JU[2]
    px = L[1] * uz - L[2] * uy + JD[0]
    py = L[2] * ux - L[0] * uz + JD[1]
    pz = L[0] * uy - L[1] * ux + JD[2]
    row[c0] += ux
    row[c0 + 1] += uy
    row[c0 + 2] += uz
    J0, J1, J2 = Jw
    c3 = c0 + 3
    row[c3] += px * J0[0] + py * J1[0] + pz * J2[0]
    row[c3 + 1] += px * J0[1] + py * J1[1] + pz * J2[1]
    row[c3 + 2] += px * J0[2] + py * J1[2] + pz * J2[2]
    if nr == 4:
        row[c3 + 3] += px * J0[3] + py * J1[3] + pz * J2[3]


def _slice(s: Side, grp: Group) -> Side:
    a, b = grp.start, grp.stop
    return Side(s.P[a:b], s.L[a:b], s.D[a:b])
