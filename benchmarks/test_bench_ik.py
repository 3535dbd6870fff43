"""IK speed (issue 5, "Performance"): one solve per round on random reachable poses.

Run with ``make bench`` (``pytest benchmarks --benchmark-only``). Each round
solves the next of 500 FK poses of random configurations (seeded) from a
random seed configuration, 5 ms budget, mode ``first``; ``extra_info`` holds
the success rate over the rounds run. The full comparison with TRAC-IK on
10,000 poses per robot is ``benchmarks/ik_vs_tracik.py``
(:func:`cstr.solver.robot.ik_bench.run_ik_benchmark`). Target of the issue:
success >= 99.5 % and median <= 1 ms. Figures go in the closing notes, not in
assertions.
"""

from __future__ import annotations

import itertools

import numpy as np
import pinocchio as pin
import pytest

from cstr.solver.robot.ik import IKSolver
from cstr.solver.robot.model import load_robot


@pytest.mark.parametrize("name", ["ur5", "panda", "iiwa14"])
def test_bench_ik(benchmark, name):
    robot = load_robot(name)
    frame = robot.flanges[0]
    rng = np.random.default_rng(0)
    data = robot.model.createData()
    fid = robot.model.getFrameId(frame)
    cases = []
    for q in robot.random_configuration(rng, 500):
        pin.framesForwardKinematics(robot.model, data, q)
        cases.append((data.oMf[fid].homogeneous.copy(), robot.random_configuration(rng)))
    solver = IKSolver(robot.model, frame, robot.lower, robot.upper)
    restarts = np.random.default_rng(1)
    stream = itertools.cycle(cases)
    outcomes = []

    def one():
        T, seed = next(stream)
        outcomes.append(solver.solve(T, seed, rng=restarts).success)

    benchmark(one)
    benchmark.extra_info["success_rate"] = float(np.mean(outcomes))
