"""pink's differential IK (the ``pin-pink`` peer) driven to convergence on one frame task.

pink solves one quadratic program per step for a joint velocity that
reduces a weighted task error (its ``FrameTask``: the body-frame twist
``log(T_frame^-1 T_target)``, weighted per axis); integrating the velocity
over ``dt`` gives the next configuration. With gain 1 and ``dt = 1`` a step
is a damped Gauss-Newton step bounded by pink's configuration and velocity
limits. The driver repeats steps until the weighted error is within the
tolerance, a step limit or a time budget. Axes of zero cost are free: that
is how a plane-plane constraint (3 or 5 fixed DoF) is a frame task.
"""

from __future__ import annotations

import time
from typing import Any, NamedTuple

import numpy as np

__all__ = ["PinkResult", "PinkDriver"]


class PinkResult(NamedTuple):
    """Outcome of one driven solve.

    Attributes:
        q: (n,) the last configuration.
        converged: the weighted error reached the tolerance.
        steps: QP steps taken.
    """

    q: np.ndarray
    converged: bool
    steps: int


class PinkDriver:
    """Differential IK with pink for one frame of a robot, with an optional tool offset.

    Args:
        model: the robot's pinocchio model (copied; it is not modified).
        frame: the frame the tool is mounted on (a frame name).
        lower: (n,) joint limits pink must keep (rad or m).
        upper: (n,) upper joint limits.
        T_frame_tool: (4, 4) pose of the task frame in ``frame`` (identity: the frame itself).
        qp_solver: a QP solver name of ``qpsolvers`` (default ``daqp``).
        dt: integration step (s); the velocity limits bound a step by ``v_max dt``.
        damping: pink's Tikhonov damping of the QP.

    Raises:
        ImportError: pink (or the QP solver) is not installed.
    """

    def __init__(
        self,
        model: Any,
        frame: str,
        lower: np.ndarray,
        upper: np.ndarray,
        T_frame_tool: np.ndarray | None = None,
        *,
        qp_solver: str = "daqp",
        dt: float = 1.0,
        damping: float = 1e-12,
    ) -> None:
        import pink
        import pinocchio as pin
        import qpsolvers

        if qp_solver not in qpsolvers.available_solvers:
            raise ImportError(f"QP solver {qp_solver} not installed for pink")
        self._pink, self._pin = pink, pin
        model = pin.Model(model)
        model.lowerPositionLimit = np.asarray(lower, dtype=float)
        model.upperPositionLimit = np.asarray(upper, dtype=float)
        fid = model.getFrameId(frame)
        parent = model.frames[fid]
        T = np.eye(4) if T_frame_tool is None else np.asarray(T_frame_tool, dtype=float)
        model.addFrame(
            pin.Frame(
                "bench_task",
                parent.parentJoint,
                fid,
                parent.placement * pin.SE3(T),
                pin.FrameType.OP_FRAME,
            )
        )
        self.model, self.data = model, model.createData()
        self.frame = "bench_task"
        self.qp_solver, self.dt, self.damping = qp_solver, float(dt), float(damping)

    def solve(
        self,
        T_target: np.ndarray,
        q0: np.ndarray,
        *,
        position_cost: Any = 1.0,
        orientation_cost: Any = 1.0,
        tolerance: float = 1e-6,
        max_steps: int = 100,
        budget: float | None = None,
    ) -> PinkResult:
        """Drive pink's steps from ``q0`` until the task frame reaches ``T_target``.

        Args:
            T_target: (4, 4) target pose of the task frame in the world.
            q0: (n,) start configuration.
            position_cost: pink ``FrameTask`` position cost, a float or (3,) per body axis.
            orientation_cost: orientation cost, a float or (3,).
            tolerance: stop when every weighted error component of the position
                and of the rotation has a norm within this (m, rad).
            max_steps: step limit.
            budget: time limit (s), None for none.
        """
        pink, pin = self._pink, self._pin
        from pink.exceptions import PinkError
        from pink.tasks import FrameTask

        deadline = None if budget is None else time.perf_counter() + budget
        task = FrameTask(self.frame, position_cost=position_cost, orientation_cost=orientation_cost)
        task.set_target(pin.SE3(np.asarray(T_target, dtype=float)))
        weights = np.asarray(task.cost, dtype=float)
        configuration = pink.Configuration(self.model, self.data, np.asarray(q0, dtype=float))
        steps = 0
        while True:
            e = weights * task.compute_error(configuration)
            if np.linalg.norm(e[:3]) <= tolerance and np.linalg.norm(e[3:]) <= tolerance:
                return PinkResult(configuration.q.copy(), True, steps)
            if steps >= max_steps or (deadline is not None and time.perf_counter() > deadline):
                return PinkResult(configuration.q.copy(), False, steps)
            try:
                v = pink.solve_ik(
                    configuration, [task], self.dt, solver=self.qp_solver, damping=self.damping
                )
            except (PinkError, ValueError):
                return PinkResult(configuration.q.copy(), False, steps)
            configuration.integrate_inplace(v, self.dt)
            steps += 1
