"""LiDAR maps in: LAS/LAZ written by laspy, PLY/PCD by open3d, E57 by pye57.

The commands (`map import`) run through
``i3dslam/cli/importers.py``.
"""

import laspy
import numpy as np
import pytest
from typer.testing import CliRunner

from i3dslam.cli import app
from i3dslam.errors import DataError
from i3dslam.geometry import make_pose
from i3dslam.io.pointcloud import import_map, iter_point_chunks, voxelize_chunks
from i3dslam.map_io import read_map_pcd

runner = CliRunner(env={"COLUMNS": "200"})


def cloud(n=5000, seed=0):
    """``[n, 3]`` points on a 20 m x 20 m ground plane and one wall, millimetre-quantized."""
    rng = np.random.default_rng(seed)
    points = rng.uniform([0, 0, 0], [20, 20, 0.05], (n, 3))
    points[: n // 4, 2] = rng.uniform(0, 3, n // 4)
    points[: n // 4, 0] = 10.0
    return np.round(points, 3)


def write_las(path, points, offsets=(0.0, 0.0, 0.0)):
    header = laspy.LasHeader(point_format=3, version="1.2")
    header.scales, header.offsets = [0.001] * 3, list(offsets)
    las = laspy.LasData(header)
    las.x, las.y, las.z = points[:, 0], points[:, 1], points[:, 2]
    las.write(str(path))
    return path


def write_open3d(path, points):
    import open3d as o3d

    pc = o3d.t.geometry.PointCloud(o3d.core.Tensor(points.astype(np.float32)))
    assert o3d.t.io.write_point_cloud(str(path), pc)
    return path


def write_e57(path, points):
    import pye57

    e57 = pye57.E57(str(path), mode="w")
    e57.write_scan_raw(
        {"cartesianX": points[:, 0], "cartesianY": points[:, 1], "cartesianZ": points[:, 2]}
    )
    del e57
    return path


def reference_voxels(points, voxel_m):
    """Voxel centroids by a plain one-shot group-by (sorted by x, y, z)."""
    keys = np.floor(points / voxel_m).astype(np.int64)
    _, inverse = np.unique(keys, axis=0, return_inverse=True)
    counts = np.bincount(inverse)
    sums = np.stack([np.bincount(inverse, points[:, k]) for k in range(3)], axis=1)
    return sums / counts[:, None]


def same_cloud(a, b, atol=1e-4):
    """Equal point sets up to ``atol`` (order-free: near-equal keys may sort either way)."""
    a, b = (np.round(np.asarray(p, np.float64) / atol).astype(np.int64) for p in (a, b))
    if a.shape != b.shape:
        return False
    a, b = (p[np.lexsort(p.T[::-1])] for p in (a, b))
    return np.abs(a - b).max() <= 1


def test_chunked_voxels_equal_one_pass():
    points = cloud()
    want = reference_voxels(points, 0.5)
    got, n = voxelize_chunks(iter(np.array_split(points, 7)), 0.5, "x")
    assert n == len(points) and same_cloud(got, want)
    idx = np.floor(got.astype(np.float64) / 0.5).astype(np.int64)
    assert (np.diff(idx[:, 0]) >= 0).all()  # voxel order


@pytest.mark.parametrize("suffix", [".las", ".laz", ".ply", ".pcd", ".e57"])
def test_formats_import_the_same_map(tmp_path, suffix):
    points = cloud()
    writer = {".las": write_las, ".laz": write_las, ".e57": write_e57}.get(suffix, write_open3d)
    path = writer(tmp_path / f"map{suffix}", points)
    chunks = list(iter_point_chunks(path, chunk_points=1000))
    assert sum(len(c) for c in chunks) == len(points)
    assert same_cloud(np.concatenate(chunks), points)
    out = import_map(path, tmp_path / "ds", voxel_m=0.5)
    assert same_cloud(read_map_pcd(out), reference_voxels(points, 0.5))


def test_transform_and_poses_move_together(tmp_path):
    from helpers import toy_trajectory

    from i3dslam.dataset import Dataset
    from i3dslam.geometry import read_tum, write_tum

    points = cloud()
    T_world_map = make_pose(np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]]), np.array([5, -2, 1]))
    (tmp_path / "T.txt").write_text("\n".join(" ".join(map(str, r)) for r in T_world_map))
    traj = toy_trajectory(4)
    write_tum(tmp_path / "poses.tum", traj)
    import_map(
        write_las(tmp_path / "m.las", points),
        tmp_path / "ds",
        0.5,
        tmp_path / "T.txt",
        tmp_path / "poses.tum",
    )
    moved = points @ T_world_map[:3, :3].T + T_world_map[:3, 3]
    got = read_map_pcd(tmp_path / "ds" / "map" / "map.pcd")
    assert same_cloud(got, reference_voxels(moved, 0.5))
    lidar = read_tum(tmp_path / "ds" / "map" / "lidar_poses.tum")
    assert np.allclose(lidar.T_world_cam, T_world_map @ traj.T_world_cam, atol=1e-6)
    alone = Dataset.open(tmp_path / "ds")  # a map alone: no traversals yet, `map build` runs
    assert not alone.sequences and len(alone.lidar_poses) == len(traj)


def test_bad_maps_give_one_clear_error(tmp_path):
    empty = write_las(tmp_path / "empty.las", np.zeros((0, 3)))
    with pytest.raises(DataError, match=r"empty.las: LAS file has no points"):
        import_map(empty, tmp_path / "ds")
    junk = tmp_path / "junk.las"
    junk.write_bytes(b"LASF" + b"\x00" * 50)
    with pytest.raises(DataError, match=r"junk.las: not a readable LAS/LAZ file"):
        import_map(junk, tmp_path / "ds")
    bad_ply = tmp_path / "bad.ply"
    bad_ply.write_text("ply\nformat ascii 1.0\nelement vertex 3\nend_header\n")
    with pytest.raises(DataError, match=r"bad.ply: truncated: the header declares 3 points"):
        import_map(bad_ply, tmp_path / "ds")
    with pytest.raises(DataError, match=r"m.obj: map file not found"):
        import_map(tmp_path / "m.obj", tmp_path / "ds")
    (tmp_path / "m.obj").write_text("v 0 0 0\n")
    with pytest.raises(DataError, match=r"m.obj: unknown map format"):
        import_map(tmp_path / "m.obj", tmp_path / "ds")
    las = write_las(tmp_path / "ok.las", cloud())
    (tmp_path / "T.txt").write_text("2 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n")
    with pytest.raises(DataError, match=r"T.txt: not a rigid transform"):
        import_map(las, tmp_path / "ds", transform=tmp_path / "T.txt")
    (tmp_path / "T.txt").write_text("1 0 0\n0 1 0\n")
    with pytest.raises(DataError, match=r"T.txt: expected a 4x4 matrix, got 2x3"):
        import_map(las, tmp_path / "ds", transform=tmp_path / "T.txt")
    utm = [500000.0, 5e6, 0.0]
    far = write_las(tmp_path / "utm.las", cloud() + utm, offsets=utm)
    with pytest.raises(DataError, match=r"utm.las: map extends beyond .* --transform"):
        import_map(far, tmp_path / "ds", voxel_m=0.1)


def test_cli_map_import(tmp_path):
    las = write_las(tmp_path / "m.laz", cloud())
    result = runner.invoke(
        app, ["map", "import", str(las), "--voxel", "0.5", "--out", str(tmp_path / "ds")]
    )
    assert result.exit_code == 0, result.output
    assert len(read_map_pcd(tmp_path / "ds" / "map" / "map.pcd")) == len(
        reference_voxels(cloud(), 0.5)
    )
    result = runner.invoke(app, ["map", "import", str(tmp_path / "none.las"), "--out", "x"])
    assert result.exit_code == 1 and "none.las: map file not found" in result.output
