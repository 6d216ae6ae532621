"""Map database: one descriptor per map keyframe, equal to describing its projection directly."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from i3dslam.dataset import Dataset
from i3dslam.loc.database import MapDatabase
from i3dslam.loc.inputs import image_input, range_input, to_batch
from i3dslam.loc.map_build import (
    build_map_database,
    describe_sequence_images,
    describe_sequence_images_and_ranges,
)
from i3dslam.loc.map_keyframes import map_keyframe_poses, spaced_frame_indices
from i3dslam.models import get_model, tiny_model_config
from i3dslam.projection import range_projection


@pytest.fixture(scope="module")
def dataset(tiny_campus) -> Dataset:
    return Dataset.open(tiny_campus)


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    torch.set_num_threads(1)
    return get_model(tiny_model_config("i3dloc")).eval()


def test_spaced_frame_indices():
    xyz = np.zeros((50, 3))
    xyz[:, 0] = np.arange(50) * 0.3
    idx = spaced_frame_indices(xyz, 1.0)
    assert idx[0] == 0 and np.all(np.diff(xyz[idx, 0]) >= 1.0 - 1e-9)
    assert np.all(np.diff(xyz[idx, 0]) < 1.3) and len(spaced_frame_indices(xyz[:0], 1.0)) == 0


def test_database_describes_every_keyframe(dataset, model, tmp_path):
    db = build_map_database(dataset, model, spacing_m=2.0, batch_size=7, meta={"ckpt": "x.pt"})
    # at the height of the cameras the model was trained with, not the LiDAR's
    offset_m = db.meta["height_offset_m"]
    train_z = np.concatenate([s.poses_gt.positions_xyz[:, 2] for s in dataset.split("train")])
    lidar_z = np.median(dataset.lidar_poses.positions_xyz[:, 2])
    assert offset_m == pytest.approx(np.median(train_z) - lidar_z, abs=0.05) and offset_m < 0
    T_key = map_keyframe_poses(dataset.lidar_poses, 2.0, offset_m)
    assert len(db) == len(T_key) and np.allclose(db.T_world_key, T_key)
    assert np.allclose(
        T_key[:, 2, 3] - offset_m, map_keyframe_poses(dataset.lidar_poses, 2.0)[:, 2, 3]
    )
    assert np.allclose(np.linalg.norm(db.desc_db, axis=1), 1.0, atol=1e-5)
    assert db.meta["ckpt"] == "x.pt" and db.meta["model"] == "I3dLoc"
    assert db.meta["keyframes"] == "trajectory"  # auto: the dataset has its mapping poses
    y = range_input(range_projection(dataset.map_points(), T_key[3], 30.0, 64, 64))
    with torch.no_grad():
        direct = model.describe_ranges(to_batch([y]))[0].numpy()
    assert np.allclose(db.desc_db[3], direct, atol=1e-5)
    # the range images are kept for re-ranking (float16)
    assert db.range_db.shape == (len(T_key), 64, 64)
    assert np.allclose(db.range_db[3], y[0], atol=1e-3)
    loaded = MapDatabase.load(db.save(tmp_path / "db.npz"))
    assert np.array_equal(loaded.desc_db, db.desc_db) and loaded.meta["ckpt"] == "x.pt"
    assert np.array_equal(loaded.range_db, db.range_db)


def test_describe_sequence_images(dataset, model):
    seq = dataset.split("eval")[0]
    desc = describe_sequence_images(seq, model, [0, 5, 9], batch_size=2)
    assert desc.shape == (3, model.descriptor_dim) and desc.dtype == np.float32
    with torch.no_grad():
        direct = model.describe_images(to_batch([image_input(seq.load_image(5))]))[0].numpy()
    assert np.allclose(desc[1], direct, atol=1e-5)
    assert describe_sequence_images(seq, model, []).shape == (0, model.descriptor_dim)
    desc2, ranges = describe_sequence_images_and_ranges(seq, model, [0, 5, 9], batch_size=2)
    assert np.array_equal(desc2, desc) and ranges.shape == (3, 64, 64)
    with torch.no_grad():
        y_hat = model.transfer.image_to_range(to_batch([image_input(seq.load_image(9))]))
    assert np.allclose(ranges[2], y_hat[0, 0].numpy(), atol=1e-6)
    netvlad = get_model(tiny_model_config("netvlad")).eval()
    assert describe_sequence_images_and_ranges(seq, netvlad, [0])[1] is None
