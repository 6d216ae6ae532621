"""Smaller model inputs from stored samples, and the held-out recall that picks an epoch."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import yaml

from i3dslam.config import CONFIG_DIR
from i3dslam.errors import DataError
from i3dslam.models import get_model, load_checkpoint
from i3dslam.train import TrainConfig, train
from i3dslam.train.tuples import nearest_return_pool
from i3dslam.train.validate import map_and_queries, sample_recall, validation_summary
from i3dslam.train.worlds import concat_samples, synthetic_world


def test_pooled_batches_are_area_means_and_nearest_returns():
    samples = synthetic_world(6, 2, size=16, n_rotations=4, seed=3)
    samples.ranges[0, 0, 0, :2, :2] = [[0.0, 0.4], [0.2, 0.0]]  # holes stay out of the min
    samples.ranges[1, 0, 0, :2, :2] = 0.0  # all empty -> empty
    small = samples.at_input_size(8)
    assert samples.at_input_size(16) is samples and small.images is samples.images
    idx, rot = np.array([0, 1, 2]), np.array([0, 0, 3])
    x, y = small.image_batch(idx, rot), small.range_batch(idx, rot)
    assert x.shape == (3, 3, 8, 8) and y.shape == (3, 1, 8, 8)
    full = samples.image_batch(idx, rot)
    assert np.allclose(x, full.reshape(3, 3, 8, 2, 8, 2).mean(axis=(3, 5)), atol=1e-6)
    assert y[0, 0, 0, 0] == pytest.approx(0.2, abs=1e-3) and y[1, 0, 0, 0] == 0.0
    # pooling rows and columns nests like the column pooling of the sample cache
    r = samples.range_batch(idx, rot)[2, 0]
    cols = nearest_return_pool(r, 2)  # [16, 8]
    rows = nearest_return_pool(np.ascontiguousarray(cols.T), 2).T  # [8, 8]
    assert np.allclose(y[2, 0], rows)
    with pytest.raises(DataError, match="cannot feed a 12x12 model"):
        samples.at_input_size(12)


def test_single_traversal_worlds_split_into_map_and_queries():
    one = synthetic_world(10, 1, size=16, n_rotations=4, seed=1)
    two = synthetic_world(10, 2, size=16, n_rotations=4, seed=2)
    samples = concat_samples([one, two], ["multistory_1", "campus_2"])
    db, q = map_and_queries(samples, 0)
    assert db.tolist() == [0, 2, 4, 6, 8] and q.tolist() == [1, 3, 5, 7, 9]
    db, q = map_and_queries(samples, 1)
    seq = samples.sequence_index
    assert len(set(seq[db])) == 1 and not set(seq[db]) & set(seq[q]) and len(db) + len(q) == 10


def test_recall_of_a_model_and_its_summary_per_world_type():
    torch.manual_seed(0)
    config = TrainConfig.model_validate(yaml.safe_load((CONFIG_DIR / "train/tiny.yaml").open()))
    model = get_model(config.model.model_copy(update={"height": 32, "width": 32}), "cpu")
    worlds = [synthetic_world(12, 2, size=64, n_rotations=4, seed=s) for s in (1, 2, 3)]
    samples = concat_samples(worlds, ["campus_1", "campus_2", "multistory_3"])
    recall = sample_recall(model, samples, radius_m=(2.0, 100.0))
    assert set(recall) == {"campus_1", "campus_2", "multistory_3", "mean"}
    for row in list(recall.values())[:3]:
        assert row["recall@1_100m"] == 1.0 and row["recall@1%_100m"] == 1.0  # any map sample
        assert row["recall@1_2m"] <= row["recall@1%_2m"] and row["same_storey"] == 1.0
        assert row["recall@1"] == row["recall@1_2m"]
    summary = validation_summary(recall)
    campus = (recall["campus_1"]["recall@1"] + recall["campus_2"]["recall@1"]) / 2
    assert summary["campus"] == pytest.approx(campus)
    assert summary["score"] == pytest.approx((campus + recall["multistory_3"]["recall@1"]) / 2)


def test_training_with_validation_keeps_the_best_epoch(tmp_path):
    worlds = [
        synthetic_world(24, 4, size=64, seed=s).save(tmp_path / f"campus_{s}.npz", "k")
        for s in (1, 2)
    ]
    val = synthetic_world(16, 2, size=64, seed=5).save(tmp_path / "campus_5.npz", "k")
    raw = yaml.safe_load((CONFIG_DIR / "train/tiny.yaml").open())
    raw["model"] |= {"height": 32, "width": 32}  # from 64x64 samples
    raw["model"]["spherical"]["grids"] = [[16, 32], [8, 16]]
    raw["transfer_stage"] |= {"epochs": 1, "samples_per_epoch": 8}
    raw["descriptor_stage"] |= {"epochs": 3, "samples_per_epoch": 8}
    raw["tuples"] |= {"mine_every": 2}
    config = TrainConfig.model_validate(raw)
    out = train(worlds, config, tmp_path / "m.pt", val_data=[val])
    model, _, extra = load_checkpoint(out)
    scores = [h["val"]["score"] for h in extra["history"] if "val" in h]
    assert len(scores) == 3 and model.height == 32
    best = max(range(3), key=lambda k: (scores[k], k))
    assert extra["best_epoch"] == best and extra["val"]["score"] == scores[best]
    best_model, _, _ = load_checkpoint(tmp_path / "m_best.pt")
    for a, b in zip(model.state_dict().values(), best_model.state_dict().values()):
        assert torch.equal(a, b)


def test_images_pool_to_their_own_size():
    samples = synthetic_world(4, 2, size=16, n_rotations=2, seed=5)
    mixed = samples.at_input_size(4, image_size=8)  # a model with image_scale 2
    idx, rot = np.array([0, 3]), np.array([1, 0])
    x, y = mixed.image_batch(idx, rot), mixed.range_batch(idx, rot)
    assert x.shape == (2, 3, 8, 8) and y.shape == (2, 1, 4, 4)
    assert np.allclose(x, samples.at_input_size(8).image_batch(idx, rot))
    assert np.allclose(y, samples.at_input_size(4).range_batch(idx, rot))
