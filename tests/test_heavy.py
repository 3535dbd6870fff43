"""open3d loads through cstr's importer even where the system lacks libusb."""

from __future__ import annotations

import numpy as np

from cstr.cli.heavy import import_open3d


def test_import_open3d_gives_a_working_module() -> None:
    o3d = import_open3d()
    assert import_open3d() is o3d  # imported once
    points = np.random.default_rng(0).normal(size=(10, 3))
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    np.testing.assert_allclose(np.asarray(cloud.points), points)
