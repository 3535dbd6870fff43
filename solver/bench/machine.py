"""What the bench ran on: CPU, core count, load, Python and library versions."""

from __future__ import annotations

import importlib.metadata
import os
import platform
from pathlib import Path
from typing import Any

__all__ = ["machine_info"]

_VERSIONS = ("numpy", "scipy", "pin", "nlopt", "coal", "pytracik", "pin-pink", "daqp", "matplotlib")


def _cpu_model() -> str:
    """The CPU model name from ``/proc/cpuinfo`` (the platform's name elsewhere)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_info() -> dict[str, Any]:
    """CPU model, ``nproc`` (CPUs this process may use), load average and versions.

    Returns:
        ``{"cpu", "nproc", "cpu_count", "load_average", "platform", "python",
        "versions": {distribution: version or None}}``.
    """
    versions: dict[str, str | None] = {}
    for name in _VERSIONS:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = None
    try:
        nproc = len(os.sched_getaffinity(0))
    except AttributeError:
        nproc = os.cpu_count() or 1
    try:
        load = [round(v, 2) for v in os.getloadavg()]
    except OSError:
        load = None
    return {
        "cpu": _cpu_model(),
        "nproc": nproc,
        "cpu_count": os.cpu_count(),
        "load_average": load,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "versions": versions,
    }
