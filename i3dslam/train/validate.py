"""Recall of a model on training-sample files (held-out worlds), without a full dataset.

Per world: the map is the range projections of its first traversal's samples (rotation 0,
like map keyframes along a mapping traversal); the queries are the images of its other
traversals (other conditions) at random yaw rotations. A world of one traversal (the
multistory validation and test worlds have one eval condition) is split instead: its even
samples' ranges are the map, its odd samples' images the queries (about one sample spacing
from the nearest map sample). A query counts as recalled at 1 when its nearest map
descriptor lies within ``radius_m`` of it (in that world's frame), at 1 % when any of the
nearest ``ceil(1 % of the map)`` does; ``same_storey`` is the share of top-1 retrievals
within ``STOREY_TOLERANCE_M`` in height (the multistory storeys are ~3.5 m apart).

``validation_summary`` condenses that per world type (the part of a world's name before
its seed, e.g. ``campus`` of ``campus_2001``) for choosing a training epoch.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from ..models import DescriptorModel
from .tuples import TrainingSamples

STOREY_TOLERANCE_M = 1.5


@torch.no_grad()
def _describe(fn, batch: np.ndarray, dtype, device, size: int = 64) -> np.ndarray:
    out = [
        fn(torch.from_numpy(batch[i : i + size]).to(device=device, dtype=dtype))
        for i in range(0, len(batch), size)
    ]
    return torch.cat(out).float().cpu().numpy()


def map_and_queries(samples: TrainingSamples, world: int) -> tuple[np.ndarray, np.ndarray]:
    """Sample indices of world ``world``'s map and queries (module docstring)."""
    members = np.flatnonzero(samples.world_index == world)
    seqs = samples.sequence_index[members]
    if len(np.unique(seqs)) == 1:
        return members[::2], members[1::2]
    return members[seqs == seqs.min()], members[seqs != seqs.min()]


def sample_recall(
    model: DescriptorModel,
    samples: TrainingSamples,
    radius_m: float | tuple[float, ...] = 5.0,
    seed: int = 0,
) -> dict[str, dict[str, float]]:
    """``{world name: {"recall@1", "recall@1%", "same_storey", "queries", "map"}}`` plus
    ``"mean"``; with several radii, ``recall@1_<r>m`` and ``recall@1%_<r>m`` per radius
    (the first radius also as ``recall@1`` / ``recall@1%``)."""
    was_training = model.training
    model.eval()
    samples = samples.at_input_size(model.height, model.image_height)
    radii = (radius_m,) if isinstance(radius_m, (int, float)) else tuple(radius_m)
    rng = np.random.default_rng(seed)
    out: dict[str, dict[str, float]] = {}
    for w, name in enumerate(samples.world_names):
        db, queries = map_and_queries(samples, w)
        if not len(queries) or not len(db):
            continue
        y = samples.range_batch(db, np.zeros(len(db), np.int64))
        x = samples.image_batch(queries, rng.integers(0, samples.n_rotations, len(queries)))
        d_db = _describe(model.describe_ranges, y, model.dtype, model.device)
        d_q = _describe(model.describe_images, x, model.dtype, model.device)
        order = np.argsort(-(d_q @ d_db.T), axis=1)
        k = max(1, math.ceil(0.01 * len(db)))
        xyz = samples.positions_xyz
        offset = xyz[db][order[:, :k]] - xyz[queries][:, None]  # [Q, k, 3]
        dist = np.linalg.norm(offset, axis=2)
        row: dict[str, float] = {}
        for r in radii:
            row[f"recall@1_{r:g}m"] = float(np.mean(dist[:, 0] <= r))
            row[f"recall@1%_{r:g}m"] = float(np.mean((dist <= r).any(axis=1)))
        row["recall@1"], row["recall@1%"] = (
            row[f"recall@1_{radii[0]:g}m"],
            row[f"recall@1%_{radii[0]:g}m"],
        )
        row["same_storey"] = float(np.mean(np.abs(offset[:, 0, 2]) <= STOREY_TOLERANCE_M))
        out[name] = row | {"queries": len(queries), "map": len(db)}
    if out:
        keys = [k for k in next(iter(out.values())) if k not in ("queries", "map")]
        out["mean"] = {k: float(np.mean([v[k] for v in out.values()])) for k in keys}
    model.train(was_training)
    return out


def world_type(name: str) -> str:
    """``campus_2001`` -> ``campus``."""
    return name.rsplit("_", 1)[0]


def validation_summary(recall: dict[str, dict[str, float]]) -> dict[str, float]:
    """``sample_recall``'s result -> recall@1 per world type and ``score``: their mean (each
    type counts once, however many worlds it has)."""
    by_type: dict[str, list[float]] = {}
    for name, row in recall.items():
        if name != "mean":
            by_type.setdefault(world_type(name), []).append(row["recall@1"])
    summary = {t: float(np.mean(v)) for t, v in sorted(by_type.items())}
    summary["score"] = float(np.mean(list(summary.values()))) if summary else 0.0
    return summary
