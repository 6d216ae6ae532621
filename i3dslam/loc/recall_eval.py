"""``evaluate_recall``: place-recognition recall of a descriptor model on a dataset.

Database: the map's range projections at the map keyframes (``build_map_database``).
Queries: camera frames of the eval traversals about every ``query_spacing_m``. Global
retrieval (no position prior), optionally re-ranked by range NCC (``rerank``, a
``RerankConfig``: top-10 by default; ``RerankConfig(top_k=0)`` gives the paper's
descriptor-only metric); a query succeeds when a retrieved keyframe lies within
``success_radius_m`` (10 m) of its true position (``recall.recall``). Writes
``recall.json`` and ``recall.md`` to ``out_dir``.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Literal

import numpy as np

from ..dataset import Dataset
from ..models.base import DescriptorModel
from ..progress import NoProgress, Progress
from .config import RerankConfig, RetrievalConfig
from .database import MapDatabase
from .map_build import build_map_database, describe_sequence_images_and_ranges
from .map_keyframes import spaced_frame_indices
from .recall import SUCCESS_RADIUS_M, recall
from .retriever import Retriever

logger = logging.getLogger(__name__)


def evaluate_recall(
    dataset: Dataset,
    model: DescriptorModel,
    out_dir: Path,
    query_spacing_m: float = 1.0,
    progress: Progress | None = None,
    database: MapDatabase | None = None,
    split: Literal["train", "eval"] = "eval",
    success_radius_m: float = SUCCESS_RADIUS_M,
    method: str | None = None,
    rerank: RerankConfig | None = None,
) -> dict:
    """recall@1 and recall@1% of ``model`` on the ``split`` traversals of ``dataset``.

    Args:
        database: a map database made with ``model`` (built here, 1 m keyframes, if None).
        method: a name for the tables (default: the model's class name).
        rerank: re-ranking of the top candidates (default ``RerankConfig()``); it applies
            only to models with a range prediction and databases with range images.
    Returns:
        ``{"overall": {"recall@1", "recall@1%", "n_queries", "top_percent_k"},
        "per_sequence": {name: {"condition", "recall@1", "recall@1%", "n_queries"}},
        "method", "split", "n_database", "success_radius_m", "reranked"}``; fractions in
        [0, 1]; ``reranked`` the re-ranking used (``{"top_k", "weight"}``) or None.
    """
    progress = progress or NoProgress()
    rerank = RerankConfig() if rerank is None else rerank
    db = database if database is not None else build_map_database(dataset, model, progress=progress)
    config = RetrievalConfig(top_k=max(1, rerank.top_k), rerank=rerank)
    retriever = Retriever(db, model, config)
    per_sequence, desc_all, range_all, pos_all = {}, [], [], []
    for seq in dataset.split(split):
        frames = spaced_frame_indices(seq.require_gt("recall").positions_xyz, query_spacing_m)
        desc, range_pred = describe_sequence_images_and_ranges(
            seq, model, frames, progress=progress
        )
        pos = seq.poses_gt.positions_xyz[frames]
        r = recall(retriever, desc, pos, success_radius_m, range_pred)
        per_sequence[seq.name] = {
            "condition": seq.meta.condition,
            **{k: r[k] for k in ("recall@1", "recall@1%", "n_queries")},
        }
        desc_all.append(desc)
        range_all.append(range_pred)
        pos_all.append(pos)
    if not desc_all:  # no traversals in the split
        desc_all, pos_all = [np.zeros((0, db.desc_db.shape[1]), np.float32)], [np.zeros((0, 3))]
        range_all = [None]
    ranges = None if any(r is None for r in range_all) else np.concatenate(range_all)
    desc_all, pos_all = np.concatenate(desc_all), np.concatenate(pos_all)
    overall = recall(retriever, desc_all, pos_all, success_radius_m, ranges)
    reranked = retriever.reranks and ranges is not None and len(desc_all) > 0
    result = {
        "method": method or type(model).__name__,
        "split": split,
        "n_database": len(db),
        "success_radius_m": success_radius_m,
        "overall": overall,
        "per_sequence": per_sequence,
        "reranked": {"top_k": rerank.top_k, "weight": rerank.weight} if reranked else None,
    }
    write_recall(result, Path(out_dir))
    return result


def recall_markdown(result: dict) -> str:
    """A markdown table of one ``evaluate_recall`` result (percentages)."""
    k = result["overall"].get("top_percent_k", 1)
    reranked = result.get("reranked")
    how = (
        f"global retrieval, top-{reranked['top_k']} re-ranked by range NCC"
        if reranked
        else "global retrieval, descriptor only"
    )
    lines = [
        f"# Recall of {result['method']} ({result['split']} traversals, {how}, "
        f"success within {result['success_radius_m']:g} m, {result['n_database']} map "
        f"keyframes, top-1% = top-{k})",
        "",
        "| sequence | condition | queries | recall@1 | recall@1% |",
        "|---|---|---:|---:|---:|",
    ]
    rows = [
        *result["per_sequence"].items(),
        ("**overall**", {"condition": "", **result["overall"]}),
    ]
    for name, r in rows:
        lines.append(
            f"| {name} | {r['condition']} | {r['n_queries']} | "
            f"{100 * r['recall@1']:.1f} | {100 * r['recall@1%']:.1f} |"
        )
    return "\n".join(lines) + "\n"


def write_recall(result: dict, out_dir: Path) -> Path:
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "recall.json").write_text(json.dumps(result, indent=2) + "\n")
    (out_dir / "recall.md").write_text(recall_markdown(result))
    return out_dir
