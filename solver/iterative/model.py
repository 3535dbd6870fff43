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

from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np

from cstr.solver.geometry.rotations import make_pose
from cstr.solver.iterative.blocks import BLOCKS, Block, Side, cross
from cstr.solver.iterative.functions import formulate
from cstr.solver.iterative.parametrisation import Parametrisation
from cstr.solver.problem import Problem

__all__ = ["Instance", "Group", "Residuals", "Model"]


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
        self._R = self.R0.copy()
        self._u = self.u0.copy()
        self._build_rows(problem, slot)
        self.x0 = np.tile(np.concatenate([np.zeros(3), parametrisation.identity()]), K)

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
        side_obj = np.empty(2 * N, dtype=int)
        p_rel = np.empty((2 * N, 3))
        D_body = np.empty((2 * N, 3, 3))
        for i, inst in enumerate(items):
            for k, (obj, point, D) in ((i, inst.fixed), (N + i, inst.constrained)):
                side_obj[k] = obj
                p_rel[k] = point - self.ref[obj]
                D_body[k] = D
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
            lb += list(inst.lb)
            ub += list(inst.ub)
            tol_lb += list(block.scale(inst.lb))
            tol_ub += list(block.scale(inst.ub))
            row_con += [inst.constraint] * block.rows
            row_inst += [i] * block.rows
            self.instance_rows.append(np.arange(r, r + block.rows))
            r += block.rows
        self.groups = tuple(groups)
        self.n_rows = r
        self.lb, self.ub = np.array(lb, dtype=float), np.array(ub, dtype=float)
        self.tol_lb = np.maximum(np.nan_to_num(np.array(tol_lb), posinf=1.0), 1e-3)
        self.tol_ub = np.maximum(np.nan_to_num(np.array(tol_ub), posinf=1.0), 1e-3)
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

        Returns the rows (indices) of that combined instance.
        """
        i = self.aux[pair]
        self._D_body[i] = np.asarray(R_ab, dtype=float).T
        return self.instance_rows[i]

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
        self._state(x)
        out = {obj: o.T_world_object for obj, o in self.problem.objects.items()}
        for i, obj in enumerate(self.moving):
            R = self._R[i].copy()
            out[obj] = make_pose(R, self._u[i] - R @ self.ref[i])
        return out

    def residuals(self, x: np.ndarray) -> Residuals:
        """Each constraint's violation at ``x`` in metres or radians (max over its blocks)."""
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

    def rows_of(self, constraints: Sequence[int]) -> np.ndarray:
        """Indices of the rows of the constraints at these positions: (k,) ints."""
        return np.flatnonzero(np.isin(self.row_constraint, list(constraints)))


def _slice(s: Side, grp: Group) -> Side:
    a, b = grp.start, grp.stop
    return Side(s.P[a:b], s.L[a:b], s.D[a:b])
