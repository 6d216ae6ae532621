"""Grid map keyframes on a map's walkable ground, and ``map build`` on a map without poses."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial import cKDTree
from typer.testing import CliRunner

from i3dslam.cli import app
from i3dslam.errors import ConfigError, DataError
from i3dslam.geometry import T_LIDAR_CAM
from i3dslam.loc.database import MapDatabase
from i3dslam.loc.map_keyframes import GridKeyframeConfig, grid_keyframe_poses, ground_cells
from i3dslam.map_io import write_map_pcd
from i3dslam.models import get_model, save_checkpoint, tiny_model_config

runner = CliRunner(env={"COLUMNS": "200"})
BOX = (6.0, 11.0)  # the building's footprint, x and y (m)


def town_points(seed: int = 0) -> np.ndarray:
    """``[M, 3]``: a 20 x 20 m ground plane (z ~ 0) with a 5 x 5 x 6 m box building (walls
    and roof, no floor: scanned from outside), a few low outliers, and a 2 x 2 m canopy 1.2 m
    above the ground (under it: no room for the camera)."""
    rng = np.random.default_rng(seed)
    g = np.arange(0.05, 20.0, 0.1)
    gx, gy = np.meshgrid(g, g, indexing="ij")
    ground = np.stack([gx.ravel(), gy.ravel(), rng.normal(0, 0.01, gx.size)], axis=1)
    inside = np.all((ground[:, :2] > BOX[0]) & (ground[:, :2] < BOX[1]), axis=1)
    ground = ground[~inside]
    s = np.arange(BOX[0], BOX[1], 0.1)
    h = np.arange(0.0, 6.0, 0.1)
    sw, hw = np.meshgrid(s, h, indexing="ij")
    sw, hw = sw.ravel(), hw.ravel()
    walls = [np.stack([np.full_like(sw, c), sw, hw], 1) for c in BOX]
    walls += [np.stack([sw, np.full_like(sw, c), hw], 1) for c in BOX]
    rx, ry = np.meshgrid(s, s, indexing="ij")
    roof = np.stack([rx.ravel(), ry.ravel(), np.full(rx.size, 6.0)], 1)
    cx, cy = np.meshgrid(np.arange(14.0, 16.0, 0.1), np.arange(2.0, 4.0, 0.1), indexing="ij")
    canopy = np.stack([cx.ravel(), cy.ravel(), np.full(cx.size, 1.2)], 1)
    outliers = np.stack([rng.uniform(0, 20, 5), rng.uniform(0, 20, 5), np.full(5, -3.0)], 1)
    return np.concatenate([ground, *walls, roof, canopy, outliers]).astype(np.float32)


def test_grid_keyframes_on_the_ground_outside_the_building():
    config = GridKeyframeConfig(spacing_m=2.0, camera_height_m=1.5)
    T = grid_keyframe_poses(town_points(), config)
    xy, z = T[:, :2, 3], T[:, 2, 3]
    # at the carrying height over the ground (not over the outliers at -3 m nor the roof)
    assert np.allclose(z, 1.5, atol=0.05)
    assert np.allclose(T[:, :3, :3], T_LIDAR_CAM[:3, :3])  # yaw 0: looking along world x
    near_box = np.all((xy > BOX[0] - 0.5) & (xy < BOX[1] + 0.5), axis=1)
    under_canopy = (xy[:, 0] > 13.5) & (xy[:, 0] < 16.5) & (xy[:, 1] > 1.5) & (xy[:, 1] < 4.5)
    assert not near_box.any() and not under_canopy.any()
    # spacing as asked (off the grid only beside obstacles, one per 2 x 2 m square), and
    # every open place within one spacing of a keyframe
    dist, _ = cKDTree(xy).query(xy, k=2)
    assert np.mean(np.isclose(dist[:, 1], 2.0)) > 0.9 and dist[:, 1].min() >= config.cell_m
    assert len(np.unique(np.floor(xy / 2.0), axis=0)) == len(xy)
    probe = np.stack(np.meshgrid(np.arange(1, 19.0), np.arange(1, 19.0)), -1).reshape(-1, 2)
    open_probe = ~np.all((probe > BOX[0] - 1) & (probe < BOX[1] + 1), axis=1)
    assert cKDTree(xy).query(probe[open_probe])[0].max() <= 2.0
    assert len(T) > 60  # 100 bins, less the building's and the canopy's


def test_ground_reach_and_count_limits():
    rng = np.random.default_rng(1)
    x, y = rng.uniform(0, 20, 40000), rng.uniform(0, 10, 40000)
    ramp = np.stack([x, y, 0.1 * x], 1)  # a walkable slope rising 2 m
    cells, ground_z, walkable = ground_cells(ramp, GridKeyframeConfig(max_from_ground_m=1.0))
    assert walkable.any() and ground_z[walkable].max() <= ramp[:, 2].min() + 1.0
    assert ground_z[~walkable].min() > 0.9  # the upper half, out of reach
    with pytest.raises(ConfigError, match="exceed --max-keyframes 10"):
        grid_keyframe_poses(ramp, GridKeyframeConfig(max_keyframes=10))
    sparse = rng.uniform(0, 50, (30, 3))  # lone points: no dense ground anywhere
    with pytest.raises(DataError, match="no walkable ground"):
        grid_keyframe_poses(sparse, GridKeyframeConfig())


@pytest.fixture(scope="module")
def survey(tmp_path_factory):
    """A dataset folder holding only ``map/map.pcd`` (a survey), and a tiny checkpoint."""
    root = tmp_path_factory.mktemp("survey")
    write_map_pcd(root / "ds" / "map" / "map.pcd", town_points())
    torch.manual_seed(0)
    config = tiny_model_config()
    return root, save_checkpoint(root / "tiny.pt", get_model(config), config)


def test_map_build_from_a_map_alone(survey):
    root, ckpt = survey
    args = ["map", "build", "--data", str(root / "ds"), "--ckpt", str(ckpt), "--spacing", "2"]
    out = root / "db.npz"
    result = runner.invoke(app, [*args, "--camera-height", "1.5", "--out", str(out)])
    assert result.exit_code == 0, result.output
    db = MapDatabase.load(out)
    expected = grid_keyframe_poses(
        town_points(), GridKeyframeConfig(spacing_m=2.0, camera_height_m=1.5)
    )
    assert db.meta["keyframes"] == "grid" and db.meta["camera_height_m"] == 1.5
    assert len(db) == len(expected) and np.allclose(db.T_world_key[:, 2, 3], 1.5, atol=0.05)
    assert np.all(db.range_db.reshape(len(db), -1).max(axis=1) > 0)  # each one sees the map
    result = runner.invoke(app, [*args, "--keyframes", "trajectory", "--out", str(out) + "2"])
    assert result.exit_code == 1 and "lidar_poses.tum: file not found" in result.output
    assert "Traceback" not in result.output and len(result.output.strip().splitlines()) == 1
    result = runner.invoke(app, [*args, "--keyframes", "route", "--out", str(out) + "3"])
    assert result.exit_code == 1 and "--keyframes must be auto, trajectory or grid" in result.output


def test_map_build_without_ground_is_one_clear_error(survey, tmp_path):
    _, ckpt = survey
    rng = np.random.default_rng(2)
    write_map_pcd(tmp_path / "ds" / "map" / "map.pcd", rng.uniform(0, 50, (30, 3)))
    args = ["map", "build", "--data", str(tmp_path / "ds"), "--ckpt", str(ckpt)]
    result = runner.invoke(app, [*args, "--out", str(tmp_path / "db.npz")])
    assert result.exit_code == 1 and "Traceback" not in result.output, result.output
    assert "map.pcd: no walkable ground" in result.output
    assert not (tmp_path / "db.npz").exists()
