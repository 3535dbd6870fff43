"""Tools: files load, features follow their parameters, errors name what is valid, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from cstr.cli.main import main
from cstr.robots import TOOLS_DIR
from cstr.solver.catalogue import FEATURE_KEYS
from cstr.solver.errors import InputError, UnknownFeature, UnknownFrame, UnknownTool
from cstr.solver.geometry.features import Feature
from cstr.solver.robot.tool import SHAPE_DIMS, Tool, load_tool, tool_names, tool_parameters

EXPECTED = {
    "parallel_gripper": {
        "tcp": "point",
        "tcp_frame": "frame",
        "approach": "line",
        "closing": "line",
        "left_finger": "plane",
        "right_finger": "plane",
    },
    "welding_torch": {"tip": "point", "axis": "line", "tip_frame": "frame"},
    "nail_gun": {"tip": "point", "contact": "plane", "nail_axis": "line"},
    "saw": {"cutting_line": "line", "blade_plane": "plane", "blade": "circle"},
}


def test_every_tool_file_is_listed() -> None:
    assert tool_names() == tuple(sorted(EXPECTED))
    for name in tool_names():
        assert json.loads((TOOLS_DIR / f"{name}.json").read_text())["name"] == name


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_tool_loads_its_features_and_shapes(name: str) -> None:
    tool = load_tool(name)
    assert isinstance(tool, Tool) and tool.name == name
    assert {k: f.kind for k, f in tool.features.items()} == EXPECTED[name]
    for key, f in tool.features.items():
        assert isinstance(f, Feature) and f.kind in FEATURE_KEYS
        assert tool.feature(key) is f
        assert tool.feature_descriptions[key]
        if f.axis is not None:
            assert np.linalg.norm(f.axis) == pytest.approx(1.0)
    T = tool.T_flange_tool
    np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-12)
    assert tool.collision_shapes
    for shape in tool.collision_shapes:
        kind, dims, T_tool_shape = shape  # a plain triple, too
        assert kind in SHAPE_DIMS and all(d > 0 for d in dims)
        assert len(dims) == (3 if kind == "box" else len(SHAPE_DIMS[kind]))
        assert T_tool_shape.shape == (4, 4)
    assert dict(tool.parameters) == {k: p.default for k, p in tool_parameters(name).items()}


def test_gripper_parameters_move_the_finger_planes() -> None:
    default = load_tool("parallel_gripper")
    assert default.parameters == {"finger_length": 0.05, "opening_width": 0.08}
    tool = load_tool("parallel_gripper", {"opening_width": 0.03, "finger_length": 0.12})
    left, right = tool.feature("left_finger"), tool.feature("right_finger")
    # the pads face each other, opening_width apart along the closing axis (tool y)
    np.testing.assert_allclose(left.axis, [0, -1, 0])
    np.testing.assert_allclose(right.axis, [0, 1, 0])
    assert (left.point - right.point) @ tool.feature("closing").axis == pytest.approx(0.03)
    # TCP and pads sit halfway along the fingers, beyond the 70 mm palm
    for key in ("tcp", "left_finger", "right_finger", "approach", "closing"):
        assert tool.feature(key).point[2] == pytest.approx(0.07 + 0.12 / 2)
    np.testing.assert_allclose(tool.feature("tcp_frame").pose[:3, 3], [0, 0, 0.13])
    # the finger boxes follow too: their inner faces are the pads
    fingers = tool.collision_shapes[1:]
    for shape, pad in zip(fingers, (left, right), strict=True):
        assert shape.dims[2] == pytest.approx(0.12)
        inner = shape.T_tool_shape[1, 3] - np.sign(shape.T_tool_shape[1, 3]) * shape.dims[1] / 2
        assert inner == pytest.approx(pad.point[1])
    # the default tool is unchanged by loading another
    assert default.feature("left_finger").point[1] == pytest.approx(0.04)


def test_other_parameters_move_their_features() -> None:
    tip = load_tool("welding_torch", {"stickout": 0.0}).feature("tip").point
    np.testing.assert_allclose(
        load_tool("welding_torch", {"stickout": 0.02}).feature("tip").point, tip + [0, 0, 0.02]
    )
    saw = load_tool("saw", {"blade_radius": 0.15})
    assert saw.feature("blade").radius == pytest.approx(0.15)
    centre = saw.feature("blade").point
    cut = saw.feature("cutting_line")
    assert np.linalg.norm(cut.point - centre) == pytest.approx(0.15)
    assert cut.axis @ saw.feature("blade_plane").axis == pytest.approx(0.0)  # cut lies in the blade


def test_flange_features_apply_the_mount() -> None:
    tool = load_tool("nail_gun")
    local = tool.feature("tip").point
    np.testing.assert_allclose(
        tool.flange_feature("tip").point,
        tool.T_flange_tool[:3, :3] @ local + tool.T_flange_tool[:3, 3],
    )
    assert tool.T_flange_tool[2, 3] == pytest.approx(0.02)


def test_errors_list_the_valid_names() -> None:
    with pytest.raises(UnknownTool) as err:
        load_tool("hammer")
    assert err.value.available == tuple(sorted(EXPECTED))
    tool = load_tool("saw")
    with pytest.raises(UnknownFeature) as err:
        tool.feature("teeth")
    assert "cutting_line" in str(err.value) and isinstance(err.value, UnknownFrame)
    with pytest.raises(InputError, match="finger_length, opening_width"):
        load_tool("parallel_gripper", {"finger": 0.1})
    with pytest.raises(InputError, match="parameters: none"):
        load_tool("nail_gun", {"depth": 0.1})
    with pytest.raises(InputError, match="outside"):
        load_tool("parallel_gripper", {"opening_width": 0.5})
    with pytest.raises(InputError, match="finite number"):
        load_tool("parallel_gripper", {"opening_width": "wide"})


def test_expressions_accept_only_arithmetic(tmp_path, monkeypatch) -> None:
    import cstr.solver.robot.tool as tool_module

    bad = {
        "name": "bad",
        "parameters": {"w": {"default": 1.0}},
        "features": {"p": {"kind": "point", "point": [0, 0, "__import__('os').getcwd()"]}},
    }
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    monkeypatch.setattr(tool_module, "TOOLS_DIR", tmp_path)
    tool_module._tool_file.cache_clear()
    try:
        with pytest.raises(InputError, match="only numbers"):
            load_tool("bad")
        bad["features"]["p"]["point"] = [0, "-(w + 2) * 3 / 2", "w - nope"]
        (tmp_path / "bad.json").write_text(json.dumps(bad))
        tool_module._tool_file.cache_clear()
        with pytest.raises(InputError, match="unknown parameter 'nope'"):
            load_tool("bad")
        bad["features"]["p"]["point"] = [0, "-(w + 2) * 3 / 2", "w - 1"]
        (tmp_path / "bad.json").write_text(json.dumps(bad))
        tool_module._tool_file.cache_clear()
        np.testing.assert_allclose(load_tool("bad", {"w": 2.0}).feature("p").point, [0, -6, 1])
    finally:
        tool_module._tool_file.cache_clear()


def test_cli_lists_tools() -> None:
    result = CliRunner().invoke(main, ["robots", "--tools"])
    assert result.exit_code == 0, result.output
    for name, features in EXPECTED.items():
        assert name in result.output
        assert all(f in result.output for f in features)
    assert "opening_width" in result.output


def test_cli_tools_json_uses_the_task_feature_keys() -> None:
    result = CliRunner().invoke(main, ["robots", "--tools", "--json"])
    assert result.exit_code == 0, result.output
    tools = {t["name"]: t for t in json.loads(result.output)["tools"]}
    assert set(tools) == set(EXPECTED)
    plane = tools["parallel_gripper"]["features"]["left_finger"]
    assert plane["kind"] == "plane" and plane["normal"] == [0, -1, 0]
    assert plane["point"] == pytest.approx([0, 0.04, 0.095])
    for tool in tools.values():
        for f in tool["features"].values():
            keys = set(f) - {"kind", "description"}
            spec = FEATURE_KEYS[f["kind"]]
            assert spec.required <= keys <= spec.required | spec.optional
    one = CliRunner().invoke(main, ["robots", "--tools", "saw", "--json"])
    assert json.loads(one.output)["parameters"]["blade_radius"]["default"] == 0.1
    missing = CliRunner().invoke(main, ["robots", "--tools", "hammer"])
    assert missing.exit_code == 2 and "parallel_gripper" in missing.output
