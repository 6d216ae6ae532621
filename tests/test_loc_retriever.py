"""``Retriever``: search radius, re-ranking, global fallback and the prior's sigma."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from oracle import OracleModel

from i3dslam.backend import BackendConfig, PositionPrediction
from i3dslam.config import load_config
from i3dslam.errors import ConfigError
from i3dslam.loc.config import LocalizeConfig, RetrievalConfig
from i3dslam.loc.database import MapDatabase, Retrieval
from i3dslam.loc.recall import recall
from i3dslam.loc.retriever import Retriever, distinct_margin, prior_sigma_m
from i3dslam.models.base import DescriptorModel


class RangeModel(DescriptorModel):
    """Predicts range images of the database's size (so re-ranking applies); describes
    nothing itself: the tests hand descriptors and range images to the retriever."""

    has_transfer = True

    def __init__(self, descriptor_dim: int):
        super().__init__(8, 8, descriptor_dim)

    def _describe_images(self, x: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError


def _range_db(n: int = 20, seed: int = 0) -> tuple[MapDatabase, np.ndarray]:
    """``n`` map keyframes 10 m apart on a line with random unit descriptors ``[n, 4]`` and
    random range images ``[n, 8, 8]``."""
    rng = np.random.default_rng(seed)
    desc = rng.normal(size=(n, 4)).astype(np.float32)
    desc /= np.linalg.norm(desc, axis=1, keepdims=True)
    T_world_key = np.tile(np.eye(4), (n, 1, 1))
    T_world_key[:, 0, 3] = 10.0 * np.arange(n)
    ranges = rng.uniform(1.0, 30.0, size=(n, 8, 8)).astype(np.float32)
    return MapDatabase(desc, T_world_key, range_db=ranges), ranges


@pytest.mark.parametrize("fallback", [True, False])
def test_unconfident_local_query_falls_back_to_the_whole_map(campus, oracle_db, fallback):
    """A wrong estimate 30 m off: nothing in its radius matches, the global answer is right."""
    db, keys = oracle_db
    seq = campus.sequences["train_00_sunny_noon"]
    config = RetrievalConfig(search="local", global_fallback=fallback, max_descriptor_distance=0.5)
    retriever = Retriever(db, OracleModel(seq, keys), config)
    truth = seq.poses_gt.positions_xyz[5]
    wrong = PositionPrediction(truth + [30.0, 0.0, 0.0], np.eye(3))
    info = retriever.query(*retriever.describe(seq.load_image(5)), wrong)
    if fallback:
        assert info.mode == "global" and info.radius_m is None
        assert np.linalg.norm(info.prior.position_world_m - truth) < 2.0
        assert config.prior_sigma.sigma_min_m <= info.prior.sigma_m
    else:
        assert info.mode == "local" and info.prior is None
        assert info.radius_m == config.search_radius_min_m  # 3 sigma of 1 m, clipped up


def test_local_search_stays_within_the_radius():
    db, ranges = _range_db()
    config = RetrievalConfig(search="local", rerank={"top_k": 0})
    retriever = Retriever(db, RangeModel(4), config)
    prediction = PositionPrediction(np.array([50.0, 0.0, 0.0]), 100.0 * np.eye(3))
    info = retriever.query(db.desc_db[5], ranges[5], prediction)
    assert info.mode == "local" and info.radius_m == pytest.approx(30.0)  # 3 x 10 m
    assert np.all(np.abs(info.candidates_xyz[:, 0] - 50.0) <= 30.0)
    assert len(info.candidates_xyz) == 7  # keyframes at 20 ... 80 m
    assert np.allclose(info.prior.position_world_m, db.positions_xyz[5])


def test_global_search_ignores_the_prediction():
    """A confident local answer near a wrong estimate (keyframe 8, 30 m from the truth at
    keyframe 5) is what a local search gives; the global search finds the truth."""
    db, ranges = _range_db()
    desc = db.desc_db[5] + 0.6 * db.desc_db[8]
    desc /= np.linalg.norm(desc)
    wrong = PositionPrediction(db.positions_xyz[8], np.eye(3))
    plain = RetrievalConfig(search="local", rerank={"top_k": 0}, search_radius_min_m=5.0)
    local = Retriever(db, RangeModel(4), plain).query(desc, ranges[5], wrong)
    assert local.mode == "local" and np.allclose(local.prior.position_world_m, db.positions_xyz[8])
    config = plain.model_copy(update={"search": "global"})
    found = Retriever(db, RangeModel(4), config).query(desc, ranges[5], wrong)
    assert found.mode == "global" and found.radius_m is None
    assert np.allclose(found.prior.position_world_m, db.positions_xyz[5])


def test_top_k_is_honoured_with_reranking():
    db, ranges = _range_db()
    config = RetrievalConfig(top_k=8, rerank={"top_k": 3, "weight": 2.0})
    retriever = Retriever(db, RangeModel(4), config)
    assert retriever.reranks
    found = retriever.search(db.desc_db[2], ranges[2])
    assert len(found.indices) == 8  # top_k candidates, of which the first 3 re-ranked
    assert np.isfinite(found.scores[:3]).all() and np.isinf(found.scores[3:]).all()
    assert found.indices[0] == 2  # its own range image: NCC 1
    plain = Retriever(db, RangeModel(4), RetrievalConfig(top_k=8, rerank={"top_k": 0}))
    assert not plain.reranks and plain.search(db.desc_db[2], ranges[2]).scores is None


def test_recall_uses_the_retriever():
    db, ranges = _range_db()
    retriever = Retriever(db, RangeModel(4), RetrievalConfig())
    r = recall(retriever, db.desc_db, db.positions_xyz, 1.0, ranges)
    assert r["recall@1"] == 1.0 and r["n_queries"] == len(db)
    noisy = db.positions_xyz + [0.0, 5.0, 0.0]  # every query 5 m off: no success within 1 m
    assert recall(retriever, db.desc_db, noisy, 1.0, ranges)["recall@1"] == 0.0


def test_rerank_top_k_beyond_top_k_is_rejected():
    with pytest.raises(ValueError, match=r"rerank.top_k \(20\) exceeds top_k \(10\)"):
        RetrievalConfig(top_k=10, rerank={"top_k": 20})
    RetrievalConfig(top_k=10, rerank={"top_k": 20, "weight": 0.0})  # re-ranking off


@pytest.mark.parametrize(
    ("yaml_text", "new_key"),
    [
        ("retrieval: {gate_k_sigma: 3.0}", "search_radius_k_sigma"),
        ("retrieval: {gate_min_radius_m: 5.0}", "search_radius_min_m"),
        ("backend: {retrieval_sigma: {sigma_min_m: 2.0}}", "retrieval.prior_sigma"),
    ],
)
def test_renamed_keys_name_their_new_key(tmp_path, yaml_text, new_key):
    path = tmp_path / "old.yaml"
    path.write_text(yaml_text + "\n")
    with pytest.raises(ConfigError, match=new_key):
        load_config(path, LocalizeConfig)
    with pytest.raises(ValueError, match="renamed"):
        BackendConfig.model_validate({"retrieval_sigma": {}})


def test_prior_sigma_is_monotonic_in_confidence():
    confident = prior_sigma_m(0.2, 0.5)
    assert prior_sigma_m(0.0, 0.5) == pytest.approx(1.0)
    assert confident < 2.0
    assert prior_sigma_m(0.2, 0.05) > confident  # ambiguous: second place is close
    assert prior_sigma_m(0.9, 0.5) > confident  # far in descriptor space
    assert prior_sigma_m(1.5, 0.0) == pytest.approx(25.0)
    sigmas = [prior_sigma_m(0.3, m) for m in np.linspace(0.0, 0.3, 7)]
    assert np.all(np.diff(sigmas) <= 0)


def test_distinct_margin_skips_neighbouring_keyframes():
    found = Retrieval(
        np.arange(4),
        np.array([[0, 0, 0], [1, 0, 0], [9, 0, 0], [20, 0, 0.0]]),
        np.array([0.2, 0.25, 0.6, 0.9]),
    )
    assert distinct_margin(found, 5.0) == pytest.approx(0.4)  # vs the keyframe 9 m away
    assert distinct_margin(found, 50.0) == np.inf
    assert distinct_margin(Retrieval(np.arange(1), np.zeros((1, 3)), np.zeros(1)), 5.0) == np.inf
