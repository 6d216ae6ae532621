"""Point-cloud map files: the binary PCD that ``map/map.pcd`` of every dataset uses."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import DataError


def write_map_pcd(path: str | Path, points_world: np.ndarray) -> Path:
    """Write map points ``[M, 3]`` (world frame, stored as float32) as a binary PCD file."""
    import open3d as o3d

    path = Path(path)
    points = np.ascontiguousarray(np.asarray(points_world, dtype=np.float32).reshape(-1, 3))
    if not len(points):
        raise DataError(f"{path}: refusing to write an empty map")
    path.parent.mkdir(parents=True, exist_ok=True)
    cloud = o3d.t.geometry.PointCloud(o3d.core.Tensor.from_numpy(points))
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        ok = o3d.t.io.write_point_cloud(str(path), cloud, write_ascii=False, compressed=False)
    if not ok:
        raise DataError(f"{path}: could not write the map")
    return path


def read_map_pcd(path: str | Path) -> np.ndarray:
    """Read a map written by ``write_map_pcd`` -> points ``[M, 3]`` float32, world frame.

    Raises ``DataError`` naming the file when it is missing, unreadable or malformed
    (open3d itself only warns and returns an empty cloud), holds no points, or holds
    non-finite coordinates.
    """
    import open3d as o3d

    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: map file not found")
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        cloud = o3d.t.io.read_point_cloud(str(path))
    if "positions" not in cloud.point or not len(cloud.point.positions):
        with path.open("rb") as f:
            head = f.read(4096)
        if b"\nPOINTS 0" in head and b"\nDATA" in head:
            raise DataError(f"{path}: map is empty (0 points)")
        raise DataError(f"{path}: not a readable PCD map (malformed or truncated)")
    points = cloud.point.positions.numpy().astype(np.float32, copy=False)
    if points.ndim != 2 or points.shape[1] != 3:
        raise DataError(f"{path}: expected points [M, 3], got shape {points.shape}")
    if not np.isfinite(points).all():
        raise DataError(f"{path}: map holds non-finite coordinates")
    return np.ascontiguousarray(points)
