"""Scenarios of the bench: the thesis' evaluation tasks and how their random starts are drawn.

- Table 4.5 (operational space): the bundled task files A-F of ``tasks/``,
  each with random initial poses of its moving objects
  (:func:`random_starts`; ``benchmarks/`` uses the same builders).
- Tables 4.6 and 4.7 (configuration space): the task files
  ``tasks/robots/table46_*.json`` and ``table47_*.json``, matched to the
  thesis' rows by name (:func:`find_robot_scenarios`); a row without a file
  is a skip line, a file without a row is a row of its own.
- Table 4.8 (frameworks): one or two plane-plane coincident constraints on
  the UR5 with the parallel gripper (:func:`plane_task`).
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from cstr.solver.bench.thesis import TABLE_4_6, TABLE_4_7

__all__ = [
    "TASKS_DIR",
    "TABLE_4_5_FILES",
    "FALLBACK_FILES",
    "RobotScenario",
    "random_starts",
    "load_robot_problem",
    "find_robot_scenarios",
    "plane_task",
    "PLANE_TASK_START",
    "PLANE_PAIRS",
]

TASKS_DIR = Path(__file__).resolve().parents[2] / "tasks"
"""The repository's ``tasks/`` folder (the bench runs from a checkout)."""

TABLE_4_5_FILES: dict[str, str] = {
    "A": "plane_distance.json",
    "B": "seam_welding.json",
    "C": "cylinder_grasp.json",
    "D": "cup_grasp.json",
    "E": "tray_grasp.json",
    "F": "tray_with_assembly.json",
}
"""Table 4.5 scenario key -> bundled task file in ``tasks/`` (D, the cup grasp, is mixed)."""

FALLBACK_FILES: dict[str, dict[str, str]] = {
    "4.6": {
        "plane_distance": "robots/ur5_plane_distance.json",
        "cylinder_grasp": "robots/panda_cylinder_grasp.json",
        "cup_collision": "robots/ur5_cup_grasp_collision.json",
    },
    "4.7": {"plane_distance": "robots/ur5_plane_distance.json"},
}
"""Table -> row slug -> a task file (in ``tasks/``) used when ``table4x_<slug>.json`` is missing."""


def random_starts(
    path: str | Path,
    n: int,
    seed: int = 0,
    *,
    algorithm: str | None = None,
    cold: bool = False,
) -> list[Any]:
    """The task file's problem with ``n`` random initial poses of its moving objects.

    Each moving object gets a uniformly random rotation and a position uniform
    in ``[-1, 1]^3`` m (one ``default_rng(seed)``); the fixed object stays.

    Args:
        path: the task file.
        n: number of starts.
        seed: seed of the poses.
        algorithm: NLopt algorithm for the iterative solver (``slsqp``, ``cobyla``);
            the task's own when None.
        cold: give every start its own copy of the constraints tuple, so the
            solvers' per-constraint caches do not carry over between starts.

    Returns:
        ``n`` :class:`cstr.solver.problem.Problem` objects.
    """
    from cstr.schemas.loader import load_task
    from cstr.solver.geometry.rotations import make_pose, random_rotations
    from cstr.solver.problem import build_problem

    loaded = load_task(path)
    base = build_problem(loaded.task, loaded.path)
    if algorithm is not None:
        base = base._replace(params={**(base.params or {}), "algorithm": algorithm})
    rng = np.random.default_rng(seed)

    def moved(o: Any) -> Any:
        T = make_pose(random_rotations(1, rng)[0], rng.uniform(-1, 1, 3))
        return o if o.fixed else o._replace(T_world_object=T)

    return [
        base._replace(
            objects={i: moved(o) for i, o in base.objects.items()},
            constraints=tuple(list(base.constraints)) if cold else base.constraints,
        )
        for _ in range(n)
    ]


def load_robot_problem(source: str | Path | dict[str, Any]) -> tuple[Any, Any]:
    """The validated task and its configuration-space problem.

    Args:
        source: a task file, or a task as parsed JSON.

    Returns:
        ``(task, cp)``: the :class:`cstr.schemas.task.Task` and the
        :class:`cstr.solver.robot.configuration.ConfigurationProblem`.
    """
    from cstr.schemas.loader import load_task, validate_task
    from cstr.solver.problem import build_problem
    from cstr.solver.robot.configuration import build_configuration_problem
    from cstr.solver.robot.scene import build_scene

    if isinstance(source, dict):
        task, path = validate_task(source), None
    else:
        loaded = load_task(source)
        task, path = loaded.task, loaded.path
    scene = build_scene(task, path) if path is not None else build_scene(task)
    problem = build_problem(task, path, scene)
    cp = build_configuration_problem(problem, scene, task.environment, task.obstacles, path)
    return task, cp


class RobotScenario(NamedTuple):
    """A configuration-space scenario: its task file and the thesis row it reproduces.

    Attributes:
        label: the thesis row's label, or the file name for a file without a row.
        path: the task file.
        row: the thesis row (a ``Table46Row`` or ``Table47Row``), None for an extra file.
        fallback: True when the file is a bundled example standing in for a missing
            ``table4x_`` file.
    """

    label: str
    path: Path
    row: Any
    fallback: bool = False


_SYNONYMS = {
    "grasping": "grasp",
    "collisions": "collision",
    "iiwa": "lwr",
    "iiwa14": "lwr",
    "kuka": "lwr",
    "dualarm": "dual",
    "dual_ur5": "dual",
}
_NOISE = {"and", "with", "plus", "the", "ur5", "panda", "arm", "robot", "task"}


def _tokens(text: str) -> frozenset[str]:
    """Words of a scenario name, normalised (``Cup Grasping (LWR)`` -> {cup, grasp, lwr})."""
    words = re.findall(r"[a-z0-9]+", text.lower())
    return frozenset(_SYNONYMS.get(w, w) for w in words if w not in _NOISE)


def _thesis_row_of(path: Path) -> str | None:
    """The ``meta.thesisRow`` of a task file, if it names one."""
    try:
        meta = json.loads(path.read_text()).get("meta") or {}
    except (OSError, ValueError, AttributeError):
        return None
    value = meta.get("thesisRow") if isinstance(meta, dict) else None
    return value if isinstance(value, str) else None


def find_robot_scenarios(
    table: str, tasks_dir: str | Path | None = None
) -> tuple[list[RobotScenario], list[str]]:
    """The scenarios of thesis Table 4.6 or 4.7 found in ``tasks/robots/``.

    A file ``table46_<name>.json`` (``table47_`` for Table 4.7) belongs to the
    row whose label has the same words as ``<name>`` (``cup_grasping_lwr`` is
    "Cup grasping (LWR)"; ``iiwa`` counts as LWR) or that its ``meta.thesisRow``
    names. A Table 4.7 row without a file takes the Table 4.6 file of the same
    task, else (either table) its bundled stand-in of :data:`FALLBACK_FILES`.

    Args:
        table: ``"4.6"`` or ``"4.7"``.
        tasks_dir: the ``tasks/`` folder (default :data:`TASKS_DIR`).

    Returns:
        ``(scenarios, skipped)``: the scenarios in the thesis' row order (then
        files without a row), and one skip line per row without a file.
    """
    rows = {"4.6": TABLE_4_6, "4.7": TABLE_4_7}[table]
    base = Path(tasks_dir) if tasks_dir is not None else TASKS_DIR
    prefix = "table" + table.replace(".", "") + "_"
    files = sorted((base / "robots").glob(prefix + "*.json"))
    by_row: dict[str, Path] = {}
    extra: list[Path] = []
    for f in files:
        named = _thesis_row_of(f)
        stem = _tokens(f.stem.removeprefix(prefix))
        match = next(
            (
                r
                for r in rows
                if (named and named.strip().lower() == r.label.lower())
                or stem == _tokens(r.label)
                or stem == _tokens(r.slug)
            ),
            None,
        )
        if match is None or match.slug in by_row:
            extra.append(f)
        else:
            by_row[match.slug] = f
    stand_ins: dict[frozenset[str], Path] = {}
    if table == "4.7":  # a Table 4.6 file of the same task stands in for a missing table47_ file
        for s in find_robot_scenarios("4.6", base)[0]:
            if s.row is not None and not s.fallback:
                stand_ins[_tokens(s.row.label)] = s.path
    scenarios: list[RobotScenario] = []
    skipped: list[str] = []
    for r in rows:
        if r.slug in by_row:
            scenarios.append(RobotScenario(r.label, by_row[r.slug], r))
            continue
        if _tokens(r.label) in stand_ins:
            scenarios.append(RobotScenario(r.label, stand_ins[_tokens(r.label)], r, fallback=True))
            continue
        stand_in = FALLBACK_FILES[table].get(r.slug)
        if stand_in and (base / stand_in).is_file():
            scenarios.append(RobotScenario(r.label, base / stand_in, r, fallback=True))
            continue
        skipped.append(
            f"Table {table} '{r.label}': no task file tasks/robots/{prefix}{r.slug}.json (skipped)"
        )
    scenarios += [RobotScenario(f.stem.removeprefix(prefix), f, None) for f in extra]
    return scenarios, skipped


PLANE_TASK_START: tuple[float, ...] = (0.0, -1.2, 1.2, -1.5, -1.57, 0.0)
"""UR5 configuration the Table 4.8 starts are drawn around (rad)."""

PLANE_PAIRS: tuple[tuple[dict[str, list[float]], dict[str, list[float]]], ...] = (
    # a table 0.2 m above the base, and the tool frame's xy plane (normal: the approach axis z)
    (
        {"point": [0.0, 0.0, 0.2], "normal": [0.0, 0.0, 1.0]},
        {"point": [0.0, 0.0, 0.0], "normal": [0.0, 0.0, 1.0]},
    ),
    # a wall at y = 0.3 m facing the robot, and the tool frame's xz plane (normal: closing axis y)
    (
        {"point": [0.0, 0.3, 0.0], "normal": [0.0, -1.0, 0.0]},
        {"point": [0.0, 0.0, 0.0], "normal": [0.0, 1.0, 0.0]},
    ),
)
"""Table 4.8 constraints: (fixed plane in the world, plane in the tool frame); coincident
planes have opposite normals."""


def plane_task(constraints: int, *, robot: bool, start_pose: Sequence[Any] | None = None) -> dict:
    """The Table 4.8 task: plane-plane coincident constraints on the UR5's parallel gripper.

    One constraint puts the tool frame's xy plane on a table plane 0.2 m
    above the base (3 DoF fixed: the height and two tilts); the second also
    puts its xz plane on a wall plane at ``y = 0.3`` m (5 DoF fixed, the
    slide along the wall is left).

    Args:
        constraints: 1 or 2.
        robot: True: the gripper is mounted on a UR5 (configuration space);
            False: the gripper is a free object (operational space).
        start_pose: (4, 4) initial tool pose of the free object (``robot=False``).

    Returns:
        The task as parsed JSON (object 0 the fixed world, object 1 the tool).
    """
    pairs = PLANE_PAIRS[:constraints]
    tool: dict[str, Any] = {"id": 1, "name": "gripper"}
    if not robot and start_pose is not None:
        tool["transformation"] = np.asarray(start_pose, dtype=float).tolist()
    task: dict[str, Any] = {
        "solver": "quaternions",
        "fixedPoseId": 0,
        "objectPoses": [{"id": 0, "name": "world"}, tool],
        "constraints": [
            {
                "name": f"plane {k + 1}",
                "geometries": "plane_plane",
                "type": "coincident",
                "fixed": {"poseIndex": 0, **fixed},
                "constrained": {"poseIndex": 1, **moving},
            }
            for k, (fixed, moving) in enumerate(pairs)
        ],
    }
    if robot:
        task["robots"] = [
            {
                "name": "arm",
                "model": "ur5",
                "start": list(PLANE_TASK_START),
                "tools": [{"poseId": 1, "tool": "parallel_gripper"}],
            }
        ]
    return task
