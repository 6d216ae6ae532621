"""Calibrate the localizer's retrieval-confidence gate: how often is the top-1 map keyframe
right (within 10 m) as a function of its descriptor distance?

For every ``--every``-th frame of the chosen traversals it queries the map database
globally and gated (25 m around a point 10 m off the true position, as an imperfect
estimate would), and prints per traversal the share of queries kept and their precision
below each distance threshold. Candidates are re-ranked by range NCC as the localizer does
(``--rerank-k``, 0: descriptor order only); the distance is the top-1's descriptor distance.
``retrieval.max_descriptor_distance`` of
``configs/localize/default.yaml`` was set from the *training* traversals' table (calibrate
on training conditions, check on unseen ones).

    .venv/bin/python eval/retrieval_confidence.py --data data/campus_small \
        --db runs/demo/map_db.npz --sequences train_02_dusk train_03_rain eval_00_winter
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from i3dslam.dataset import Dataset
from i3dslam.loc.config import RerankConfig
from i3dslam.loc.database import MapDatabase
from i3dslam.loc.map_build import describe_sequence_images_and_ranges
from i3dslam.loc.recall import can_rerank
from i3dslam.loc.rerank import rerank
from i3dslam.models import load_checkpoint
from i3dslam.models.checkpoint import shipped_checkpoint

THRESHOLDS = (0.7, 0.8, 0.85, 0.9, 0.95, 1.0, 1.1)
SUCCESS_M = 10.0
GATE_OFFSET_M = np.array([8.0, 6.0, 0.0])  # 10 m off the truth
GATE_RADIUS_M = 25.0


def query_rows(
    seq, db: MapDatabase, model, every: int, reranking: RerankConfig
) -> dict[str, np.ndarray]:
    """``{mode: [Q, 2]}`` rows ``(distance, error_m)`` of the top-1 candidate per query."""
    frames = np.arange(0, len(seq), every)
    desc, range_pred = describe_sequence_images_and_ranges(seq, model, frames)
    p_true = seq.poses_gt.positions_xyz[frames]
    use_rerank = can_rerank(db, range_pred, reranking)
    out = {}
    for mode, centers in (("global", None), ("gated", p_true + GATE_OFFSET_M)):
        radius = None if centers is None else GATE_RADIUS_M
        found = db.query_batch(desc, reranking.top_k if use_rerank else 1, centers, radius)
        if use_rerank:
            found = [rerank(f, y, db.range_db, reranking.weight) for f, y in zip(found, range_pred)]
        out[mode] = np.array(
            [
                [f.distances[0], np.linalg.norm(f.positions_xyz[0, :2] - p[:2])]
                for f, p in zip(found, p_true)
                if len(f.distances)
            ]
        )
    return out


def table(rows: np.ndarray) -> dict[str, dict[str, float]]:
    ok = rows[:, 1] < SUCCESS_M
    res = {}
    for thr in THRESHOLDS:
        kept = rows[:, 0] < thr
        res[f"{thr:g}"] = {
            "kept": float(kept.mean()),
            "precision": float(ok[kept].mean()) if kept.any() else None,
        }
    return res


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--db", type=Path, required=True, help="map database of that map")
    parser.add_argument("--ckpt", type=Path, default=None, help="default: shipped i3dloc")
    parser.add_argument("--sequences", nargs="+", required=True)
    parser.add_argument("--every", type=int, default=5)
    parser.add_argument("--rerank-k", type=int, default=10, help="candidates re-ranked (0: no)")
    parser.add_argument("--out", type=Path, default=Path("runs/retrieval_confidence.json"))
    args = parser.parse_args()

    torch.set_num_threads(1)
    model, _, _ = load_checkpoint(args.ckpt or shipped_checkpoint("i3dloc"))
    db = MapDatabase.load(args.db)
    dataset = Dataset.open(args.data, load_map=False)
    result = {}
    for name in args.sequences:
        seq = dataset.sequences[name]
        result[name] = {"condition": seq.meta.condition}
        for mode, rows in query_rows(
            seq, db, model, args.every, RerankConfig(top_k=args.rerank_k)
        ).items():
            result[name][mode] = table(rows)
            cells = " | ".join(
                f"<{k}: {v['kept']:.2f} / {v['precision'] or 0:.2f}"
                for k, v in result[name][mode].items()
            )
            print(f"{name} {mode:6s} kept / precision  {cells}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
