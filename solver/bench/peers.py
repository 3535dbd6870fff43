"""The competing tools of the bench, imported lazily; a missing one is a skip line.

The peers come from the ``bench`` extra (``pip install .[bench]``): TRAC-IK
(``pytracik``), pink (``pin-pink``) with the ``daqp`` QP solver, and
matplotlib for the plots.
"""

from __future__ import annotations

import importlib
from types import ModuleType

__all__ = ["PEERS", "import_peer", "missing"]

PEERS: dict[str, str] = {
    "pytracik": "pytracik",
    "pink": "pin-pink",
    "daqp": "daqp",
    "qpsolvers": "qpsolvers",
    "matplotlib": "matplotlib",
}
"""Import name -> distribution name of every optional peer."""


def import_peer(name: str) -> ModuleType:
    """Import peer ``name`` (an import name of :data:`PEERS`).

    Raises:
        ImportError: the peer is not installed (or cannot be loaded).
    """
    return importlib.import_module(name)


def missing(*names: str) -> str | None:
    """None when every peer in ``names`` imports, else the skip line for the first that does not.

    The line reads ``"pink not installed: pip install .[bench]"``.
    """
    for name in names:
        try:
            import_peer(name)
        except ImportError:
            return f"{name} not installed: pip install .[bench]"
    return None
