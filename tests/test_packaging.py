"""The package list in pyproject.toml covers every package folder of the repository."""

from __future__ import annotations

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_every_package_folder_is_listed_in_pyproject() -> None:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(config["packages"])
    expected = set()
    for prefix, folder in config["package-dir"].items():
        for init in (ROOT / folder).rglob("*.py"):
            if "__pycache__" in init.parts:
                continue
            relative = init.parent.relative_to(ROOT / folder).parts
            expected.add(".".join((prefix, *relative)))
    missing = sorted(expected - listed)
    assert not missing, f"add {missing} to [tool.setuptools] packages in pyproject.toml"
