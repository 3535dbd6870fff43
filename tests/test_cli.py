"""End-to-end behaviour of the ``cstr`` command: exit codes, messages, result files."""

from __future__ import annotations

import importlib.metadata
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner, Result

from cstr.cli import writers
from cstr.cli.main import main
from cstr.schemas.export import render_schema
from cstr.schemas.result import Result as ResultModel

DATA = Path(__file__).parent / "data"


def plane(pose_index: int, z: float, normal: list[float]) -> dict[str, Any]:
    return {"poseIndex": pose_index, "point": [0, 0, z], "normal": normal}


def planes_task() -> dict[str, Any]:
    """Object 1's bottom face touches object 0's top face: solvable, 3 DoF left."""
    return {
        "fixedPoseId": 0,
        "objectPoses": [
            {"id": 0, "name": "table"},
            {
                "id": 1,
                "name": "box",
                "transformation": [[1, 0, 0, 0.1], [0, 1, 0, 0], [0, 0, 1, 0.5], [0, 0, 0, 1]],
            },
        ],
        "constraints": [
            {
                "geometries": "plane_plane",
                "type": "coincident",
                "name": "on table",
                "fixed": plane(0, 0.0, [0, 0, 1]),
                "constrained": plane(1, 0.0, [0, 0, -1]),
            }
        ],
    }


def inconsistent_task() -> dict[str, Any]:
    """The same face must touch two parallel planes 1 m apart: no solution."""
    task = planes_task()
    task["constraints"].append(
        {
            "geometries": "plane_plane",
            "type": "coincident",
            "name": "on shelf",
            "fixed": plane(0, 1.0, [0, 0, 1]),
            "constrained": plane(1, 0.0, [0, 0, -1]),
        }
    )
    return task


def write_task(folder: Path, data: Any, name: str = "task.json") -> Path:
    path = folder / name
    path.write_text(json.dumps(data, indent=1), encoding="utf-8")
    return path


def run(*args: str | Path) -> Result:
    return CliRunner().invoke(main, [str(a) for a in args])


def no_traceback(result: Result) -> None:
    assert "Traceback" not in result.stdout
    assert "Traceback" not in result.stderr


def load_result(path: Path) -> dict[str, Any]:
    data = json.loads(path.read_text(encoding="utf-8"))
    ResultModel.model_validate(data)
    return data


# --- global flags ----------------------------------------------------------------------------


def test_version() -> None:
    result = run("--version")
    assert result.exit_code == 0
    assert result.stdout.strip() == f"cstr, version {importlib.metadata.version('cstr')}"


def test_help_lists_every_subcommand() -> None:
    result = run("--help")
    assert result.exit_code == 0
    for command in ("solve", "validate", "schema"):
        assert command in result.stdout


def test_help_does_not_import_heavy_libraries() -> None:
    code = (
        "import sys\n"
        "from cstr.cli.main import main\n"
        "try:\n"
        "    main(['--help'])\n"
        "except SystemExit:\n"
        "    pass\n"
        "heavy = ['open3d', 'pinocchio', 'coal', 'ompl', 'nlopt', 'trimesh', 'numpy', 'scipy',\n"
        "         'pydantic', 'rich']\n"
        "print('loaded:' + ','.join(m for m in heavy if m in sys.modules))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    assert out.strip().splitlines()[-1] == "loaded:"


def test_unknown_subcommand_is_a_usage_error() -> None:
    result = run("solv")
    assert result.exit_code == 2
    assert "No such command 'solv'" in result.stderr


# --- validate --------------------------------------------------------------------------------


def test_validate_valid_task(tmp_path: Path) -> None:
    result = run("validate", write_task(tmp_path, inconsistent_task()))
    assert result.exit_code == 0, result.output
    assert result.stdout.strip() == "valid: 2 objects, 2 constraints"


def test_validate_invalid_task_names_file_path_and_expectation(tmp_path: Path) -> None:
    data = planes_task()
    data["constraints"][0]["fixed"]["normal"] = [0, 0]
    data["constraints"][0]["geometries"] = "plane_plane"
    data["objectPoses"][1]["transformation"][3] = [0, 0, 0, 2]
    path = write_task(tmp_path, data)
    result = run("validate", path)
    assert result.exit_code == 2
    assert result.stdout == ""
    assert f"error: {path}: invalid task file" in result.stderr
    assert "constraints[0].fixed.normal: expected 3 finite numbers" in result.stderr
    assert "objectPoses[1].transformation: the last row of a pose must be" in result.stderr
    no_traceback(result)


def test_validate_missing_file(tmp_path: Path) -> None:
    result = run("validate", tmp_path / "none.json")
    assert result.exit_code == 2
    assert "file not found" in result.stderr
    no_traceback(result)


def test_validate_warns_about_missing_mesh(tmp_path: Path) -> None:
    shutil.copy(DATA / "thesis_listings.json", tmp_path / "listings.json")
    result = run("validate", tmp_path / "listings.json")
    assert result.exit_code == 0
    assert "objectPoses[0].file: mesh file 'mechanical-tree.wrl' not found" in result.stderr


def test_outside_mesh_needs_the_flag(tmp_path: Path) -> None:
    (tmp_path / "mesh.stl").write_text("solid m\nendsolid m\n")
    folder = tmp_path / "tasks"
    folder.mkdir()
    data = planes_task()
    data["objectPoses"][0]["file"] = "../mesh.stl"
    path = write_task(folder, data)
    refused = run("validate", path)
    assert refused.exit_code == 2
    assert "--allow-outside-files" in refused.stderr
    assert run("validate", "--allow-outside-files", path).exit_code == 0
    assert run("solve", "--allow-outside-files", path).exit_code == 0


# --- solve: exit 0 ---------------------------------------------------------------------------


def test_solve_writes_a_valid_result_file(tmp_path: Path) -> None:
    task = write_task(tmp_path, planes_task())
    out = tmp_path / "result.json"
    result = run("solve", task, "-o", out)
    assert result.exit_code == 0, result.output
    no_traceback(result)
    data = load_result(out)
    assert data["status"] == "solved"
    assert data["solver"] == "exact"
    assert data["task"] == str(task)
    table, box = data["objects"]
    assert (table["id"], table["fixed"], box["fixed"]) == (0, True, False)
    assert table["transformation"] == [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
    assert "nullspace" not in table
    assert box["transformation"][2][3] == pytest.approx(0.0, abs=1e-9)  # face on the table
    assert box["nullspace"]["dof"] == 3  # slide in the plane, turn about its normal
    assert data["nullspace"]["dof"] == 3
    assert [(c["index"], c["name"], c["satisfied"]) for c in data["constraints"]] == [
        (0, "on table", True)
    ]
    # The summary on stdout names objects, manifolds and constraints.
    for text in ("status: solved", "table", "box", "on table", "yes"):
        assert text in result.stdout


def test_solve_json_to_stdout_matches_the_file(tmp_path: Path) -> None:
    task = write_task(tmp_path, planes_task())
    out = tmp_path / "result.json"
    result = run("solve", task, "--json", "-o", out)
    assert result.exit_code == 0, result.output
    printed = json.loads(result.stdout)  # nothing but the JSON on stdout
    ResultModel.model_validate(printed)
    assert printed == load_result(out)


def test_solve_several_outputs(tmp_path: Path) -> None:
    task = write_task(tmp_path, planes_task())
    result = run("solve", task, "-o", tmp_path / "a.json", "-o", tmp_path / "b.json")
    assert result.exit_code == 0, result.output
    assert load_result(tmp_path / "a.json") == load_result(tmp_path / "b.json")


def test_solver_option_overrides_the_task(tmp_path: Path) -> None:
    data = planes_task()
    data["solver"] = "hybrid"
    result = run("solve", write_task(tmp_path, data), "--solver", "exact", "--json")
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["solver"] == "exact"


def test_solve_leaves_the_input_untouched(tmp_path: Path) -> None:
    task = write_task(tmp_path, planes_task())
    before = task.read_bytes()
    assert run("solve", task, "-o", tmp_path / "r.json").exit_code == 0
    assert task.read_bytes() == before
    refused = run("solve", task, "-o", task)
    assert refused.exit_code == 2
    assert "is an input file" in refused.stderr
    assert task.read_bytes() == before


# --- solve: exit 1 ---------------------------------------------------------------------------


def test_inconsistent_task_exits_1_and_records_why(tmp_path: Path) -> None:
    task = write_task(tmp_path, inconsistent_task())
    out = tmp_path / "result.json"
    result = run("solve", task, "-o", out)
    assert result.exit_code == 1, result.output
    no_traceback(result)
    assert "no solution (inconsistent)" in result.stderr
    assert "on table" in result.stderr and "on shelf" in result.stderr
    data = load_result(out)
    assert data["status"] == "inconsistent"
    assert "on table" in data["message"] and "on shelf" in data["message"]


def test_inconsistent_task_json_output(tmp_path: Path) -> None:
    result = run("solve", write_task(tmp_path, inconsistent_task()), "--json")
    assert result.exit_code == 1
    assert json.loads(result.stdout)["status"] == "inconsistent"


# --- solve: exit 2 ---------------------------------------------------------------------------


def test_invalid_task_exits_2_without_writing(tmp_path: Path) -> None:
    data = planes_task()
    data["constraints"][0]["fixed"]["direction"] = [0, 0, 1]
    out = tmp_path / "result.json"
    result = run("solve", write_task(tmp_path, data), "-o", out)
    assert result.exit_code == 2
    assert "constraints[0].fixed.direction: unknown key 'direction' for a plane" in result.stderr
    assert not out.exists()
    no_traceback(result)


def test_not_json_exits_2(tmp_path: Path) -> None:
    path = tmp_path / "task.json"
    path.write_text("{'solver': 'exact'}")
    result = run("solve", path)
    assert result.exit_code == 2
    assert "not valid JSON" in result.stderr and "line 1, column 2" in result.stderr
    no_traceback(result)


def test_unknown_output_extension_exits_2_naming_supported_ones(tmp_path: Path) -> None:
    result = run("solve", write_task(tmp_path, planes_task()), "-o", tmp_path / "r.yaml")
    assert result.exit_code == 2
    assert "unsupported extension '.yaml'" in result.stderr
    assert "supported: .json" in result.stderr
    assert not (tmp_path / "r.yaml").exists()


def test_output_into_missing_folder_exits_2(tmp_path: Path) -> None:
    result = run("solve", write_task(tmp_path, planes_task()), "-o", tmp_path / "no" / "r.json")
    assert result.exit_code == 2
    assert "does not exist" in result.stderr


def test_bad_option_values_exit_2(tmp_path: Path) -> None:
    task = write_task(tmp_path, planes_task())
    assert run("solve", task, "--solver", "fast").exit_code == 2
    assert run("solve", task, "--seed", "many").exit_code == 2
    assert run("solve").exit_code == 2


# --- atomic writes and unexpected errors ----------------------------------------------------


def test_failed_write_leaves_the_old_result_untouched(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    task = write_task(tmp_path, planes_task())
    out = tmp_path / "result.json"
    out.write_text('{"old": true}\n')

    def fail_midway(result: Any, stream: Any) -> None:
        stream.write(b'{"status": "sol')
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(writers, "dump_json", fail_midway)
    result = run("solve", task, "-o", out)
    assert result.exit_code == 2
    assert f"cannot write '{out}': No space left on device" in result.stderr
    assert out.read_text() == '{"old": true}\n'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result.json", "task.json"]
    no_traceback(result)


def test_written_file_replaces_the_old_one_whole(tmp_path: Path) -> None:
    task = write_task(tmp_path, planes_task())
    out = tmp_path / "result.json"
    out.write_text("x" * 100_000)
    assert run("solve", task, "-o", out).exit_code == 0
    assert load_result(out)["status"] == "solved"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result.json", "task.json"]


def test_unexpected_error_is_one_line_with_exit_3(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import cstr.solver.api

    def broken(*args: Any, **kwargs: Any) -> None:
        raise RuntimeError("boom\nsecond line")

    monkeypatch.setattr(cstr.solver.api, "solve_task", broken)
    task = write_task(tmp_path, planes_task())
    result = run("solve", task)
    assert result.exit_code == 3
    assert result.stderr == (
        "internal error: RuntimeError: boom (run with --debug for the traceback)\n"
    )
    debug = run("--debug", "solve", task)
    assert debug.exit_code == 3
    assert "Traceback (most recent call last)" in debug.stderr
    assert "RuntimeError: boom" in debug.stderr


# --- schema ----------------------------------------------------------------------------------


@pytest.mark.parametrize(("args", "kind"), [((), "task"), (("--result",), "result")])
def test_schema_prints_the_committed_schema(args: tuple[str, ...], kind: str) -> None:
    result = run("schema", *args)
    assert result.exit_code == 0
    assert result.stdout == render_schema(kind)  # type: ignore[arg-type]
    assert json.loads(result.stdout)["title"] == f"cstr {kind} file"


# --- the installed console script ------------------------------------------------------------


def test_installed_cstr_solves_the_thesis_listings(tmp_path: Path) -> None:
    script = Path(sys.executable).with_name("cstr")
    assert script.exists(), "cstr console script not installed (pip install -e .)"
    shutil.copy(DATA / "thesis_listings.json", tmp_path / "listings.json")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run(
        [str(script), "solve", "listings.json", "-o", "result.json"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    data = load_result(tmp_path / "result.json")
    assert data["task"] == "listings.json"
    assert [o["fixed"] for o in data["objects"]] == [False, True]
    assert all(c["satisfied"] for c in data["constraints"])


# --- the summary -----------------------------------------------------------------------------


def test_summary_shows_rotation_as_axis_angle_and_names_literally(tmp_path: Path) -> None:
    from cstr.cli.render import format_rotation, format_translation

    quarter_turn_z = [[0, -1, 0, 0.5], [1, 0, 0, 0], [0, 0, 1, -0.25], [0, 0, 0, 1]]
    assert format_rotation(quarter_turn_z) == "90° about [0, 0, 1]"
    assert format_translation(quarter_turn_z) == "0.5, 0, -0.25"
    data = planes_task()
    data["objectPoses"][1]["name"] = "[bold]box[/bold]"
    result = run("solve", write_task(tmp_path, data))
    assert result.exit_code == 0, result.output
    assert "[bold]box[/bold]" in result.stdout
    assert "1 DoF" not in result.stdout and "3 DoF: " in result.stdout


def test_result_json_keeps_matrix_rows_on_one_line() -> None:
    value = {"a": [[1.0, 0.0], [0.5, -2.0]], "b": {"c": [], "d": {}}, "e": "ü", "f": [{"g": None}]}
    text = writers.format_json(value)
    assert json.loads(text) == value
    assert "\n    [1.0, 0.0],\n    [0.5, -2.0]\n" in text
    with pytest.raises(ValueError):
        writers.format_json({"residual": float("nan")})


