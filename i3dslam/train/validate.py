"""Recall of a model on training-sample files (held-out worlds), without a full dataset.

Per world: the map is the range projections of its first traversal's samples (rotation 0,
like map keyframes along a mapping traversal); the queries are the images of its other
traversals (other conditions) at random yaw rotations. A query counts as recalled at 1
when its nearest map descriptor lies within ``radius_m`` of it (in that world's frame),
at 1 % when any of the nearest ``ceil(1 % of the map)`` does.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from ..models import DescriptorModel
from .tuples import TrainingSamples


@torch.no_grad()
def _describe(fn, batch: np.ndarray, dtype, device, size: int = 64) -> np.ndarray:
    out = [
        fn(torch.from_numpy(batch[i : i + size]).to(device=device, dtype=dtype))
        for i in range(0, len(batch), size)
    ]
    return torch.cat(out).float().cpu().numpy()


def sample_recall(
    model: DescriptorModel, samples: TrainingSamples, radius_m: float = 5.0, seed: int = 0
) -> dict[str, dict[str, float]]:
    """``{world name: {"recall@1", "recall@1%", "queries", "map"}}`` plus ``"mean"``."""
    model.eval()
    rng = np.random.default_rng(seed)
    out: dict[str, dict[str, float]] = {}
    for w, name in enumerate(samples.world_names):
        members = np.flatnonzero(samples.world_index == w)
        seqs = samples.sequence_index[members]
        db, queries = members[seqs == seqs.min()], members[seqs != seqs.min()]
        if not len(queries):
            continue
        y = samples.range_batch(db, np.zeros(len(db), np.int64))
        x = samples.image_batch(queries, rng.integers(0, samples.n_rotations, len(queries)))
        d_db = _describe(model.describe_ranges, y, model.dtype, model.device)
        d_q = _describe(model.describe_images, x, model.dtype, model.device)
        order = np.argsort(-(d_q @ d_db.T), axis=1)
        k = max(1, math.ceil(0.01 * len(db)))
        xyz = samples.positions_xyz
        dist = np.linalg.norm(xyz[db][order[:, :k]] - xyz[queries][:, None], axis=2)  # [Q, k]
        out[name] = {
            "recall@1": float(np.mean(dist[:, 0] <= radius_m)),
            "recall@1%": float(np.mean((dist <= radius_m).any(axis=1))),
            "queries": len(queries),
            "map": len(db),
        }
    if out:
        out["mean"] = {
            k: float(np.mean([v[k] for v in out.values()])) for k in ("recall@1", "recall@1%")
        }
    return out
