"""LiDAR simulator: ranges against analytic geometry, beam layout, map accumulation, PCD I/O."""

from __future__ import annotations

import numpy as np
import pytest

from i3dslam.config import LidarConfig
from i3dslam.errors import DataError
from i3dslam.geometry import make_pose
from i3dslam.map_io import read_map_pcd, write_map_pcd
from i3dslam.sim.lidar import (
    SpinningLidar,
    accumulate_map,
    get_lidar,
    raycasting_scene,
)
from i3dslam.sim.materials import Material
from i3dslam.sim.mesh import MeshBuilder

ROOM_LO = np.array([-10.0, -6.0, -3.0])
ROOM_HI = np.array([10.0, 6.0, 3.0])


def room_scene():
    builder = MeshBuilder()
    builder.add_box((ROOM_LO + ROOM_HI) / 2, ROOM_HI - ROOM_LO, Material.WALL_PAINT)
    return raycasting_scene([builder.build()])


def ground_scene(z_m: float):
    builder = MeshBuilder()
    corners = np.array([[-1e3, -1e3, z_m], [1e3, -1e3, z_m], [1e3, 1e3, z_m], [-1e3, 1e3, z_m]])
    builder.add_quad(corners, Material.ASPHALT)
    return raycasting_scene([builder.build()])


def range_to_room_walls(origin: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """Distance along unit ``dirs`` ``[N, 3]`` from ``origin`` inside the room to its walls."""
    with np.errstate(divide="ignore"):
        t = np.where(dirs > 0, (ROOM_HI - origin) / dirs, (ROOM_LO - origin) / dirs)
    return np.where(dirs != 0, t, np.inf).min(axis=1)


def rotated_pose(yaw_rad: float, t: np.ndarray) -> np.ndarray:
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return make_pose(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), t)


def test_factory_matches_config():
    config = LidarConfig(range_noise_m=0.0, max_range_m=50.0)
    lidar = get_lidar(config)
    assert lidar.n_beams == 16 and lidar.n_azimuths == 1800 and lidar.n_rays == 28_800
    assert lidar.max_range_m == 50.0 and lidar.range_noise_m == 0.0
    assert lidar.directions_lidar.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(lidar.directions_lidar, axis=1), 1.0, atol=1e-6)


def test_noise_free_ranges_match_analytic_room():
    lidar = SpinningLidar(range_noise_m=0.0)
    T_world_lidar = rotated_pose(0.4, np.array([1.0, 0.5, 0.2]))
    points = lidar.scan(room_scene(), T_world_lidar, np.random.default_rng(0))
    assert points.dtype == np.float32 and points.shape == (lidar.n_rays, 3)  # closed room
    range_m = np.linalg.norm(points.astype(np.float64), axis=1)
    dirs_world = (points / range_m[:, None]) @ T_world_lidar[:3, :3].T
    expected = range_to_room_walls(T_world_lidar[:3, 3], dirs_world)
    np.testing.assert_allclose(range_m, expected, atol=1e-4)
    # The first ray looks along lidar +x at the lowest beam; the lidar frame is x fwd, z up.
    np.testing.assert_allclose(points[0] / range_m[0], lidar.directions_lidar[0], atol=1e-6)
    assert points[0, 2] < 0.0


def test_range_noise_is_gaussian_with_configured_std():
    lidar = SpinningLidar(range_noise_m=0.03)
    T_world_lidar = rotated_pose(-1.0, np.array([-2.0, 1.0, 0.0]))
    points = lidar.scan(room_scene(), T_world_lidar, np.random.default_rng(1))
    range_m = np.linalg.norm(points.astype(np.float64), axis=1)
    dirs_world = (points / range_m[:, None]) @ T_world_lidar[:3, :3].T
    residual = range_m - range_to_room_walls(T_world_lidar[:3, 3], dirs_world)
    assert abs(residual.mean()) < 4 * 0.03 / np.sqrt(len(residual))
    assert abs(residual.std() / 0.03 - 1.0) < 0.03


def test_beam_layout():
    lidar = SpinningLidar(range_noise_m=0.0)
    points = lidar.scan(room_scene(), np.eye(4), np.random.default_rng(0)).astype(np.float64)
    range_m = np.linalg.norm(points, axis=1)
    elevation_deg = np.degrees(np.arcsin(points[:, 2] / range_m))
    beams = np.unique(np.round(elevation_deg, 3))
    assert len(beams) == 16
    assert beams.min() == pytest.approx(-15.0, abs=1e-3)
    assert beams.max() == pytest.approx(15.0, abs=1e-3)
    azimuth_deg = np.degrees(np.arctan2(points[:, 1], points[:, 0])) % 360.0
    lowest = np.round(elevation_deg, 3) == beams[0]
    assert len(np.unique(np.round(azimuth_deg[lowest] / 0.2).astype(int) % 1800)) == 1800


def test_max_and_min_range_and_sky():
    # Flat ground 1.8 m below: beam at -1 deg hits it at 103 m, upward beams see only sky.
    lidar = SpinningLidar(min_range_m=7.5, max_range_m=100.0, range_noise_m=0.0)
    points = lidar.scan(ground_scene(-1.8), np.eye(4), np.random.default_rng(0))
    range_m = np.linalg.norm(points, axis=1)
    assert range_m.max() <= 100.0 and range_m.min() >= 7.5
    # Beams -13 .. -3 deg (8.0 .. 34 m) return every azimuth; -15 (6.95 m) is too near.
    assert len(points) == 6 * 1800
    np.testing.assert_allclose(points[:, 2], -1.8, atol=1e-4)


def test_accumulate_map_is_deterministic_and_voxelized():
    scene = room_scene()
    lidar = SpinningLidar()
    T_world_lidar = np.stack(
        [rotated_pose(0.3 * k, np.array([k - 3.0, 0.2, 0.0])) for k in range(6)]
    )
    done: list[int] = []
    map_a = accumulate_map(scene, T_world_lidar, lidar, 0.2, seed=7, progress=done.append)
    map_b = accumulate_map(scene, T_world_lidar, lidar, 0.2, seed=7)
    map_c = accumulate_map(scene, T_world_lidar, lidar, 0.2, seed=8)
    assert done == [1] * 6  # one increment per scan
    assert map_a.dtype == np.float32 and map_a.shape[1] == 3
    assert map_a.tobytes() == map_b.tobytes()
    assert map_a.shape != map_c.shape or not np.array_equal(map_a, map_c)
    # Sorted lexicographically; at most one point per voxel; all on the walls (within noise).
    assert np.array_equal(
        np.lexsort((map_a[:, 2], map_a[:, 1], map_a[:, 0])), np.arange(len(map_a))
    )
    voxels = np.floor(map_a.astype(np.float64) / 0.2).astype(np.int64)
    assert len(np.unique(voxels, axis=0)) == len(map_a)
    dist_to_wall = np.minimum(np.abs(map_a - ROOM_LO), np.abs(map_a - ROOM_HI)).min(axis=1)
    assert dist_to_wall.max() < 0.15
    assert len(map_a) < 6 * lidar.n_rays


def test_pcd_round_trip(tmp_path):
    points = np.random.default_rng(0).normal(size=(500, 3)).astype(np.float32) * 50
    path = write_map_pcd(tmp_path / "map" / "map.pcd", points)
    assert path.is_file()
    assert read_map_pcd(path).tobytes() == points.tobytes()


def test_pcd_errors_name_the_file(tmp_path):
    with pytest.raises(DataError, match="missing.pcd"):
        read_map_pcd(tmp_path / "missing.pcd")
    garbage = tmp_path / "garbage.pcd"
    garbage.write_text("this is not a point cloud\n")
    with pytest.raises(DataError, match="garbage.pcd.*malformed"):
        read_map_pcd(garbage)
    truncated = tmp_path / "truncated.pcd"
    write_map_pcd(truncated, np.ones((100, 3), np.float32))
    truncated.write_bytes(truncated.read_bytes()[:-20])
    with pytest.raises(DataError, match="truncated.pcd"):
        read_map_pcd(truncated)
    empty = tmp_path / "empty.pcd"
    empty.write_text(
        "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
        "WIDTH 0\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 0\nDATA binary\n"
    )
    with pytest.raises(DataError, match="empty.pcd.*empty"):
        read_map_pcd(empty)
    with pytest.raises(DataError, match="empty"):
        write_map_pcd(tmp_path / "none.pcd", np.zeros((0, 3), np.float32))
