"""IK benchmark of issue 5: cstr's solver beside TRAC-IK, printed as a table (and JSON).

Usage::

    .venv/bin/python benchmarks/ik_vs_tracik.py [--samples 10000] [--seed 0]
        [--budget 0.005] [--robots ur5,panda,iiwa14] [--json FILE]

It calls :func:`cstr.solver.robot.ik_bench.run_ik_benchmark` (see it for the
protocol); TRAC-IK comes from ``pytracik`` (the ``bench`` extra) and is skipped
with a message when missing.
"""

from __future__ import annotations

import argparse
import json
import sys

from cstr.solver.robot.ik_bench import run_ik_benchmark


def _row(name: str, solver: str, entry: dict) -> str:
    if "skipped" in entry:
        return f"{name:8s} {solver:8s} skipped: {entry['skipped']}"
    return (
        f"{name:8s} {solver:8s} {100 * entry['success_rate']:8.2f}% "
        f"{entry['median_ms']:9.3f} {entry['p95_ms']:9.3f} {entry['mean_ms']:9.3f}"
    )


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print one row per robot and solver."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=10_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--budget", type=float, default=0.005)
    parser.add_argument("--robots", default="ur5,panda,iiwa14")
    parser.add_argument("--json", dest="json_file", default=None)
    args = parser.parse_args(argv)
    report = run_ik_benchmark(
        args.robots.split(","), samples=args.samples, seed=args.seed, budget=args.budget
    )
    print(f"{args.samples} poses per robot, seed {args.seed}, budget {args.budget * 1e3:g} ms")
    print(
        f"{'robot':8s} {'solver':8s} {'success':>9s} {'median ms':>9s} {'p95 ms':>9s} "
        f"{'mean ms':>9s}"
    )
    for name, entry in report["robots"].items():
        for key, label in (("cstr", "cstr"), ("cstr_numerical", "cstr-num")):
            if key in entry:
                ours = entry[key]
                starved = ours["failures_starved"]
                print(_row(name, label, ours) + f"   ({starved} failures starved of CPU)")
        if "tracik" in entry:
            print(_row(name, "trac-ik", entry["tracik"]))
    if args.json_file:
        with open(args.json_file, "w") as f:
            json.dump(report, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
