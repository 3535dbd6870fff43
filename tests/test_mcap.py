"""``cstr solve -o scene.mcap``: a Foxglove scene of the task, its solution and nullspace."""

from __future__ import annotations

import copy
import json
import subprocess
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import pytest
import trimesh
from click.testing import CliRunner, Result
from mcap.reader import make_reader
from scipy.spatial.transform import Rotation

from cstr.cli import foxglove as fg
from cstr.cli import scene_mcap
from cstr.cli.main import main
from cstr.schemas.loader import load_task
from cstr.schemas.result import Result as ResultModel

TASKS = Path(__file__).resolve().parent.parent / "tasks"
SOLVED_NS = scene_mcap.SOLVE_DURATION_NS


# --- helpers ---------------------------------------------------------------------------------


def run(*args: str | Path) -> Result:
    return CliRunner().invoke(main, [str(a) for a in args])


def read_mcap(path: Path) -> tuple[Any, list[tuple[str, str, int, dict[str, Any], bytes]]]:
    """Summary and messages ``(topic, schema name, log time, JSON, schema data)`` of a file."""
    with path.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        messages = [
            (channel.topic, schema.name, message.log_time, json.loads(message.data), schema.data)
            for schema, channel, message in reader.iter_messages()
        ]
    return summary, messages


def strict(schema: Any) -> Any:
    """``schema`` with no properties allowed beyond the listed ones (catches misspelt fields)."""
    if isinstance(schema, dict):
        out = {k: strict(v) for k, v in schema.items()}
        if "properties" in schema:
            out["additionalProperties"] = False
        return out
    if isinstance(schema, list):
        return [strict(v) for v in schema]
    return schema


STRICT = {
    fg.SCENE_UPDATE: jsonschema.Draft202012Validator(strict(fg.SCENE_UPDATE_SCHEMA)),
    fg.FRAME_TRANSFORMS: jsonschema.Draft202012Validator(strict(fg.FRAME_TRANSFORMS_SCHEMA)),
}


def entities(messages: list, topic: str | None = None) -> dict[str, dict[str, Any]]:
    out = {}
    for t, schema, _, data, _ in messages:
        if schema == fg.SCENE_UPDATE and (topic is None or t == topic):
            for e in data["entities"]:
                out[e["id"]] = e
    return out


def transforms_at(messages: list, t_ns: int) -> dict[str, dict[str, Any]]:
    for topic, _, log_time, data, _ in messages:
        if topic == scene_mcap.TF_TOPIC and log_time == t_ns:
            return {tf["child_frame_id"]: tf for tf in data["transforms"]}
    raise AssertionError(f"no /tf message at {t_ns} ns")


def pose_of(tf: Mapping[str, Any]) -> np.ndarray:
    """4x4 pose of a FrameTransform, with the quaternion read by scipy (x, y, z, w)."""
    q, t = tf["rotation"], tf["translation"]
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat([q["x"], q["y"], q["z"], q["w"]]).as_matrix()
    T[:3, 3] = [t["x"], t["y"], t["z"]]
    return T


def xyz(p: Mapping[str, float]) -> np.ndarray:
    return np.array([p["x"], p["y"], p["z"]])


def line_points(entity: Mapping[str, Any]) -> list[np.ndarray]:
    return [np.array([xyz(p) for p in line["points"]]) for line in entity["lines"]]


def solve_to(tmp_path: Path, task: Path, *extra: str) -> tuple[Result, Path]:
    out = tmp_path / "scene.mcap"
    result = run("solve", task, "-o", out, *extra)
    return result, out


def box_task(mesh: str | None = None) -> dict[str, Any]:
    """A box whose bottom face must touch a table: 3 DoF (Plane x OneParallel)."""
    box: dict[str, Any] = {
        "id": 1,
        "name": "box",
        "transformation": [[1, 0, 0, 0.1], [0, 1, 0, 0.2], [0, 0, 1, 0.5], [0, 0, 0, 1]],
    }
    if mesh is not None:
        box["file"] = mesh
    return {
        "fixedPoseId": 0,
        "objectPoses": [{"id": 0, "name": "table"}, box],
        "constraints": [
            {
                "name": "on table",
                "geometries": "plane_plane",
                "type": "coincident",
                "fixed": {"poseIndex": 0, "point": [0, 0, 0], "normal": [0, 0, 1]},
                "constrained": {"poseIndex": 1, "point": [0, 0, -0.05], "normal": [0, 0, -1]},
            }
        ],
    }


def write_task(folder: Path, data: Any) -> Path:
    path = folder / "task.json"
    path.write_text(json.dumps(data), encoding="utf-8")
    return path


# --- the file and its messages ---------------------------------------------------------------


@pytest.fixture(scope="module")
def assembly(tmp_path_factory: pytest.TempPathFactory) -> tuple[Any, list, dict[str, Any]]:
    folder = tmp_path_factory.mktemp("assembly")
    scene, result_file = folder / "scene.mcap", folder / "result.json"
    out = run("solve", TASKS / "assembly.json", "-o", result_file, "-o", scene)
    assert out.exit_code == 0, out.output
    summary, messages = read_mcap(scene)
    return summary, messages, json.loads(result_file.read_text())


def test_file_has_the_foxglove_schemas_and_json_channels(assembly: tuple) -> None:
    summary, messages, _ = assembly
    schemas = {s.name: s for s in summary.schemas.values()}
    assert set(schemas) == {fg.SCENE_UPDATE, fg.FRAME_TRANSFORMS}
    assert {s.encoding for s in schemas.values()} == {"jsonschema"}
    assert json.loads(schemas[fg.SCENE_UPDATE].data)["title"] == fg.SCENE_UPDATE
    channels = {c.topic: c for c in summary.channels.values()}
    assert set(channels) == {
        scene_mcap.TF_TOPIC,
        scene_mcap.OBJECTS_TOPIC,
        scene_mcap.INITIAL_TOPIC,
        scene_mcap.NULLSPACE_TOPIC,
        scene_mcap.STATUS_TOPIC,
    }
    assert {c.message_encoding for c in channels.values()} == {"json"}
    tf_schema = summary.schemas[channels[scene_mcap.TF_TOPIC].schema_id].name
    assert tf_schema == fg.FRAME_TRANSFORMS
    assert len(messages) == summary.statistics.message_count == scene_mcap.ANIMATION_STEPS + 5


def test_every_message_validates_against_its_schema(assembly: tuple) -> None:
    _, messages, _ = assembly
    for _, schema_name, _, data, schema_data in messages:
        jsonschema.validate(data, json.loads(schema_data))  # the schema stored in the file
        STRICT[schema_name].validate(data)  # and no field outside the published ones


def test_solved_frame_equals_the_result_and_initial_frame_the_task(assembly: tuple) -> None:
    _, messages, result = assembly
    task = json.loads((TASKS / "assembly.json").read_text())
    initial = {o["name"]: np.array(o["transformation"]) for o in task["objectPoses"]}
    solved = {o["name"]: np.array(o["transformation"]) for o in result["objects"]}
    start, end = transforms_at(messages, 0), transforms_at(messages, SOLVED_NS)
    for name in ("tree", "bearing"):
        assert start[name]["parent_frame_id"] == end[name]["parent_frame_id"] == "world"
        np.testing.assert_allclose(pose_of(start[name]), initial[name], atol=1e-9)
        np.testing.assert_allclose(pose_of(end[name]), solved[name], atol=1e-9)
        np.testing.assert_allclose(pose_of(end[f"{name}/initial"]), initial[name], atol=1e-9)
        assert end[name]["timestamp"] == {"sec": 1, "nsec": 0}


def test_timeline_moves_the_anchor_on_a_straight_line(assembly: tuple) -> None:
    _, messages, result = assembly
    bearing = next(o for o in result["objects"] if o["name"] == "bearing")
    anchor = np.append(bearing["nullspace"]["translation"]["anchor"], 1.0)
    times = sorted({t for topic, _, t, _, _ in messages if topic == scene_mcap.TF_TOPIC})
    assert times[0] == 0 and times[-1] == SOLVED_NS and len(times) == scene_mcap.ANIMATION_STEPS + 1
    path = np.array([(pose_of(transforms_at(messages, t)["bearing"]) @ anchor)[:3] for t in times])
    s = np.array(times) / SOLVED_NS
    np.testing.assert_allclose(path, (1 - s)[:, None] * path[0] + s[:, None] * path[-1], atol=1e-12)
    rotations = Rotation.from_matrix(
        [pose_of(transforms_at(messages, t)["bearing"])[:3, :3] for t in times]
    )
    turned = (rotations[0].inv() * rotations).magnitude()  # about one axis, at a steady rate
    np.testing.assert_allclose(turned, s * turned[-1], atol=1e-9)


def test_objects_features_initial_copies_and_metadata(assembly: tuple) -> None:
    _, messages, _ = assembly
    objects = entities(messages, scene_mcap.OBJECTS_TOPIC)
    assert set(objects) == {"tree/features", "tree/label", "bearing/features", "bearing/label"}
    bearing = objects["bearing/features"]
    assert bearing["frame_id"] == "bearing" and bearing["frame_locked"] is True
    assert len(bearing["cubes"]) == 1 and len(bearing["cylinders"]) == 1  # face, bore
    (bore,) = bearing["cylinders"]
    assert bore["size"]["x"] == pytest.approx(0.04)  # diameter = 2 x 0.02 m
    meta = {kv["key"]: kv["value"] for kv in bearing["metadata"]}
    assert meta["object"] == "bearing" and meta["dof"] == "1"
    assert meta["rotation"] == "OneParallel (1 DoF)" and meta["translation"] == "Point (0 DoF)"
    assert objects["bearing/label"]["texts"][0]["text"] == "bearing (1 DoF)"
    initial = entities(messages, scene_mcap.INITIAL_TOPIC)
    assert set(initial) == {"bearing/initial"}  # the fixed tree does not move
    assert initial["bearing/initial"]["frame_id"] == "bearing/initial"
    ghost = initial["bearing/initial"]["cubes"][0]["color"]
    assert ghost["a"] < bearing["cubes"][0]["color"]["a"]
    assert ghost["b"] == pytest.approx(bearing["cubes"][0]["color"]["b"])  # same colour


def test_assembly_nullspace_point_and_turn_about_the_shaft(assembly: tuple) -> None:
    _, messages, result = assembly
    shapes = entities(messages, scene_mcap.NULLSPACE_TOPIC)
    assert set(shapes) == {"bearing/nullspace", "bearing/anchor"}
    ns = shapes["bearing/nullspace"]
    assert ns["frame_id"] == "world"
    point = result["objects"][1]["nullspace"]["translation"]["point"]
    (ball,) = ns["spheres"]  # translation manifold: a Point
    np.testing.assert_allclose(xyz(ball["pose"]["position"]), point, atol=1e-12)
    arc, axis = line_points(ns)  # rotation manifold: OneParallel about z
    np.testing.assert_allclose(arc[:, 2], point[2], atol=1e-12)  # in the plane normal to z
    radii = np.linalg.norm(arc[:, :2] - np.array(point[:2]), axis=1)
    np.testing.assert_allclose(radii, radii[0], rtol=1e-9)
    np.testing.assert_allclose(axis[:, :2], [point[:2]] * 2, atol=1e-12)
    assert len(ns["arrows"]) == 1  # the arc's head
    anchor = shapes["bearing/anchor"]
    assert anchor["frame_id"] == "bearing"
    np.testing.assert_allclose(xyz(anchor["spheres"][0]["pose"]["position"]), [0, 0, 0])


def test_status_entity(assembly: tuple) -> None:
    _, messages, _ = assembly
    (text,) = entities(messages, scene_mcap.STATUS_TOPIC)["status"]["texts"]
    assert text["text"] == "solved: nullspace 1 DoF"


def test_plane_distance_nullspace_is_the_plane(tmp_path: Path) -> None:
    out, scene = solve_to(tmp_path, TASKS / "plane_distance.json")
    assert out.exit_code == 0, out.output
    _, messages = read_mcap(scene)
    ns = entities(messages)["tool/nullspace"]
    (square,) = ns["cubes"]
    centre = xyz(square["pose"]["position"])
    q = square["pose"]["orientation"]
    normal = Rotation.from_quat([q["x"], q["y"], q["z"], q["w"]]).apply([0, 0, 1])
    np.testing.assert_allclose(np.abs(normal), [0, 0, 1], atol=1e-12)
    assert centre[2] == pytest.approx(0.85)  # table at 0.75, face 0.1 above
    end = pose_of(transforms_at(messages, SOLVED_NS)["tool"])
    np.testing.assert_allclose(centre[:2], end[:2, 3], atol=1e-12)  # centred on the tool
    assert square["size"]["x"] == square["size"]["y"] > 10 * square["size"]["z"]
    assert len(ns["arrows"]) == 1  # the turn about the normal


@pytest.mark.parametrize("name", sorted(p.name for p in TASKS.glob("*.json")))
def test_every_bundled_task_writes_a_valid_scene(tmp_path: Path, name: str) -> None:
    out, scene = solve_to(tmp_path, TASKS / name)
    assert out.exit_code in (0, 1), out.output  # a scene is written with or without a solution
    _, messages = read_mcap(scene)
    for _, schema_name, _, data, _ in messages:
        STRICT[schema_name].validate(data)
    ids = [e["id"] for t, s, _, d, _ in messages if s == fg.SCENE_UPDATE for e in d["entities"]]
    assert len(ids) == len(set(ids))


# --- meshes ----------------------------------------------------------------------------------


def test_mesh_file_is_drawn_as_triangles(tmp_path: Path) -> None:
    mesh = trimesh.creation.box(extents=(0.2, 0.1, 0.1))
    mesh.export(tmp_path / "box.stl")
    out, scene = solve_to(tmp_path, write_task(tmp_path, box_task("box.stl")))
    assert out.exit_code == 0, out.output
    _, messages = read_mcap(scene)
    found = entities(messages)
    for entity_id, frame in (("box/mesh", "box"), ("box/mesh/initial", "box/initial")):
        (tris,) = found[entity_id]["triangles"]
        assert found[entity_id]["frame_id"] == frame
        points = np.array([xyz(p) for p in tris["points"]])
        faces = np.array(tris["indices"]).reshape(-1, 3)
        assert len(faces) == 12
        np.testing.assert_allclose(np.sort(points, axis=0), np.sort(mesh.vertices, axis=0))
    assert "box/features" in found  # the constrained face is drawn too


def test_unreadable_mesh_warns_and_draws_features(tmp_path: Path) -> None:
    (tmp_path / "broken.stl").write_bytes(b"\x00" * 7)
    out, scene = solve_to(tmp_path, write_task(tmp_path, box_task("broken.stl")))
    assert out.exit_code == 0, out.output
    assert "warning:" in out.stderr and "drawing its features instead" in out.stderr
    found = entities(read_mcap(scene)[1])
    assert "box/mesh" not in found and found["box/features"]["cubes"]


def test_big_meshes_are_simplified() -> None:
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.5)  # 20480 faces
    vertices, faces = scene_mcap.cluster_vertices(sphere.vertices, sphere.faces, 2000)
    assert 500 < len(faces) <= 2000
    assert faces.min() == 0 and faces.max() == len(vertices) - 1
    np.testing.assert_allclose(np.linalg.norm(vertices, axis=1), 0.5, rtol=0.05)
    assert len({tuple(sorted(f)) for f in faces.tolist()}) == len(faces)


# --- nullspace shapes, one by one ------------------------------------------------------------


FIXED_ROTATION = {"manifold": "TwoParallel", "dof": 0}


def _nullspace_entity(
    translation: dict[str, Any],
    rotation: dict[str, Any] = FIXED_ROTATION,
    anchor: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> dict[str, Any]:
    """The ``tool/nullspace`` entity of plane_distance.json's scene for a given nullspace.

    The tool is solved at the identity pose; its nullspace is ``rotation`` x
    ``translation``, with ``anchor`` in the tool's frame.
    """
    loaded = load_task(TASKS / "plane_distance.json")
    dof = translation["dof"] + rotation["dof"]
    result = {
        "status": "solved",
        "solver": "exact",
        "task": "t.json",
        "objects": [
            {"id": 0, "name": "table", "fixed": True, "transformation": np.eye(4).tolist()},
            {
                "id": 1,
                "name": "tool",
                "fixed": False,
                "transformation": np.eye(4).tolist(),
                "nullspace": {
                    "dof": dof,
                    "rotation": rotation,
                    "translation": {**translation, "anchor": list(anchor)},
                },
            },
        ],
        "nullspace": {"dof": dof},
        "constraints": [],
        "timing": {},
    }
    ResultModel.model_validate(result)
    scene = scene_mcap.build_scene(result, loaded)
    for m in scene.messages:
        STRICT[m.schema].validate(m.message)
    found = entities([(m.topic, m.schema, m.log_time_ns, m.message, b"") for m in scene.messages])
    return found["tool/nullspace"]


def _dist_to_line(points: np.ndarray, p: Any, d: Any) -> np.ndarray:
    d = np.asarray(d, float) / np.linalg.norm(d)
    r = points - np.asarray(p, float)
    return np.linalg.norm(r - np.outer(r @ d, d), axis=1)


def test_line_shape() -> None:
    ns = _nullspace_entity(
        {"manifold": "Line", "dof": 1, "point": [1, 2, 3], "direction": [1, 1, 0]}
    )
    (pts,) = line_points(ns)
    np.testing.assert_allclose(_dist_to_line(pts, [1, 2, 3], [1, 1, 0]), 0, atol=1e-12)
    # centred on the anchor's nearest point of the line (the origin's: [-0.5, 0.5, 3])
    np.testing.assert_allclose(pts.mean(axis=0), [-0.5, 0.5, 3], atol=1e-12)


def test_segment_shape() -> None:
    ns = _nullspace_entity(
        {"manifold": "LineSegment", "dof": 1, "start": [0, 0, 1], "end": [0.3, 0, 1]}
    )
    (pts,) = line_points(ns)
    np.testing.assert_allclose(pts, [[0, 0, 1], [0.3, 0, 1]])


def test_circle_and_ellipse_shapes() -> None:
    ns = _nullspace_entity(
        {"manifold": "Circle", "dof": 1, "point": [0, 0, 1], "normal": [0, 1, 0], "radius": 0.2}
    )
    (pts,) = line_points(ns)
    assert ns["lines"][0]["type"] == fg.LINE_LOOP
    np.testing.assert_allclose(np.linalg.norm(pts - [0, 0, 1], axis=1), 0.2)
    np.testing.assert_allclose(pts[:, 1], 0, atol=1e-12)
    ns = _nullspace_entity(
        {
            "manifold": "Ellipse",
            "dof": 1,
            "point": [0, 0, 1],
            "normal": [0, 0, 1],
            "majorAxis": [1, 0, 0],
            "a": 0.3,
            "b": 0.1,
        }
    )
    (pts,) = line_points(ns)
    np.testing.assert_allclose((pts[:, 0] / 0.3) ** 2 + (pts[:, 1] / 0.1) ** 2, 1.0)
    np.testing.assert_allclose(pts[:, 2], 1.0)


def test_sphere_and_points_shapes() -> None:
    ns = _nullspace_entity({"manifold": "Sphere", "dof": 2, "point": [0, 1, 0], "radius": 0.3})
    (ball,) = ns["spheres"]
    assert ball["size"]["x"] == pytest.approx(0.6)
    ns = _nullspace_entity({"manifold": "Points", "dof": 0, "points": [[0, 0, 1], [0, 0, 2]]})
    centres = [xyz(s["pose"]["position"]).tolist() for s in ns["spheres"]]
    assert centres == [[0, 0, 1], [0, 0, 2]]


@pytest.mark.parametrize("height", [0.4, None])
def test_cylinder_shape(height: float | None) -> None:
    entry = {"manifold": "Cylinder", "dof": 2, "point": [1, 0, 0], "direction": [0, 0, 1]}
    entry["radius"] = 0.25
    if height is not None:
        entry["height"] = height
    ns = _nullspace_entity(entry)
    (cyl,) = ns["cylinders"]
    assert cyl["size"]["x"] == pytest.approx(0.5)
    bottom, top = line_points(ns)
    for ring in (bottom, top):
        np.testing.assert_allclose(_dist_to_line(ring, [1, 0, 0], [0, 0, 1]), 0.25)
    if height is not None:
        assert cyl["size"]["z"] == pytest.approx(height)
        np.testing.assert_allclose([bottom[0, 2], top[0, 2]], [-0.2, 0.2], atol=1e-12)


def test_thick_cylinder_shape() -> None:
    ns = _nullspace_entity(
        {
            "manifold": "ThickCylinder",
            "dof": 3,
            "point": [0, 0, 0],
            "direction": [1, 0, 0],
            "radiusMin": 0.1,
            "radiusMax": 0.3,
            "height": 0.2,
        }
    )
    radii = sorted(
        {round(float(r), 9) for ring in line_points(ns) for r in _dist_to_line(ring, 0, [1, 0, 0])}
    )
    assert radii == [0.1, 0.3]
    assert {round(float(ring[0, 0]), 9) for ring in line_points(ns)} == {-0.1, 0.1}


def test_box_and_parallelepiped_shapes() -> None:
    axes = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
    ns = _nullspace_entity(
        {"manifold": "Box", "dof": 3, "point": [0, 0, 1], "axes": axes, "lengths": [0.2, 0.4, 0.6]}
    )
    (edges,) = line_points(ns)
    assert len(edges) == 24 and ns["lines"][0]["type"] == fg.LINE_LIST
    np.testing.assert_allclose(np.abs(edges - [0, 0, 1]), np.tile([0.1, 0.2, 0.3], (24, 1)))
    assert len(ns["triangles"][0]["indices"]) == 36
    skew = [[1, 0, 0], [np.sqrt(0.5), np.sqrt(0.5), 0], [0, 0, 1]]
    ns = _nullspace_entity(
        {"manifold": "Parallelepiped", "dof": 3, "point": [0, 0, 0], "axes": skew}
        | {"lengths": [0.2, 0.2, None]}
    )
    (edges,) = line_points(ns)
    corners = np.unique(np.round(edges, 9), axis=0)
    assert len(corners) == 8
    # the corners are centre +- 0.1 a1 +- 0.1 a2 +- h/2 a3
    coords = np.linalg.solve(np.array(skew).T, corners.T).T
    np.testing.assert_allclose(np.abs(coords[:, :2]), 0.1)


def test_slab_shape() -> None:
    ns = _nullspace_entity(
        {"manifold": "Slab", "dof": 3, "point": [0, 0, 1], "normal": [0, 0, 1], "min": -0.1}
        | {"max": 0.3}
    )
    (edges,) = line_points(ns)
    np.testing.assert_allclose(sorted(set(np.round(edges[:, 2], 9))), [0.9, 1.3])


def test_unknown_manifold_is_not_drawn_but_named() -> None:
    ns = _nullspace_entity({"manifold": "Torus", "dof": 2})
    assert not any(ns[k] for k in ("lines", "spheres", "cubes", "cylinders", "triangles"))
    assert {"key": "translation", "value": "Torus (2 DoF)"} in ns["metadata"]


def test_thick_cylinder_with_axial_bounds_and_no_outer_radius() -> None:
    ns = _nullspace_entity(
        {
            "manifold": "ThickCylinder",
            "dof": 3,
            "point": [0, 0, 0],
            "direction": [0, 0, 1],
            "radiusMin": 0.1,
            "radiusMax": None,
            "axialMin": 0.2,
            "axialMax": 0.5,
        }
    )
    (inner,) = ns["cylinders"]  # no outer wall
    assert inner["size"]["x"] == pytest.approx(0.2) and inner["size"]["z"] == pytest.approx(0.3)
    assert inner["pose"]["position"]["z"] == pytest.approx(0.35)
    heights = sorted(round(float(ring[0, 2]), 9) for ring in line_points(ns))
    assert heights == [0.2, 0.5]


def test_shell_and_annulus_shapes() -> None:
    ns = _nullspace_entity(
        {"manifold": "Shell", "dof": 3, "point": [0, 0, 1], "radiusMin": 0.1, "radiusMax": 0.2}
    )
    assert sorted(s["size"]["x"] for s in ns["spheres"]) == pytest.approx([0.2, 0.4])
    ns = _nullspace_entity(
        {"manifold": "Annulus", "dof": 2, "point": [0, 0, 1], "normal": [0, 0, 1]}
        | {"radiusMin": 0.1, "radiusMax": 0.2}
    )
    rings = line_points(ns)
    radii = sorted(round(float(np.linalg.norm(r[0] - [0, 0, 1])), 9) for r in rings)
    assert radii == [0.1, 0.2]
    (flat,) = ns["triangles"]
    pts = np.array([xyz(q) for q in flat["points"]])
    np.testing.assert_allclose(pts[:, 2], 1.0, atol=1e-12)
    r = np.linalg.norm(pts[:, :2], axis=1)
    assert r.min() == pytest.approx(0.1) and r.max() == pytest.approx(0.2)


def test_ray_form_of_a_line_segment() -> None:
    ns = _nullspace_entity(
        {"manifold": "LineSegment", "dof": 1, "point": [0, 0, 1], "direction": [1, 0, 0]}
        | {"min": 0.1, "max": None}
    )
    (pts,) = line_points(ns)
    np.testing.assert_allclose(pts[0], [0.1, 0, 1])
    assert pts[1][0] > pts[0][0] and pts[1][1:] == pytest.approx([0, 1])
    assert len(ns["spheres"]) == 1  # only the bounded end is marked


def test_planar_polytope_is_the_clipped_polygon() -> None:
    # the plane z = 1 cut to 0 <= x <= 0.2 and -0.1 <= y (a half-infinite strip)
    ns = _nullspace_entity(
        {
            "manifold": "Parallelogram",
            "dof": 2,
            "point": [0, 0, 1],
            "equalityNormals": [[0, 0, 1]],
            "normals": [[1, 0, 0], [0, 1, 0]],
            "min": [0.0, -0.1],
            "max": [0.2, None],
        }
    )
    (outline,) = line_points(ns)
    np.testing.assert_allclose(outline[:, 2], 1.0)
    assert outline[:, 0].min() == pytest.approx(0.0) and outline[:, 0].max() == pytest.approx(0.2)
    assert outline[:, 1].min() == pytest.approx(-0.1)
    assert len(ns["triangles"][0]["indices"]) == 3 * (len(outline) - 2)


def test_solid_polytope_is_drawn_by_its_hull() -> None:
    # a tetrahedron-like corner: x, y, z >= 0 and x + y + z <= 0.3
    third = 1 / np.sqrt(3)
    ns = _nullspace_entity(
        {
            "manifold": "Polytope",
            "dof": 3,
            "point": [0, 0, 0],
            "equalityNormals": [],
            "normals": [[1, 0, 0], [0, 1, 0], [0, 0, 1], [third, third, third]],
            "min": [0.0, 0.0, 0.0, None],
            "max": [None, None, None, 0.3 * third],
        },
        anchor=(0.05, 0.05, 0.05),
    )
    (edges,) = line_points(ns)
    corners = np.unique(np.round(edges, 9), axis=0)
    np.testing.assert_allclose(
        corners, [[0, 0, 0], [0, 0, 0.3], [0, 0.3, 0], [0.3, 0, 0]], atol=1e-9
    )
    assert len(edges) == 12  # six edges, no face diagonals


def test_slab_with_one_bound() -> None:
    ns = _nullspace_entity(
        {"manifold": "Slab", "dof": 3, "point": [0, 0, 0], "normal": [0, 0, 1], "min": 0.4}
        | {"max": None}
    )
    (edges,) = line_points(ns)
    z = sorted(set(np.round(edges[:, 2], 9)))
    assert z[0] == pytest.approx(0.4) and z[1] > 0.4


PLANE = {"manifold": "Plane", "dof": 2, "point": [0, 0, 0], "normal": [0, 0, 1]}


def _cone_directions(ns: Mapping[str, Any]) -> np.ndarray:
    generators = next(x for x in ns["lines"] if x["type"] == fg.LINE_LIST)
    pts = np.array([xyz(p) for p in generators["points"]])
    apex, ends = pts[0::2], pts[1::2]
    return (ends - apex) / np.linalg.norm(ends - apex, axis=1)[:, None]


def test_one_angle_rotation_draws_a_cone_and_an_arc() -> None:
    rotation = {"manifold": "OneAngle", "dof": 2, "axis": [0, 0, 1], "bodyAxis": [0, 0, 1]}
    ns = _nullspace_entity(PLANE, rotation | {"angle": 0.5})
    np.testing.assert_allclose(np.arccos(_cone_directions(ns)[:, 2]), 0.5)
    assert len(ns["arrows"]) == 1  # the arc about the axis


def test_angle_band_draws_both_cones_opening_towards_the_object() -> None:
    rotation = {"manifold": "OneAngleMinMax", "dof": 3, "axis": [0, 0, -1], "bodyAxis": [0, 0, 1]}
    # the anchor is 0.25 m below the origin, the axis points down: the cones open upwards
    ns = _nullspace_entity(
        PLANE, rotation | {"angleMin": 0.1, "angleMax": 0.35}, anchor=(0.0, 0.0, -0.25)
    )
    generators = [x for x in ns["lines"] if x["type"] == fg.LINE_LIST]
    assert len(generators) == 2
    angles = set()
    for g in generators:
        pts = np.array([xyz(p) for p in g["points"]])
        np.testing.assert_allclose(pts[0::2], [[0, 0, -0.25]] * 8, atol=1e-12)  # apex: the anchor
        d = pts[1::2] - pts[0::2]
        d /= np.linalg.norm(d, axis=1)[:, None]
        angles.add(round(float(np.arccos(d[0, 2])), 9))
    assert angles == {0.1, 0.35}


def test_free_rotation_draws_three_rings() -> None:
    ns = _nullspace_entity(PLANE, {"manifold": "SO3", "dof": 3})
    rings = [x for x in line_points(ns) if len(x) == 64]
    assert len(rings) == 3


# --- CLI behaviour ---------------------------------------------------------------------------


def _inconsistent_task() -> dict[str, Any]:
    task = box_task()
    task["constraints"].append(copy.deepcopy(task["constraints"][0]))
    task["constraints"][1]["fixed"]["point"] = [0, 0, 1]
    task["constraints"][1]["name"] = "on shelf"
    return task


def test_failed_solve_still_writes_the_initial_scene_with_the_message(tmp_path: Path) -> None:
    out, scene = solve_to(tmp_path, write_task(tmp_path, _inconsistent_task()))
    assert out.exit_code == 1
    _, messages = read_mcap(scene)
    for _, schema_name, _, data, _ in messages:
        STRICT[schema_name].validate(data)
    start = np.array(box_task()["objectPoses"][1]["transformation"], dtype=float)
    np.testing.assert_allclose(pose_of(transforms_at(messages, SOLVED_NS)["box"]), start)
    found = entities(messages)
    (text,) = found["status"]["texts"]
    assert text["text"].startswith("inconsistent") and "on shelf" in text["text"]
    assert "box/nullspace" not in found and "box/features" in found


def test_json_and_mcap_outputs_together(tmp_path: Path) -> None:
    task = write_task(tmp_path, box_task())
    result = run("solve", task, "-o", tmp_path / "a.json", "-o", tmp_path / "b.mcap")
    assert result.exit_code == 0, result.output
    ResultModel.model_validate(json.loads((tmp_path / "a.json").read_text()))
    _, messages = read_mcap(tmp_path / "b.mcap")
    assert "box/nullspace" in entities(messages)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json", "b.mcap", "task.json"]


def test_unsupported_extension_names_both_writers(tmp_path: Path) -> None:
    result = run("solve", write_task(tmp_path, box_task()), "-o", tmp_path / "scene.bag")
    assert result.exit_code == 2
    assert "supported: .json, .mcap" in result.stderr


@pytest.mark.parametrize(
    ("error", "code"), [(OSError(28, "No space left on device"), 2), (KeyboardInterrupt(), 130)]
)
def test_interrupted_write_leaves_no_partial_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, error: BaseException, code: int
) -> None:
    from mcap.writer import Writer

    task = write_task(tmp_path, box_task())
    out = tmp_path / "scene.mcap"
    out.write_bytes(b"old scene")
    real = Writer.add_message
    calls = []

    def fail_midway(self: Writer, *args: Any, **kwargs: Any) -> None:
        calls.append(1)
        if len(calls) > 3:
            raise error
        real(self, *args, **kwargs)

    monkeypatch.setattr(Writer, "add_message", fail_midway)
    result = run("solve", task, "-o", out)
    assert result.exit_code == code
    assert "Traceback" not in result.stderr
    assert out.read_bytes() == b"old scene"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene.mcap", "task.json"]


def test_mcap_and_trimesh_are_imported_only_for_mcap_outputs(tmp_path: Path) -> None:
    task = write_task(tmp_path, box_task())
    code = (
        "import sys\n"
        "from cstr.cli.main import main\n"
        "try:\n"
        "    main(sys.argv[1:])\n"
        "except SystemExit:\n"
        "    pass\n"
        "print('loaded:' + ','.join(m for m in ('mcap', 'trimesh') if m in sys.modules))\n"
    )

    def loaded(*args: str | Path) -> str:
        argv = [sys.executable, "-c", code, *map(str, args)]
        out = subprocess.run(argv, capture_output=True, text=True, check=True).stdout
        return out.strip().splitlines()[-1]

    assert loaded("--help") == "loaded:"
    assert loaded("solve", task, "-o", tmp_path / "r.json") == "loaded:"
    assert loaded("solve", task, "-o", tmp_path / "r.mcap") == "loaded:mcap"
