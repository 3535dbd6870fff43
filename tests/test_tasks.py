"""Every bundled task solves, satisfies its constraints, and has the DoF tasks/README.md states."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from cstr.schemas.loader import load_task
from cstr.solver.api import solve_task

TASKS = Path(__file__).resolve().parent.parent / "tasks"


def _readme_dof() -> dict[str, int]:
    rows = {}
    for line in (TASKS / "README.md").read_text().splitlines():
        m = re.match(r"\|\s*`([\w.]+\.json)`\s*\|.*\|\s*(\d+)\s*\|\s*$", line)
        if m:
            rows[m.group(1)] = int(m.group(2))
    return rows


def test_every_task_file_has_a_readme_line() -> None:
    files = {p.name for p in TASKS.glob("*.json")}
    assert files and files == set(_readme_dof())


@pytest.mark.parametrize("name", sorted(_readme_dof()))
def test_task_solves_with_the_stated_dof(name: str) -> None:
    loaded = load_task(TASKS / name)
    sol = solve_task(loaded.task, loaded.path)
    assert sol.status == "solved"
    assert sol.dof == _readme_dof()[name] == loaded.task.meta["expectedDof"]
    assert all(c.satisfied and c.residual < 1e-9 for c in sol.constraints)
    fixed = [o for o in sol.objects if o.fixed]
    assert len(fixed) == 1
    start = {o.id: np.asarray(o.transformation) for o in loaded.task.object_poses}
    np.testing.assert_array_equal(fixed[0].T_world_object, start[fixed[0].id])
