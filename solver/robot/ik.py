"""TRAC-IK-class inverse kinematics: LM and SLSQP in alternation with random restarts.

The hybrid solver of the thesis (Section 3.6, Algorithm 4) needs an inverse
kinematics step that turns a Cartesian pose of the end effector into a joint
seed, and the configuration-space formulation (Section 3.5.2, eq. 3.8) asks
for the solution closest to the current configuration. This module solves
``e(q) = 0`` for a :class:`~cstr.solver.robot.ik_targets.PoseTarget` (a full
pose, a position, a position with one axis direction, or an orientation)
within joint limits and a time budget, by two local solvers run in
alternation, like TRAC-IK (Beeson and Ames, 2015):

- ``"lm"``: Levenberg-Marquardt (damped least squares) with damping
  ``lambda = mu |e|^2 + bias`` (small near the solution, so convergence stays
  quadratic), ``mu`` adapted by accepted/rejected steps, each step clamped to
  the joint limits and, for joints pushed against a limit, recomputed without
  them (a projected step);
- ``"slsqp"``: NLopt SLSQP on ``min |e(q)|^2 / 2`` within the joint bounds
  (exact gradient ``J_e^T e``), which handles solutions at the limits.

The first attempt starts from the seed; when an attempt stalls (too little
decrease over a few iterations, or its iteration cap) the next one starts
from a configuration drawn uniformly within the limits. Every tenth attempt
is an SLSQP one, the others LM's: on random reachable poses of the UR5,
Panda and iiwa14 an LM attempt costs about half an SLSQP attempt for
the same chance of success. A solution has
position error <= ``position_tolerance`` (m) and rotation error <=
``rotation_tolerance`` (rad) and lies within the limits.

Modes (TRAC-IK's "Speed" and "Distance"):

- ``"first"`` (default): return the first solution found;
- ``"closest"``: keep searching until the budget is spent and return the
  solution closest to the seed (Euclidean joint distance, eq. 3.8).

In both modes revolute joints whose range exceeds a full turn are shifted by
multiples of 2 pi towards the seed (the same pose, a closer configuration).

Closed form first (thesis Section 4.7.3): when the frame's chain is a UR-type
6R or an SRS 7R arm (:mod:`cstr.solver.robot.analytic_ik`, found from the
model's geometry) and the target is a full pose, the closed-form solution
nearest the seed is returned (``solver="analytic"``, one attempt). When the
closed form shows that no solution exists within the limits (``certain``),
the solve ends there without a solution and ``q`` is the seed; otherwise
(an SRS arm with no tried arm angle inside the limits, round-off near a
singularity) the numerical solve above runs as before, unless
``fallback=False``. ``analytic=False`` gives the numerical solver alone.
Joint configurations are vectors of size ``model.nq``; the model must have
``nq == nv`` (no continuous or free-flyer joints).
"""

from __future__ import annotations

import math
import time
from typing import Literal, NamedTuple

import eigenpy
import nlopt
import numpy as np
import pinocchio as pin

from cstr.solver.errors import InputError
from cstr.solver.robot.analytic_ik import analytic_ik
from cstr.solver.robot.ik_targets import PoseTarget, _check_pose, as_target
from cstr.solver.robot.model import frame_index

__all__ = [
    "DEFAULT_BUDGET",
    "DEFAULT_POSITION_TOLERANCE",
    "DEFAULT_ROTATION_TOLERANCE",
    "IKResult",
    "IKSolver",
    "solve_ik",
]

#: Default time budget of one solve (s).
DEFAULT_BUDGET = 5e-3
#: Default success tolerance on the position error (m).
DEFAULT_POSITION_TOLERANCE = 1e-6
#: Default success tolerance on the rotation error (rad).
DEFAULT_ROTATION_TOLERANCE = 1e-6

# LM parameters (tuned on random reachable poses of the UR5, Panda and iiwa14).
_LM_MAX_ITERATIONS = 40  # per attempt
_LM_STALL_WINDOW = 3  # iterations over which |e|^2 must drop ...
_LM_STALL_RATIO = 0.5  # ... below this fraction of its value, else restart
_LM_MU_START = 0.1
_LM_MU_MIN = 1e-5
_LM_MU_DOWN = 0.3  # mu factor after an accepted step
_LM_MU_UP = 10.0  # mu factor after a rejected step
_LM_MU_MAX = 1e4  # rejected steps until mu exceeds this: stalled
_LM_BIAS = 1e-9  # keeps J J^T + lambda I positive definite for rank-deficient rows
# SLSQP parameters
_SLSQP_MAX_EVALUATIONS = 60  # per attempt
_SLSQP_EVERY = 10  # every tenth attempt is an SLSQP one (LM is faster per solution)
_LWA = pin.LOCAL_WORLD_ALIGNED
_TWO_PI = 2.0 * math.pi


class IKResult(NamedTuple):
    """Outcome of one inverse-kinematics solve.

    Attributes:
        q: (n,) joint configuration: the solution, or the configuration with the
            smallest residual when none was found.
        success: Whether ``q`` meets both tolerances (within the joint limits).
        position_error: Position error of ``q`` (m).
        rotation_error: Rotation error of ``q`` (rad).
        time: Wall-clock time of the solve (s).
        attempts: Number of local-solver runs (the seed run and the restarts).
        solver: The solver that found ``q`` (``"analytic"``, ``"lm"`` or ``"slsqp"``),
            or ``""`` without a solution.
    """

    q: np.ndarray
    success: bool
    position_error: float
    rotation_error: float
    time: float
    attempts: int
    solver: str


class _Stop(Exception):
    """Raised inside the SLSQP objective to end a run (solution found or budget spent)."""


class IKSolver:
    """Inverse kinematics of one frame of a pinocchio model, reusable across targets.

    The solver owns its ``pin.Data`` and NLopt object, so it is cheap to call
    many times but must not be shared between threads.

    Args:
        model: Pinocchio model with ``nq == nv``.
        frame: Frame id or name of the frame to place.
        lower: (n,) lower joint limits (rad or m); the model's by default.
        upper: (n,) upper joint limits; the model's by default.
        position_tolerance: Success tolerance on the position error (m).
        rotation_tolerance: Success tolerance on the rotation error (rad).
        analytic: Try the closed form first where the chain admits one (module
            docstring); False: the numerical solver alone.

    Attributes:
        analytic: The :class:`~cstr.solver.robot.analytic_ik.AnalyticIK` in use, or None.

    Raises:
        UnknownFrame: ``frame`` is not a frame of ``model``.
        InputError: Limits of the wrong size, not finite or ``lower > upper``;
            a model with ``nq != nv``; non-positive tolerances.
    """

    def __init__(
        self,
        model: pin.Model,
        frame: int | str,
        lower: np.ndarray | None = None,
        upper: np.ndarray | None = None,
        *,
        position_tolerance: float = DEFAULT_POSITION_TOLERANCE,
        rotation_tolerance: float = DEFAULT_ROTATION_TOLERANCE,
        analytic: bool = True,
    ) -> None:
        if model.nq != model.nv:
            raise InputError(
                f"IK needs a model with nq == nv (got nq={model.nq}, nv={model.nv}): "
                "continuous and free-flyer joints are not supported"
            )
        self.model = model
        self.data = model.createData()
        self.frame_id = frame_index(model, frame)
        n = model.nq
        lower = model.lowerPositionLimit if lower is None else lower
        upper = model.upperPositionLimit if upper is None else upper
        lo = np.array(lower, dtype=float).reshape(-1)
        hi = np.array(upper, dtype=float).reshape(-1)
        if lo.shape != (n,) or hi.shape != (n,):
            raise InputError(f"joint limits must have {n} values, got {lo.size} and {hi.size}")
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo <= hi)):
            raise InputError("joint limits must be finite with lower <= upper")
        if not (position_tolerance > 0 and rotation_tolerance > 0):
            raise InputError("IK tolerances must be positive")
        lo.setflags(write=False)
        hi.setflags(write=False)
        self.lower, self.upper = lo, hi
        self.position_tolerance = float(position_tolerance)
        self.rotation_tolerance = float(rotation_tolerance)
        revolute = np.zeros(n, dtype=bool)
        for joint in model.joints[1:]:
            if joint.nq == 1 and joint.shortname().removeprefix("JointModel").startswith("R"):
                revolute[joint.idx_q] = True
        self._wrappable = np.flatnonzero(revolute & (hi - lo > _TWO_PI))
        # positive weights: q.dot(w) changes when clipping moved any joint
        self._weights = np.random.default_rng(1).uniform(1.0, 2.0, n)
        self._opt = nlopt.opt(nlopt.LD_SLSQP, n)
        self._opt.set_lower_bounds(lo.tolist())
        self._opt.set_upper_bounds(hi.tolist())
        self._opt.set_maxeval(_SLSQP_MAX_EVALUATIONS)
        self._opt.set_ftol_abs(0.0)
        self._opt.set_xtol_abs(1e-14)
        self.analytic = analytic_ik(model, self.frame_id, lo, hi) if analytic else None

    @property
    def dof(self) -> int:
        """Number of joints ``n``."""
        return self.model.nq

    def solve(
        self,
        target: PoseTarget | np.ndarray,
        seed: np.ndarray | None = None,
        *,
        budget: float = DEFAULT_BUDGET,
        mode: Literal["first", "closest"] = "first",
        rng: np.random.Generator | int | None = None,
        max_attempts: int | None = None,
        fallback: bool = True,
    ) -> IKResult:
        """Solve ``e(q) = 0`` for a target within the joint limits and the time budget.

        Args:
            target: A :class:`PoseTarget` or a (4, 4) pose (full pose target).
            seed: (n,) start configuration, clipped into the limits; the middle of
                the limits by default.
            budget: Time budget (s); at least one attempt runs to its end.
            mode: ``"first"`` or ``"closest"`` (module docstring).
            rng: Generator or seed for the restarts (``default_rng(0)`` if None).
            max_attempts: Optional cap on the local-solver runs (the solve ends at
                the cap or the budget, whichever comes first); with a large budget
                it makes a run independent of the machine's speed.
            fallback: Whether the numerical solver runs when the closed form found
                no solution but cannot exclude one (module docstring); False ends
                the solve there (a caller that draws other targets, like the
                hybrid seed, saves the budget).

        Returns:
            The :class:`IKResult`; ``success`` False when no solution was found, ``q``
            then being the configuration with the smallest residual seen.

        Raises:
            InputError: Seed of the wrong size or not finite, unknown mode,
                non-positive budget.
        """
        t_start = time.perf_counter()
        if mode not in ("first", "closest"):
            raise InputError(f"unknown IK mode '{mode}'; available: first, closest")
        if not budget > 0:
            raise InputError(f"IK budget must be positive, got {budget}")
        if max_attempts is not None and max_attempts < 1:
            raise InputError(f"IK max_attempts must be at least 1, got {max_attempts}")
        target = as_target(target)
        n = self.model.nq
        lo, hi = self.lower, self.upper
        if seed is None:
            q_seed = 0.5 * (lo + hi)
        else:
            q_seed = np.array(seed, dtype=float).reshape(-1)
            if q_seed.shape != (n,) or not np.all(np.isfinite(q_seed)):
                raise InputError(f"IK seed must be {n} finite values, got {q_seed.size}")
            q_seed = np.clip(q_seed, lo, hi)
        q0 = q_seed  # the first numerical attempt's start
        if self.analytic is not None and target.position and target.rotation == "full":
            closed = self.analytic.solve(target.T_world_target, q_seed, limit=1)
            if closed.q.shape[0] or closed.certain or not fallback:
                q_out = closed.q[0] if closed.q.shape[0] else q_seed
                position_error, rotation_error = target.errors(self._fk(q_out))
                return IKResult(
                    q=q_out,
                    success=bool(closed.q.shape[0]),
                    position_error=position_error,
                    rotation_error=rotation_error,
                    time=time.perf_counter() - t_start,
                    attempts=1,
                    solver="analytic" if closed.q.shape[0] else "",
                )
            if closed.near.shape[0]:
                q0 = closed.near[0]  # a closed form that missed by round-off: refine it
        rng = (
            rng
            if isinstance(rng, np.random.Generator)
            else np.random.default_rng(0 if rng is None else rng)
        )
        deadline = t_start + budget
        residual, p_rows, r_rows = target.residual()
        tol_p2 = self.position_tolerance**2
        r_tol = self.rotation_tolerance
        if target.rotation == "axis":  # |a - d| = 2 sin(angle / 2)
            r_tol = 2.0 * math.sin(0.5 * r_tol)
        tol_r2 = r_tol**2
        run = _Run(self, residual, p_rows, r_rows, tol_p2, tol_r2, deadline)

        best_q: np.ndarray | None = None
        best_distance = math.inf
        best_solver = ""
        attempts = 0
        while True:
            use_slsqp = _use_slsqp(attempts)
            found = run.slsqp(q0) if use_slsqp else run.lm(q0)
            attempts += 1
            if found is not None:
                q = self._wrap_toward(found, q_seed)
                distance = float(np.sum((q - q_seed) ** 2))
                if distance < best_distance:
                    best_q, best_distance = q, distance
                    best_solver = "slsqp" if use_slsqp else "lm"
                if mode == "first":
                    break
            if time.perf_counter() >= deadline or attempts == max_attempts:
                break
            q0 = run.restart(rng)
        q_out = best_q if best_q is not None else run.best_q
        T = self._fk(q_out)
        position_error, rotation_error = target.errors(T)
        return IKResult(
            q=q_out,
            success=best_q is not None,
            position_error=position_error,
            rotation_error=rotation_error,
            time=time.perf_counter() - t_start,
            attempts=attempts,
            solver=best_solver,
        )

    def closed_form(self, T_world_frame: np.ndarray, seed: np.ndarray) -> np.ndarray | None:
        """The closed-form solution nearest the seed, or None: :meth:`solve` without a fallback.

        For a full-pose target this is the ``q`` of ``solve(T_world_frame, seed,
        fallback=False)`` when it succeeds, and None when it does not, without
        that result's bookkeeping (its errors need one more forward
        kinematics): the hybrid seed (thesis Algorithm 4) calls it for every
        projected or sampled pose.

        Args:
            T_world_frame: (4, 4) target pose of the frame (m).
            seed: (n,) finite start configuration (clipped into the limits).

        Returns:
            (n,) the solution, or None when the closed form has none within the limits.

        Raises:
            InputError: the chain has no closed form (:attr:`analytic` is None), or
                ``T_world_frame`` is not a finite (4, 4) pose with a rotation.
        """
        if self.analytic is None:
            raise InputError("this frame's chain has no closed-form inverse kinematics")
        T = np.asarray(T_world_frame, dtype=float)
        _check_pose(T)
        q_seed = np.minimum(np.maximum(seed, self.lower), self.upper)  # np.clip, cheaper
        return self.analytic.nearest(T, q_seed)

    def _fk(self, q: np.ndarray) -> np.ndarray:
        """(4, 4) pose of the frame at ``q`` (computed with this solver's data)."""
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.frame_id].homogeneous

    def _wrap_toward(self, q: np.ndarray, q_seed: np.ndarray) -> np.ndarray:
        """``q`` with wide-range revolute joints moved by 2 pi k towards the seed, in limits."""
        if self._wrappable.size == 0:
            return q
        q = q.copy()
        for i in self._wrappable:
            k = round((q_seed[i] - q[i]) / _TWO_PI)
            while k != 0:
                candidate = q[i] + k * _TWO_PI
                if self.lower[i] <= candidate <= self.upper[i]:
                    q[i] = candidate
                    break
                k += -1 if k > 0 else 1
        return q


class _Run:
    """The state of one solve shared by its local-solver attempts."""

    def __init__(self, solver: IKSolver, residual, p_rows, r_rows, tol_p2, tol_r2, deadline):
        self.model = solver.model
        self.data = solver.data
        self.fid = solver.frame_id
        self.lower = solver.lower
        self.upper = solver.upper
        self.opt = solver._opt
        self.residual = residual
        self.p_rows = p_rows
        self.r_rows = r_rows
        self.tol_p2 = tol_p2
        self.tol_r2 = tol_r2
        self.tol_any2 = min(tol_p2, tol_r2)  # |e|^2 below it: solved
        self.tol_all2 = tol_p2 + tol_r2  # |e|^2 above it: not solved
        self.weights = solver._weights
        self.deadline = deadline
        self.best_q = np.clip(np.zeros(solver.model.nq), solver.lower, solver.upper)
        self.best_E = math.inf

    def _evaluate(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """Residual ``e`` (m,), its Jacobian (m, n) and ``|e|^2`` at ``q``: one FK + Jacobian."""
        J = pin.computeFrameJacobian(self.model, self.data, q, self.fid, _LWA)
        e, Je = self.residual(self.data.oMf[self.fid], J)
        E = e.dot(e)
        if E < self.best_E:
            self.best_E = E
            self.best_q = q.copy()
        return e, Je, E

    def restart(self, rng: np.random.Generator) -> np.ndarray:
        """A restart configuration, uniform within the limits."""
        return self.lower + (self.upper - self.lower) * rng.random(self.lower.size)

    def _solved(self, e: np.ndarray) -> bool:
        """Whether the residual meets both tolerances."""
        ep = e[self.p_rows]
        er = e[self.r_rows]
        return float(ep @ ep) <= self.tol_p2 and float(er @ er) <= self.tol_r2

    def lm(self, q: np.ndarray) -> np.ndarray | None:
        """One Levenberg-Marquardt attempt from ``q``; the solution or None."""
        # written for speed: locals for every name used in the loop, Python floats
        model, data, fid, residual = self.model, self.data, self.fid, self.residual
        frame_jacobian, oMf = pin.computeFrameJacobian, data.oMf
        lo, hi, weights = self.lower, self.upper, self.weights
        minimum, maximum, dot, equal = np.minimum, np.maximum, np.dot, np.equal
        perf_counter, deadline = time.perf_counter, self.deadline
        tol_any2, tol_all2 = self.tol_any2, self.tol_all2
        bias, ratio, window_size = _LM_BIAS, _LM_STALL_RATIO, _LM_STALL_WINDOW
        q = q.copy()
        e, Je = residual(oMf[fid], frame_jacobian(model, data, q, fid, _LWA))
        E = float(e.dot(e))
        m, n = Je.shape
        small = m <= n  # solve in the smaller of the row and column spaces
        A = np.empty((m, m) if small else (n, n))
        A_diagonal = A.ravel()[:: A.shape[0] + 1]  # a view on A's diagonal
        factorize = eigenpy.LLT(A.shape[0]).compute
        mu = _LM_MU_START
        window = [math.inf] * window_size  # |e|^2 before each of the last accepted steps
        accepted = 0
        solved = False
        for _ in range(_LM_MAX_ITERATIONS):
            if E <= tol_all2 and (E <= tol_any2 or self._solved(e)):
                solved = True
                break
            if perf_counter() >= deadline:
                break
            lam = mu * E + bias
            if small:
                JT = Je.T
                dot(Je, JT, out=A)
                A_diagonal += lam
                dq = JT @ factorize(A).solve(e)
            else:
                dot(Je.T, Je, out=A)
                A_diagonal += lam
                dq = factorize(A).solve(Je.T @ e)
            q_raw = q - dq
            q_new = minimum(q_raw, hi)
            maximum(q_new, lo, out=q_new)
            if q_new.dot(weights) != q_raw.dot(weights):
                # the step left the limits: freeze the joints it pushed out, step again
                Jf = Je * equal(q_new, q_raw)  # their columns zeroed
                if small:
                    dot(Jf, Jf.T, out=A)
                    A_diagonal += lam
                    dq = Jf.T @ factorize(A).solve(e)
                else:
                    dot(Jf.T, Jf, out=A)
                    A_diagonal += lam
                    dq = factorize(A).solve(Jf.T @ e)
                q_new = q - dq
                minimum(q_new, hi, out=q_new)
                maximum(q_new, lo, out=q_new)
            e_new, Je_new = residual(oMf[fid], frame_jacobian(model, data, q_new, fid, _LWA))
            E_new = float(e_new.dot(e_new))
            if E_new < E:
                slot = accepted % window_size
                if E_new > ratio * window[slot]:
                    q, e, E = q_new, e_new, E_new
                    break  # too little progress over the window: a restart is cheaper
                window[slot] = E
                accepted += 1
                q, e, Je, E = q_new, e_new, Je_new, E_new
                mu = max(mu * _LM_MU_DOWN, _LM_MU_MIN)
            else:
                mu *= _LM_MU_UP
                if mu > _LM_MU_MAX:
                    break
        if E < self.best_E:
            self.best_E, self.best_q = E, q
        return q if solved or self._solved(e) else None

    def slsqp(self, q: np.ndarray) -> np.ndarray | None:
        """One SLSQP attempt on ``min |e|^2 / 2`` in the bounds from ``q``; the solution or None."""
        found: list[np.ndarray] = []

        def objective(x: np.ndarray, grad: np.ndarray) -> float:
            if not np.isfinite(x).all():  # a degenerate SLSQP step: this attempt is over
                raise _Stop
            e, Je, E = self._evaluate(x)
            if self._solved(e):
                found.append(x.copy())
                raise _Stop
            if time.perf_counter() >= self.deadline:
                raise _Stop
            if grad.size:
                np.matmul(Je.T, e, out=grad)
            return 0.5 * E

        opt = self.opt
        opt.set_min_objective(objective)
        try:
            opt.optimize(np.clip(q, self.lower, self.upper))
        except (_Stop, nlopt.ForcedStop):
            pass
        except (RuntimeError, ValueError):  # NLopt's roundoff-limited/failure exits
            pass
        return found[0] if found else None


def _use_slsqp(attempt: int) -> bool:
    """Whether attempt number ``attempt`` (0 = from the seed) is an SLSQP one."""
    return attempt % _SLSQP_EVERY == _SLSQP_EVERY - 1



def solve_ik(
    model: pin.Model,
    frame: int | str,
    target: PoseTarget | np.ndarray,
    seed: np.ndarray | None = None,
    *,
    lower: np.ndarray | None = None,
    upper: np.ndarray | None = None,
    budget: float = DEFAULT_BUDGET,
    mode: Literal["first", "closest"] = "first",
    rng: np.random.Generator | int | None = None,
    max_attempts: int | None = None,
    position_tolerance: float = DEFAULT_POSITION_TOLERANCE,
    rotation_tolerance: float = DEFAULT_ROTATION_TOLERANCE,
    analytic: bool = True,
) -> IKResult:
    """Solve the inverse kinematics of one frame once (builds an :class:`IKSolver`).

    Args:
        model: Pinocchio model with ``nq == nv``.
        frame: Frame id or name.
        target: :class:`PoseTarget` or (4, 4) world pose of the frame (full pose).
        seed: (n,) start configuration (the middle of the limits by default).
        lower: (n,) lower joint limits; the model's by default.
        upper: (n,) upper joint limits; the model's by default.
        budget: Time budget (s).
        mode: ``"first"`` (first solution) or ``"closest"`` (closest to the seed
            among those found within the budget).
        rng: Generator or seed for the random restarts.
        max_attempts: Optional cap on the local-solver runs.
        position_tolerance: Success tolerance on the position error (m).
        rotation_tolerance: Success tolerance on the rotation error (rad).
        analytic: Try the closed form first where the chain admits one.

    Returns:
        The :class:`IKResult`.

    Raises:
        UnknownFrame: Unknown frame.
        InputError: Malformed limits, seed, mode, budget or tolerances.
    """
    solver = IKSolver(
        model,
        frame,
        lower,
        upper,
        position_tolerance=position_tolerance,
        rotation_tolerance=rotation_tolerance,
        analytic=analytic,
    )
    return solver.solve(target, seed, budget=budget, mode=mode, rng=rng, max_attempts=max_attempts)
