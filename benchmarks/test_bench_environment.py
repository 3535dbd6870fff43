"""Cost of the robot/environment terms (Table 2.6) at a new configuration, on the Panda.

Each benchmark evaluates one term's value and Jacobian (or an objective's
value and gradient) at a configuration the shared kinematics cache has not
seen, so it includes one forward kinematics. Run with
``pytest benchmarks/test_bench_environment.py --benchmark-only``; figures go in
the closing notes, not in assertions.
"""

from __future__ import annotations

import numpy as np
import pytest

from cstr.solver.robot.environment import (
    BoxZone,
    CartesianVelocityLimit,
    ClosestConfiguration,
    JointVelocityLimits,
    Kinematics,
    ManipulabilityObjective,
    SmallestCartesianMotion,
    WholeBodyZones,
    body_origins,
)
from cstr.solver.robot.model import load_robot

TOOL = "panda_hand_tcp"


def _terms(kin: Kinematics, q0: np.ndarray) -> dict[str, object]:
    zone = BoxZone(np.eye(4), [0.5, 0.5, 0.5], 0.25)
    return {
        "joint_velocity": JointVelocityLimits(kin, q0, 0.01),
        "cartesian_velocity": CartesianVelocityLimit(kin, TOOL, q0, 0.01, linear=1.0, angular=1.0),
        "zones(body origins)": WholeBodyZones(kin, body_origins(kin), [zone], 1.0, q0, 0.01),
        "manipulability": ManipulabilityObjective(kin, TOOL, form="log"),
        "closest": ClosestConfiguration(q0),
        "smallest_motion": SmallestCartesianMotion(
            kin, TOOL, kin.pose(q0, kin.frame_id(TOOL)), rotation_weight=0.1
        ),
    }


@pytest.mark.parametrize(
    "name",
    [
        "fk_only",
        "joint_velocity",
        "cartesian_velocity",
        "zones(body origins)",
        "manipulability",
        "closest",
        "smallest_motion",
    ],
)
def test_term_cost(benchmark, name: str) -> None:
    robot = load_robot("panda")
    kin = Kinematics(robot.model)
    rng = np.random.default_rng(0)
    q0 = robot.random_configuration(rng)
    term = None if name == "fk_only" else _terms(kin, q0)[name]
    qs = q0 + rng.normal(scale=1e-3, size=(1024, kin.n))
    state = {"k": 0}

    def run() -> None:
        q = qs[state["k"] % len(qs)]
        state["k"] += 1
        if term is None:
            kin.update(q)
        elif hasattr(term, "jacobian"):
            term.value(q)
            term.jacobian(q)
        else:
            term.value(q)
            term.gradient(q)

    benchmark(run)
