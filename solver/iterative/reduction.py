"""Which rows of a constraint set go to NLopt: redundant rows removed.

SLSQP solves a least-squares subproblem with the linearised equality
constraints eliminated first; it fails when those rows are linearly
dependent ("singular matrix C"), and inequality pairs built from them are
inconsistent away from the solution. Geometric constraint sets are very
often redundant in that sense: a plane contact and a coaxial bore both align
the same body axis, three plane contacts align three axes (six rows for
three rotational DoF). The exact solver finds such redundancy with its
combination rules (thesis Table 3.2, Section 3.4.1); here the same idea
keeps the NLopt rows independent:

- rotations, per pair of objects: direction alignments (``parallel``
  blocks) and frame goals (``same_frame``) that together pin the relative
  rotation are replaced by one combined rotation goal (a least-squares fit of
  all the aligned directions, Kabsch's method), written as a quaternion;
  alignments of one direction keep the first block's rows; equality
  ``angle`` rows a pinned rotation already decides are dropped;
- translations: rows ``D_f . p = const`` on the same pair of objects and
  the same constrained point are affine in that point with constant
  coefficients, so dependent ones are found exactly and dropped;
- exact duplicates of a block are dropped.

Every constraint still reports its own residual: a dropped row that was
inconsistent rather than redundant shows up as a violated constraint.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Collection
from typing import NamedTuple

import numpy as np

from cstr.solver.iterative.model import Instance, Model

__all__ = ["Selection", "select_rows", "kabsch"]

_PARALLEL = 1e-6  # |u x v| below this: two unit directions are parallel
_RANK_TOL = 1e-8  # relative size of a row's new component below which it is dependent
_LINEAR_POINT = ("offset", "on_axis", "coincide")
_ROW_INDEX = {"offset": (0,), "on_axis": (1, 2), "coincide": (0, 1, 2)}


class Selection(NamedTuple):
    """Rows handed to NLopt: equalities ``g = lb`` and one-sided inequalities.

    Attributes:
        eq: (k,) rows with ``lb == ub``.
        upper: rows with a finite ``ub`` (and ``lb < ub``): ``g <= ub``.
        lower: rows with a finite ``lb`` (and ``lb < ub``): ``g >= lb``.
        lb: (M,) lower bounds in force for every row of the model.
        ub: (M,) upper bounds in force.
        curved_bands: whether some row is in both ``upper`` and ``lower`` (a band) and
            is a length (:attr:`~cstr.solver.iterative.blocks.Block.curved`).
    """

    eq: np.ndarray
    upper: np.ndarray
    lower: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    curved_bands: bool = False


def kabsch(v: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The rotation ``R`` (3, 3) that best maps directions ``v`` (k, 3) onto ``u`` (k, 3)."""
    H = u.T @ v
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(U @ Vt)) or 1.0
    return U @ np.diag([1.0, 1.0, d]) @ Vt


def _is_eq(model: Model, i: int, lb: np.ndarray, ub: np.ndarray) -> bool:
    rows = model.instance_rows[i]
    return bool(np.all(lb[rows] == ub[rows]))


def _canonical(inst: Instance) -> tuple[tuple[int, int], bool]:
    a, b = inst.fixed[0], inst.constrained[0]
    return (min(a, b), max(a, b)), a > b


def _key(inst: Instance, lb: np.ndarray, ub: np.ndarray) -> tuple:
    """Equal for two instances with the same block, sides and bounds (bit for bit)."""
    f, c = inst.fixed, inst.constrained
    return (
        inst.block,
        f[0],
        f[1].tobytes(),
        f[2].tobytes(),
        c[0],
        c[1].tobytes(),
        c[2].tobytes(),
        lb.tobytes(),
        ub.tobytes(),
    )


def _rotation(
    model: Model, chosen: list[int], lb: np.ndarray, ub: np.ndarray
) -> tuple[set[int], list[np.ndarray], list[tuple[tuple[int, int], np.ndarray]]]:
    """Drop redundant rotation blocks.

    Returns the dropped instances, the rows of the combined goals and the goals themselves
    (object-slot pair, relative rotation).
    """
    pairs: dict[tuple[int, int], list[int]] = defaultdict(list)
    for i in chosen:
        inst = model.instances[i]
        if inst.block in ("parallel", "same_frame", "angle"):
            pairs[_canonical(inst)[0]].append(i)
    dropped: set[int] = set()
    extra: list[np.ndarray] = []
    goals: list[tuple[tuple[int, int], np.ndarray]] = []
    for pair, members in pairs.items():
        u, v, first_axis = [], [], None
        for i in members:
            inst = model.instances[i]
            swap = _canonical(inst)[1]
            if inst.block == "parallel":
                a_dir, b_dir = inst.fixed[2][0], inst.constrained[2][0]
                u.append(b_dir if swap else a_dir)
                v.append(a_dir if swap else b_dir)
                if first_axis is None:
                    first_axis = (u[-1], v[-1], i)
            elif inst.block == "same_frame":
                F, C = inst.fixed[2], inst.constrained[2]
                u.extend(C if swap else F)
                v.extend(F if swap else C)
        if not v:
            continue
        V = np.array(v)
        pinned = len(V) > 1 and np.linalg.matrix_rank(V, tol=_PARALLEL) > 1
        for i in members:
            inst = model.instances[i]
            if inst.block in ("parallel", "same_frame"):
                if pinned or i != first_axis[2]:
                    dropped.add(i)
            elif _is_eq(model, i, lb, ub):  # an equality angle
                if pinned:
                    dropped.add(i)
                    continue
                swap = _canonical(inst)[1]
                a_dir, b_dir = inst.fixed[2][0], inst.constrained[2][0]
                p, q = (b_dir, a_dir) if swap else (a_dir, b_dir)
                ua, vb, _ = first_axis
                if (
                    np.linalg.norm(np.cross(p, ua)) < _PARALLEL
                    or np.linalg.norm(np.cross(q, vb)) < _PARALLEL
                    or first_axis[2] == -1
                ):
                    dropped.add(i)
                else:
                    first_axis = (ua, vb, -1)  # one angle fixes the turn about the axis
        if pinned:
            R_ab = kabsch(V, np.array(u))
            extra.append(model.set_rotation_goal(pair, R_ab))
            goals.append((pair, R_ab))
    return dropped, extra, goals


def _translation(
    model: Model, chosen: list[int], lb: np.ndarray, ub: np.ndarray
) -> set[tuple[int, int]]:
    """Dependent rows ``D_f . p = const`` of the same point: returns (instance, row) to drop."""
    groups: dict[tuple, list[tuple[int, int, np.ndarray]]] = defaultdict(list)
    for i in chosen:
        inst = model.instances[i]
        if inst.block in _LINEAR_POINT and _is_eq(model, i, lb, ub):
            key = (inst.fixed[0], inst.constrained[0], inst.constrained[1].tobytes())
            for k, row in enumerate(_ROW_INDEX[inst.block]):
                groups[key].append((i, k, inst.fixed[2][row]))
    dropped = set()
    for rows in groups.values():
        basis: list[np.ndarray] = []
        for i, k, d in rows:
            r = d - sum((d @ e) * e for e in basis) if basis else d
            n = float(np.linalg.norm(r))
            if n > _RANK_TOL * max(1.0, float(np.linalg.norm(d))):
                basis.append(r / n)
            else:
                dropped.add((i, k))
    return dropped


def select_rows(
    model: Model,
    constraints: Collection[int],
    lb: np.ndarray | None = None,
    ub: np.ndarray | None = None,
) -> Selection:
    """Independent rows of the constraints at these positions, for NLopt.

    Args:
        model: the problem's rows.
        constraints: positions (in ``problem.constraints``) of the hard constraints.
        lb: (M,) row lower bounds in force (default: the model's own).
        ub: (M,) row upper bounds in force.

    Returns:
        The rows to pass as equalities and as upper/lower inequalities. The choice depends
        only on the constraints and bounds, so it is cached with the model's compiled rows.
    """
    lb = model.lb if lb is None else lb
    ub = model.ub if ub is None else ub
    cache_key = (tuple(constraints), lb.tobytes(), ub.tobytes())
    cached = model.selections.get(cache_key)
    if cached is not None:
        selection, goals = cached
        for pair, R_ab in goals:
            model.set_rotation_goal(pair, R_ab)
        return selection._replace(lb=lb, ub=ub)
    wanted = set(constraints)
    chosen, seen = [], set()
    for i, inst in enumerate(model.instances):
        if inst.constraint in wanted:
            rows = model.instance_rows[i]
            key = _key(inst, lb[rows], ub[rows])
            if key not in seen:
                seen.add(key)
                chosen.append(i)
    dropped, extra, goals = _rotation(model, chosen, lb, ub)
    dropped_rows = _translation(model, chosen, lb, ub)
    eq, upper, lower = [], [], []
    for i in chosen:
        if i in dropped:
            continue
        for k, r in enumerate(model.instance_rows[i]):
            if (i, k) in dropped_rows:
                continue
            if lb[r] == ub[r]:
                eq.append(r)
            else:
                if np.isfinite(ub[r]):
                    upper.append(r)
                if np.isfinite(lb[r]):
                    lower.append(r)
    for rows in extra:
        eq.extend(rows)
    as_int = [np.array(v, dtype=int) for v in (eq, upper, lower)]
    curved = any(model.block_of_row(r).curved for r in set(upper) & set(lower))
    selection = Selection(*as_int, lb, ub, curved)
    model.selections[cache_key] = (selection, goals)
    return selection
