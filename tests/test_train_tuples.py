"""Training samples: rotations by roll match re-projection, tuples obey D_pos / D_neg, cache."""

from __future__ import annotations

import numpy as np
import pytest

from i3dslam.dataset import Dataset
from i3dslam.geometry import R_world_cam_from_yaw_pitch_roll, make_pose
from i3dslam.loc.inputs import image_input
from i3dslam.projection import MapProjector, roll_equirect, yaw_rotated
from i3dslam.train.config import DataConfig
from i3dslam.train.sampler import TupleSampler
from i3dslam.train.tuples import (
    TrainingSamples,
    build_training_samples,
    cache_key,
    fine_factor,
    load_training_samples,
    nearest_return_pool,
)

DATA = DataConfig(sample_spacing_m=0.5, d_pos_m=2.0, d_neg_m=4.0)


@pytest.fixture(scope="module")
def dataset(tiny_campus) -> Dataset:
    return Dataset.open(tiny_campus)


@pytest.fixture(scope="module")
def samples(dataset) -> TrainingSamples:
    return build_training_samples(dataset, DATA)


def test_fine_projection_pools_to_coarse_and_rolls_like_a_yaw_turn(dataset):
    projector = MapProjector(dataset.map_points())
    T = dataset.split("train")[0].poses_gt.T_world_cam[10]
    level = make_pose(R_world_cam_from_yaw_pitch_roll(0.7, 0.0, 0.0), T[:3, 3])
    f = fine_factor(64, 12)
    assert f == 3 and (64 * f) % 12 == 0
    fine = projector.project(level, 30.0, 64, f * 64)
    assert np.array_equal(nearest_return_pool(fine, f), projector.project(level, 30.0, 64, 64))
    for yaw_deg in (30.0, 150.0):
        rolled = nearest_return_pool(roll_equirect(fine, np.radians(yaw_deg)), f)
        turned = projector.project(yaw_rotated(level, np.radians(yaw_deg)), 30.0, 64, 64)
        # the same pixels up to bearings that sit on a column border (float rounding)
        assert np.mean(np.abs(rolled - turned) > 1e-3) < 0.01


def test_samples_hold_rotated_pairs(dataset, samples):
    R = len(DATA.rotations_deg)
    assert samples.images.shape[1:] == (R, 3, 64, 64) and samples.ranges.shape[1:] == (R, 1, 64, 64)
    assert samples.condition_names == sorted({s.meta.condition for s in dataset.split("train")})
    seq = dataset.split("train")[samples.sequence_index[3]]
    assert samples.condition[3] == samples.condition_names.index(seq.meta.condition)
    rgb = seq.load_image(int(samples.frame_index[3]))
    want = np.round(image_input(roll_equirect(rgb, np.radians(90.0))) * 255)
    assert np.abs(samples.images[3, 3].astype(float) - want).max() <= 1
    ranges = samples.range_batch(np.array([3]), np.array([0]))
    assert (
        ranges.dtype == np.float32 and 0 <= ranges.min() and ranges.max() <= 1 and ranges.max() > 0
    )


def test_tuples_respect_distances_and_traversals(samples):
    sampler = TupleSampler(samples, DATA.d_pos_m, DATA.d_neg_m, n_rot=2, n_pos=1, n_neg=3)
    rng = np.random.default_rng(0)
    t = sampler.sample(sampler.anchors, rng)
    xyz, seq = samples.positions_xyz, samples.sequence_index
    a = t.anchor[0]
    d_pos = np.linalg.norm(xyz[t.positives[0][:, 0]] - xyz[a], axis=1)
    d_neg = np.linalg.norm(xyz[t.negatives[0]] - xyz[a][:, None], axis=2)
    assert (d_pos <= DATA.d_pos_m).all() and (seq[t.positives[0][:, 0]] != seq[a]).all()
    assert (d_neg > DATA.d_neg_m).all()
    assert (t.rotated[0] == a[:, None]).all() and (t.rotated[1] != t.anchor[1][:, None]).all()
    assert t.rotated[1].shape == (len(a), 2)


def test_cache_round_trip_and_key(dataset, samples, tmp_path):
    key = cache_key(dataset, DATA, 64)
    path = samples.save(tmp_path / "s.npz", key)
    loaded = TrainingSamples.load(path, key)
    assert (
        np.array_equal(loaded.images, samples.images)
        and loaded.condition_names == samples.condition_names
    )
    assert (
        TrainingSamples.load(path, cache_key(dataset, DATA.model_copy(update={"d_pos_m": 1.0}), 64))
        is None
    )
    assert load_training_samples(dataset, DATA, path).images.shape == samples.images.shape
