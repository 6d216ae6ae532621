"""Recall evaluation: the report's schema, and a model that knows the answer scores 100%."""

from __future__ import annotations

import json

import numpy as np
import torch

from i3dslam.dataset import Dataset
from i3dslam.loc.config import RerankConfig
from i3dslam.loc.database import MapDatabase
from i3dslam.loc.map_keyframes import map_keyframe_poses, spaced_frame_indices
from i3dslam.loc.recall_eval import evaluate_recall
from i3dslam.models import get_model, tiny_model_config


def test_report_schema(tiny_campus, tmp_path):
    torch.manual_seed(0)
    dataset = Dataset.open(tiny_campus)
    model = get_model(tiny_model_config("netvlad")).eval()
    result = evaluate_recall(dataset, model, tmp_path, query_spacing_m=1.0, method="netvlad")
    saved = json.loads((tmp_path / "recall.json").read_text())
    assert saved == json.loads(json.dumps(result))
    assert set(saved["overall"]) >= {"recall@1", "recall@1%"}
    ((name, seq),) = saved["per_sequence"].items()
    assert name == "eval_00_night" and seq["condition"] == "night" and seq["n_queries"] > 3
    assert all(
        0.0 <= r[k] <= 1.0 for r in (saved["overall"], seq) for k in ("recall@1", "recall@1%")
    )
    md = (tmp_path / "recall.md").read_text()
    assert "| eval_00_night | night |" in md and "**overall**" in md


def test_oracle_database_scores_everything(tiny_campus, tmp_path):
    """Keyframe descriptors that encode position, queries that encode theirs: recall 1."""
    dataset = Dataset.open(tiny_campus, load_map=False)
    T_key = map_keyframe_poses(dataset.lidar_poses, 1.0)

    def code(xyz):
        return np.concatenate([xyz[:, :2], np.full((len(xyz), 1), 100.0)], 1)

    desc_db = code(T_key[:, :3, 3])
    db = MapDatabase(desc_db / np.linalg.norm(desc_db, axis=1, keepdims=True), T_key)

    class Oracle(torch.nn.Module):  # answers with the query frame's true position
        height = width = image_height = image_width = 64
        descriptor_dim = 3
        has_transfer = False
        device, dtype = torch.device("cpu"), torch.float32

        def eval(self):
            return self

        def describe_images(self, x):
            xyz = positions[: len(x)]
            del positions[: len(x)]
            d = torch.as_tensor(code(np.array(xyz)), dtype=torch.float32)
            return d / d.norm(dim=1, keepdim=True)

        def describe_images_and_ranges(self, x):
            return self.describe_images(x), None

    seq = dataset.split("eval")[0]
    positions = list(
        seq.poses_gt.positions_xyz[spaced_frame_indices(seq.poses_gt.positions_xyz, 1.0)]
    )
    result = evaluate_recall(dataset, Oracle(), tmp_path, database=db, success_radius_m=1.5)
    assert result["overall"]["recall@1"] == 1.0 and result["n_database"] == len(T_key)


def test_rerank_applies_to_models_with_a_range_prediction(tiny_campus, tmp_path):
    torch.manual_seed(0)
    dataset = Dataset.open(tiny_campus)
    model = get_model(tiny_model_config("i3dloc")).eval()
    reranked = evaluate_recall(dataset, model, tmp_path / "a")
    assert reranked["reranked"] == {"top_k": 10, "weight": 2.0}
    assert "re-ranked by range NCC" in (tmp_path / "a" / "recall.md").read_text()
    plain = evaluate_recall(dataset, model, tmp_path / "b", rerank=RerankConfig(top_k=0))
    assert plain["reranked"] is None
    assert "descriptor only" in (tmp_path / "b" / "recall.md").read_text()
