"""`cstr bench` end to end with tiny sample counts: report files, table shapes, skip lines.

The robot suites run on small task files written here (solver time capped),
so the tests check the report's structure and figures, not the solvers' speed.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner
from robot_tasks import gripper_task

from cstr.cli.main import main
from cstr.solver.bench import peers
from cstr.solver.bench.runner import SUITES, run_bench
from cstr.solver.bench.scenarios import TABLE_4_5_FILES, TASKS_DIR, find_robot_scenarios
from cstr.solver.bench.thesis import TABLE_4_5, TABLE_4_6, TABLE_4_7
from cstr.solver.errors import InputError


def _robot_task(collision: bool = False) -> dict[str, Any]:
    """UR5 + gripper: TCP 0.1 m above the table, approach down (tests/robot_tasks.py)."""
    task = gripper_task("quaternions")
    task["solver-params"] = {"samples": 5, "max-time": 0.05}
    if collision:
        task["obstacles"] = [
            {
                "name": "ball",
                "shape": "sphere",
                "radius": 0.05,
                "transformation": [[1, 0, 0, 2.0], [0, 1, 0, 2.0], [0, 0, 1, 2.0], [0, 0, 0, 1]],
            }
        ]
        task["environment"] = [{"type": "collision", "min": 0.02}]
    return task


@pytest.fixture(scope="module")
def tasks_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("tasks")
    for name in TABLE_4_5_FILES.values():
        shutil.copy(TASKS_DIR / name, root / name)
    robots = root / "robots"
    robots.mkdir()
    (robots / "table46_plane_distance.json").write_text(json.dumps(_robot_task()))
    (robots / "table46_cup_collision.json").write_text(json.dumps(_robot_task(True)))
    (robots / "table47_tray_grasping.json").write_text(json.dumps(_robot_task()))
    (robots / "table47_extra_task.json").write_text(json.dumps(_robot_task()))
    return root


def _finite_times(row: dict[str, Any], columns: list[str]) -> None:
    for c in columns:
        cell = row[c]
        assert isinstance(cell, dict), (c, cell)
        assert cell["n"] >= 1
        for key in ("median", "p25", "p75", "p5", "p95", "mean"):
            assert math.isfinite(cell[key]) and cell[key] > 0, (c, key, cell)
        assert cell["p5"] <= cell["p25"] <= cell["median"] <= cell["p75"] <= cell["p95"]


def _report(out: Path) -> dict[str, Any]:
    assert (out / "report.md").is_file()
    return {s["suite"]: s for s in json.loads((out / "report.json").read_text())["suites"]}


def _have(*modules: str) -> bool:
    """Whether the optional peers are installed (the ``bench`` extra)."""
    import importlib.util

    return all(importlib.util.find_spec(m) is not None for m in modules)


def test_exact_and_frameworks_suites_via_the_cli(tasks_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "report"
    args = ["bench", "exact", "frameworks", "--samples", "2", "--seed", "3"]
    result = CliRunner().invoke(main, [*args, "-o", str(out), "--tasks", str(tasks_dir)])
    assert result.exit_code == 0, result.output
    suites = _report(out)
    exact = suites["exact"]
    assert [r["scenario"] for r in exact["rows"]] == [r.label for r in TABLE_4_5]
    times = ["exact cold (ms)", "exact reused (ms)", "SLSQP (ms)", "COBYLA (ms)"]
    for row in exact["rows"]:
        _finite_times(row, times)
        assert row["DoF"] is not None
    assert exact["rows"][0]["thesis exact (ms)"] == [0.05, 0.01]  # published, JSON list
    assert all(len(v["SLSQP"]["times_ms"]) == 2 for v in exact["raw"].values())
    frameworks = suites["frameworks"]
    ours = {r["framework"]: r for r in frameworks["rows"] if "thesis only" not in r["framework"]}
    if _have("pink", "qpsolvers", "daqp"):  # the bench extra: pink is a column
        assert len(ours) == 6 and any(k.startswith("pink") for k in ours)
    else:  # without it, a skip line says how to get it
        assert len(ours) == 5
        assert any("pip install .[bench]" in line for line in frameworks["skipped"])
    for row in ours.values():
        _finite_times(row, ["1 constraint (ms)", "2 constraints (ms)"])
        for word in ("1 constraint", "2 constraints"):
            assert 0 <= row[f"{word}: max error"] < 1e-3
    assert ours["Exact"]["1 constraint: solved %"] == 100.0
    md = (out / "report.md").read_text()
    assert "## Table 4.5" in md and "## Table 4.8" in md and "shared 2-core machine" in md
    assert "| A. Plane Distance |" in md and "nproc" in md and "Seed 3" in md
    if _have("matplotlib"):
        assert (out / "exact_runtimes.png").stat().st_size > 1000
        assert (out / "frameworks_runtimes.png").is_file()
    else:
        assert not list(out.glob("*.png")) and "matplotlib not installed" in md


def test_robot_suites_and_missing_scenario_files(tasks_dir: Path, tmp_path: Path) -> None:
    reports, meta = run_bench(
        ["environment", "convergence"], tmp_path, samples=2, seed=1, tasks_dir=tasks_dir
    )
    suites = _report(tmp_path)
    env = suites["environment"]
    labels = [r["scenario"] for r in env["rows"]]
    assert labels == [
        "Plane Distance",
        "Cup + Collision",
        "Cup + Collision: obstacle far",
        "Cup + Collision: collision active",
    ]
    for row in env["rows"][:3]:
        _finite_times(row, ["COBYLA (ms)", "SLSQP (ms)", "hybrid (ms)"])
    assert env["rows"][3]["SLSQP (ms)"]["n"] == 0  # the ball is 3 m away: never active
    # every thesis row without a file is a skip line naming the file it looked for
    assert len(env["skipped"]) == len(TABLE_4_6) - 2
    assert any("table46_cylinder_grasp.json" in s for s in env["skipped"])
    conv = suites["convergence"]
    rows = {(r["scenario"], r["framework"]): r for r in conv["rows"]}
    assert set(rows) >= {("Tray grasping", "iterative"), ("Tray grasping", "hybrid")}
    # the Table 4.6 file stands in, named in the row
    assert ("Plane distance (table46_plane_distance.json)", "hybrid") in rows
    assert ("extra_task", "hybrid") in rows  # a file without a thesis row is a row of its own
    for row in rows.values():
        assert 0 <= row["convergence (%)"] <= 100 and row["n"] == 2
        assert math.isfinite(row["mean (ms)"])
    assert rows[("Tray grasping", "hybrid")]["thesis convergence (%)"] == 100.0
    assert len(conv["skipped"]) == len(TABLE_4_7) - 2
    assert (tmp_path / "convergence.png").is_file() == _have("matplotlib")
    assert meta["samples"] == {"environment": 2, "convergence": 2}


def test_parallel_suites_match_serial_and_state_the_limits(tasks_dir: Path, tmp_path: Path) -> None:
    def rows(reports: list[dict[str, Any]]) -> list[list[tuple[Any, ...]]]:
        return [
            [(r.get("scenario"), r.get("framework"), r.get("convergence (%)")) for r in rep["rows"]]
            for rep in reports
        ]

    names = ["convergence", "frameworks"]
    serial, _ = run_bench(names, tmp_path / "serial", samples=1, seed=2, tasks_dir=tasks_dir)
    parallel, meta = run_bench(
        names,
        tmp_path / "parallel",
        samples=1,
        seed=2,
        tasks_dir=tasks_dir,
        jobs=2,
        solve_max_time=0.5,
    )
    # same suites in the asked order, same rows and (seeded) convergence outcomes
    assert [r["suite"] for r in parallel] == names
    assert rows(parallel) == rows(serial)  # convergence ran in 2 parts, merged
    assert parallel[0]["skipped"] == serial[0]["skipped"]
    assert meta["jobs"] == 2 and meta["solve_max_time"] == 0.5
    assert set(meta["seconds"]) == set(names)
    md = (tmp_path / "parallel" / "report.md").read_text()
    assert "limited to 0.5 s" in md and "2 processes side by side" in md
    with pytest.raises(InputError, match="--jobs"):
        run_bench(names, tmp_path / "bad", samples=1, jobs=0)
    with pytest.raises(InputError, match="--solve-max-time"):
        run_bench(names, tmp_path / "bad", samples=1, solve_max_time=0.0)


def test_missing_peers_are_skip_lines(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    real = peers.import_peer

    def fake(name: str):
        if name in ("pink", "pytracik", "matplotlib"):
            raise ImportError(name)
        return real(name)

    monkeypatch.setattr(peers, "import_peer", fake)
    monkeypatch.setattr("cstr.solver.bench.ik_suite.ROBOTS", ("ur5",))
    reports, meta = run_bench(["frameworks", "ik"], tmp_path, samples=2)
    frameworks, ik = reports
    assert "pink not installed: pip install .[bench]" in frameworks["skipped"]
    assert not any(r["framework"].startswith("pink") for r in frameworks["rows"])
    assert "pytracik not installed: pip install .[bench]" in ik["skipped"]
    # the UR5 has a closed form: cstr (closed form first) and the numerical solver alone
    assert [r["solver"] for r in ik["rows"]] == ["cstr", "cstr, numerical only"]
    assert all(0 <= r["success (%)"] <= 100 for r in ik["rows"])
    assert "matplotlib not installed: pip install .[bench] (no plots)" in meta["skipped"]
    assert not list(tmp_path.glob("*.png"))
    assert "pink not installed" in (tmp_path / "report.md").read_text()


def test_ik_suite_beside_tracik_and_pink(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    if peers.missing("pytracik", "pink", "daqp"):
        pytest.skip("bench extra not installed")
    monkeypatch.setattr("cstr.solver.bench.ik_suite.ROBOTS", ("panda",))
    (report,), _ = run_bench(["ik"], tmp_path, samples=3, seed=2)
    # the Panda is not SRS: no closed form, so no separate numerical row
    assert [r["solver"] for r in report["rows"]] == ["cstr", "TRAC-IK", "pink"]
    for row in report["rows"]:
        assert row["robot"] == "panda" and row["DoF"] == 7
        assert 0 <= row["success (%)"] <= 100
        assert math.isfinite(row["median (ms)"]) and row["median (ms)"] <= row["p95 (ms)"]
    assert len(report["raw"]["panda"]["pink"]["times_ms"]) == 3


def test_unknown_suite_exits_2_listing_the_suites() -> None:
    result = CliRunner().invoke(main, ["bench", "nosuchsuite"])
    assert result.exit_code == 2
    for name in SUITES:
        assert name in result.output


def test_max_time_per_suite_on_the_command_line(tmp_path: Path) -> None:
    out = tmp_path / "r"
    args = ["bench", "frameworks", "--samples", "1", "-o", str(out)]
    result = CliRunner().invoke(main, [*args, "--max-time", "frameworks=30", "--max-time", "5"])
    assert result.exit_code == 0, result.output
    meta = json.loads((out / "report.json").read_text())["meta"]
    assert meta["max_seconds"]["frameworks"] == 30.0 and meta["max_seconds"]["exact"] == 5.0
    assert "30 s (frameworks)" in (out / "report.md").read_text()
    for bad in ("nosuite=3", "exact=soon", "-1"):
        result = CliRunner().invoke(main, [*args, "--max-time", bad])
        assert result.exit_code == 2 and "--max-time" in result.output, (bad, result.output)


def test_scenario_files_match_thesis_rows(tmp_path: Path) -> None:
    robots = tmp_path / "robots"
    robots.mkdir()
    for name in ("table47_cup_grasping_iiwa14", "table47_tray_grasp", "table47_other"):
        (robots / f"{name}.json").write_text("{}")
    scenarios, skipped = find_robot_scenarios("4.7", tmp_path)
    found = {s.label: s.path.name for s in scenarios}
    assert found == {
        "Cup grasping (LWR)": "table47_cup_grasping_iiwa14.json",
        "Tray grasping": "table47_tray_grasp.json",
        "other": "table47_other.json",
    }
    assert len(skipped) == 3


def test_environment_tracking_runs_start_from_each_solvers_previous_solution() -> None:
    """A scenario whose obstacle has a timeline is a tracking run (Section 4.7.2.1)."""
    import numpy as np

    from cstr.solver.bench import robot_suites
    from cstr.solver.robot.hybrid import solve as solve_hybrid

    scenarios = find_robot_scenarios("4.6")[0]
    scenario = next(s for s in scenarios if s.path.name == "table46_cylinder_collision.json")
    seen: list[tuple[np.ndarray, np.ndarray, str]] = []

    def recording(cp: Any, seed: int) -> Any:
        solution = solve_hybrid(cp, seed_value=seed)
        seen.append((np.array(cp.start), robot_suites._configuration(solution), solution.status))
        return solution

    result = robot_suites._run_scenario(
        scenario, {"hybrid": recording}, 4, 0, None, lambda: None, 0.1, tracking=True
    )
    assert result["tracking"] is True
    # warm-up + 4 timed samples, each from the solution of the one before
    assert len(seen) == 5 and all(status == "solved" for _, _, status in seen)
    for (_, q_before, _), (start, _, _) in zip(seen[:-1], seen[1:], strict=True):
        assert np.array_equal(start, q_before)
    slack = result["solvers"]["hybrid"]["collision_slack_m"]
    assert len(slack) == 4 and min(slack) >= -1e-6  # the 30 mm clearance holds along the path
    plain = next(s for s in scenarios if s.path.name == "table46_plane_distance.json")
    assert (
        robot_suites._run_scenario(
            plain, {"hybrid": recording}, 1, 0, None, lambda: None, 0.1, tracking=True
        )["tracking"]
        is False
    )  # no timeline: random starts


def test_sample_blocks_partition_the_starts_warmup_first() -> None:
    from cstr.solver.bench.stats import sample_blocks

    counted: list[int] = []
    blocks = list(sample_blocks(60, 3, None, lambda: counted.append(1), size=25))
    assert blocks[0] == [0, 1, 2]  # the warm-up alone, not counted
    assert [k for b in blocks for k in b] == list(range(60))
    assert [len(b) for b in blocks[1:]] == [25, 25, 7] and len(counted) == 57
    # a spent time budget lets no further block start
    assert list(sample_blocks(60, 3, 0.0, None, size=25)) == [[0, 1, 2]]


@pytest.mark.parametrize("table, tracking", [("4.6", True), ("4.7", False)])
@pytest.mark.parametrize("count", [2, 3])
def test_parts_partition_the_scenarios_with_balanced_work(
    table: str, tracking: bool, count: int
) -> None:
    from cstr.solver.bench import robot_suites

    scenarios, _ = find_robot_scenarios(table)
    parts = [robot_suites._part(scenarios, i, count, tracking) for i in range(count)]
    labels = [s.label for p in parts for s in p]
    assert sorted(labels) == sorted(s.label for s in scenarios)  # each scenario once
    for p in parts:  # table order within a part
        assert [s.label for s in p] == [s.label for s in scenarios if s in p]
    weight = {s.label: robot_suites._weight(s, tracking) for s in scenarios}
    work = [sum(weight[s.label] for s in p) for p in parts]
    # longest-first greedy: no part exceeds the mean by more than the heaviest scenario
    assert max(work) <= sum(work) / count + max(weight.values()) + 1e-9


def test_report_states_the_runs_notes_and_each_table(tmp_path: Path) -> None:
    from cstr.solver.bench.machine import machine_info
    from cstr.solver.bench.report import write_markdown

    report = {
        "suite": "exact",
        "table": "Table 4.5",
        "title": "t",
        "columns": ["scenario", "ms"],
        "rows": [{"scenario": "A", "ms": 0.5}],
        "notes": ["a table note"],
    }
    meta = {
        "seed": 3,
        "samples": {"exact": 7},
        "seconds": {"exact": 1.0},
        "machine": machine_info(),
        "notes": ["the exact suite ran alone"],
    }
    text = write_markdown(tmp_path / "report.md", [report], meta).read_text()
    assert "- the exact suite ran alone" in text and "- a table note" in text
    assert "| A | 0.500 |" in text and "Seed 3; samples per suite: exact 7" in text
