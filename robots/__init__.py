"""Robot and tool definitions shipped with cstr (URDF files, tool feature files)."""

from __future__ import annotations

from pathlib import Path

__all__ = ["ROBOTS_DIR", "TOOLS_DIR"]

ROBOTS_DIR = Path(__file__).resolve().parent
TOOLS_DIR = ROBOTS_DIR / "tools"
