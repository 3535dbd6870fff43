"""Importers for heavy optional libraries that need help to load.

open3d's wheels link against ``libusb-1.0.so.0``, which minimal systems lack;
the ``libusb-package`` wheel ships that library, and loading it into the
process first lets ``import open3d`` find it (DESIGN.md, "Known traps").
"""

from __future__ import annotations

import ctypes
import functools
from types import ModuleType

__all__ = ["import_open3d"]


@functools.cache
def import_open3d() -> ModuleType:
    """Import and return open3d, preloading the libusb shipped by ``libusb-package``.

    Returns:
        The ``open3d`` module.

    Raises:
        ImportError: open3d (or the libusb it needs) cannot be loaded; the
            message says which.
    """
    try:
        import libusb_package

        library = libusb_package.get_library_path()
        if library is not None:
            ctypes.CDLL(str(library))
    except (ImportError, OSError):
        pass  # fall back to a system libusb, if any
    try:
        import open3d
    except OSError as err:  # a shared library open3d links against is missing
        raise ImportError(
            f"open3d cannot be loaded: {err} (install the 'libusb-package' wheel or the "
            "system package libusb-1.0-0)"
        ) from err
    return open3d
