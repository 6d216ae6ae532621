"""Recall of every method / ablation on one dataset, as one paper-style table.

Runs ``evaluate_recall`` (global retrieval on the eval traversals, success within 10 m) for
each given checkpoint, writes ``<out>/<name>/recall.{json,md}`` and ``<out>/recall_table.md``
and prints the table: one row per method, recall@1% (recall@1) per eval traversal and
overall, in percent.

    .venv/bin/python eval/recall_table.py --data data/campus_small --out runs/recall_table \
        --ckpt i3dloc=i3dslam/checkpoints/i3dloc_small.pt --ckpt netvlad=runs/train/netvlad.pt

Without ``--ckpt`` it uses every shipped checkpoint (``i3dslam/checkpoints/*_small.pt``).
Models with a range prediction (i3dLoc, i3d-Net) get two rows: descriptor only (the paper's
metric) and ``+ rerank`` (top ``--rerank-k`` candidates re-ranked by range NCC).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from i3dslam.dataset import Dataset
from i3dslam.loc.config import RerankConfig
from i3dslam.loc.recall_eval import evaluate_recall
from i3dslam.models import load_checkpoint

CHECKPOINT_DIR = Path(__file__).resolve().parent.parent / "i3dslam" / "checkpoints"


def parse_checkpoints(items: list[str]) -> dict[str, Path]:
    if not items:
        return {p.stem.removesuffix("_small"): p for p in sorted(CHECKPOINT_DIR.glob("*_small.pt"))}
    out = {}
    for item in items:
        name, sep, path = item.partition("=")
        if not sep:
            raise SystemExit(f"--ckpt expects NAME=PATH, got {item!r}")
        out[name] = Path(path)
    return out


def table(results: dict[str, dict]) -> str:
    """Markdown: rows = methods, columns = eval traversals (condition) + overall."""
    first = next(iter(results.values()))
    seqs = list(first["per_sequence"])
    head = [f"{first['per_sequence'][s]['condition']}" for s in seqs] + ["overall"]
    lines = [
        "recall@1% (recall@1), %, global retrieval, success within "
        f"{first['success_radius_m']:g} m, {first['n_database']} map keyframes",
        "",
        "| method | " + " | ".join(head) + " |",
        "|---|" + "---:|" * len(head),
    ]
    for name, r in results.items():
        cells = [r["per_sequence"][s] for s in seqs] + [r["overall"]]
        row = [f"{100 * c['recall@1%']:.1f} ({100 * c['recall@1']:.1f})" for c in cells]
        lines.append(f"| {name} | " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True, help="dataset folder")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--ckpt", action="append", default=[], help="NAME=PATH (repeatable)")
    parser.add_argument("--query-spacing", type=float, default=1.0, help="m between queries")
    parser.add_argument("--rerank-k", type=int, default=10, help="candidates re-ranked (0: no)")
    args = parser.parse_args()

    torch.set_num_threads(1)
    dataset = Dataset.open(args.data)
    results = {}
    for name, path in parse_checkpoints(args.ckpt).items():
        model, _, _ = load_checkpoint(path)
        variants = {name: RerankConfig(top_k=0)}
        if model.has_transfer and args.rerank_k > 0:
            variants[f"{name} + rerank"] = RerankConfig(top_k=args.rerank_k)
        for row, rerank in variants.items():
            folder = args.out / row.replace(" + ", "_")
            results[row] = evaluate_recall(
                dataset, model, folder, args.query_spacing, method=row, rerank=rerank
            )
            print(f"{row}: {json.dumps(results[row]['overall'])}", flush=True)
    if not results:
        raise SystemExit("no checkpoints given and none shipped")
    text = table(results)
    (args.out / "recall_table.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
