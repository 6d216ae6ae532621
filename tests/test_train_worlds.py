"""Multi-world training data: world files concatenate, worlds never mix in tuples."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from i3dslam.errors import DataError
from i3dslam.train.sampler import TupleSampler, hard_negative_candidates
from i3dslam.train.steps import choose_negatives
from i3dslam.train.tuples import TrainingSamples
from i3dslam.train.worlds import gather_samples, read_world, synthetic_world


def _write_world(path, seed: int, split: str = "train", n: int = 40):
    samples = synthetic_world(n, 4, size=16, n_rotations=4, seed=seed)
    samples.save(path, f"key{seed}")
    with np.load(path) as f:  # add the meta json the sample generator writes
        arrays = dict(f)
    np.savez(
        path, meta=np.array(json.dumps({"world": "campus", "seed": seed, "split": split})), **arrays
    )
    return path


@pytest.fixture()
def two_worlds(tmp_path):
    folder = tmp_path / "worlds"
    folder.mkdir()
    for seed in (1, 2):  # both worlds' samples sit at the same coordinates
        _write_world(folder / f"campus_{seed}.npz", seed)
    samples, key, metas = gather_samples([folder], load_dataset=None)
    return samples, key, metas


def test_world_files_concatenate_with_a_world_index(two_worlds):
    samples, key, metas = two_worlds
    assert len(samples) == 80 and samples.world_names == ["campus_1", "campus_2"]
    assert (samples.world_index == np.repeat([0, 1], 40)).all()
    assert samples.images.dtype == np.uint8 and samples.ranges.dtype == np.float16
    assert len(set(samples.sequence_index[:40]) & set(samples.sequence_index[40:])) == 0
    assert [m["seed"] for m in metas] == [1, 2] and len(key) == 16


def test_tuples_never_pair_places_of_different_worlds(two_worlds):
    samples, _, _ = two_worlds
    sampler = TupleSampler(samples, d_pos_m=2.0, d_neg_m=4.0, n_rot=1, n_pos=2, n_neg=3)
    t = sampler.sample(sampler.anchors, np.random.default_rng(0))
    world, xyz = samples.world_index, samples.positions_xyz
    a, pos, neg = t.anchor[0], t.positives[0], t.negatives[0]
    assert (world[pos] == world[a][:, None]).all()  # positives: the anchor's world only
    same = world[neg] == world[a][:, None]
    d = np.linalg.norm(xyz[neg] - xyz[a][:, None], axis=2)
    assert (d[same] > 4.0).all() and (~same).any()  # other worlds' samples are negatives
    # the same coordinates in another world are a negative, never a positive
    twin = a[0] + 40 if world[a[0]] == 0 else a[0] - 40
    assert np.allclose(xyz[twin], xyz[a[0]]) and sampler.is_negative(a[0], twin)
    hard = hard_negative_candidates(
        sampler,
        *(np.random.default_rng(1).normal(size=(2, len(samples), 8)).astype(np.float32)),
        pool=5,
    )
    for i, h in enumerate(hard):
        assert sampler.is_negative(np.full(len(h), i), h).all()


def test_in_batch_negatives_respect_the_mask():
    g = torch.Generator().manual_seed(0)
    anchor, cand = torch.randn(4, 8, generator=g), torch.randn(6, 8, generator=g)
    mask = torch.ones(4, 6, dtype=torch.bool)
    mask[0, :5] = False  # anchor 0: only candidate 5
    mask[3] = False  # anchor 3: none
    idx, keep = choose_negatives(anchor, cand, mask, torch.rand(4, 6, generator=g), 3)
    assert keep.tolist() == [0, 1, 2] and idx.shape == (3, 3)
    assert (idx[0] == 5).all() and all(mask[k, idx[r]].all() for r, k in enumerate(keep))
    nearest = torch.cdist(anchor[1:2], cand).argmin()
    assert idx[1, 0] == nearest  # the first negative is the hardest


def test_test_worlds_are_refused_and_old_caches_load(tmp_path):
    with pytest.raises(DataError, match="test-split world"):
        read_world(_write_world(tmp_path / "campus_9.npz", 9, split="test"))
    with pytest.raises(DataError, match="test-split world"):
        gather_samples([tmp_path], load_dataset=None)
    _, metas = gather_samples([tmp_path], load_dataset=None, allow_test=True)[1:]
    assert metas[0]["split"] == "test"  # evaluation (eval/bench_general.py) may read them
    (tmp_path / "campus_9.npz").unlink()
    old = synthetic_world(12, 2, size=16, n_rotations=4)
    names = json.dumps({"sequences": old.sequence_names, "conditions": old.condition_names})
    np.savez(
        tmp_path / "old.npz",
        key=np.array("k"),
        names=np.array(names),
        images=old.images,
        ranges=old.ranges,
        positions_xyz=old.positions_xyz,
        sequence_index=old.sequence_index,
        frame_index=old.frame_index,
        condition=old.condition,
        rotations_deg=old.rotations_deg,
    )
    loaded = TrainingSamples.load(tmp_path / "old.npz", "k")
    assert (loaded.world_index == 0).all() and np.array_equal(loaded.images, old.images)
    world, _ = read_world(tmp_path / "old.npz")
    assert isinstance(world.images, np.memmap) and np.array_equal(world.ranges, old.ranges)
