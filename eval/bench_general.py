"""Benchmark: place recognition of checkpoints on held-out procedural worlds, per world type.

For every world file of ``--data`` (validation or, once at the end, test worlds written by
``i3dslam samples``) the sample-level protocol of ``i3dslam/train/validate.py``: the map is
the range projections of one traversal (a world of one traversal: its even samples), the
queries are the other traversals' images (unseen conditions) at random yaw. Per world
type it reports recall@1 within 2 m and 5 m, recall@1 % within 5 m and, for multistory,
the share of top-1 retrievals on the query's storey (|dz| <= 1.5 m: 5 m spans floors there).
Descriptor only (no re-ranking, no VO). Prints a markdown table and writes JSON.

    .venv/bin/python eval/bench_general.py --ckpt i3dslam/checkpoints/i3dloc_small.pt \\
        --ckpt runs/general/general.pt --data data/general/val --out runs/bench_general
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from i3dslam.models import load_checkpoint
from i3dslam.train.validate import sample_recall, world_type
from i3dslam.train.worlds import gather_samples

COLUMNS = ("recall@1_2m", "recall@1_5m", "recall@1%_5m", "same_storey")


def per_type(recall: dict[str, dict[str, float]]) -> dict[str, dict[str, float]]:
    """``sample_recall`` per world -> the mean of each column per world type, and ``mean``
    (each type once)."""
    out: dict[str, dict[str, float]] = {}
    types = sorted({world_type(n) for n in recall if n != "mean"})
    for t in types:
        rows = [r for n, r in recall.items() if n != "mean" and world_type(n) == t]
        out[t] = {k: float(np.mean([r[k] for r in rows])) for k in COLUMNS}
        out[t]["worlds"] = len(rows)
        out[t]["queries"] = int(sum(r["queries"] for r in rows))
    out["mean"] = {k: float(np.mean([out[t][k] for t in types])) for k in COLUMNS}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ckpt", type=Path, action="append", required=True, help="repeatable")
    parser.add_argument("--data", type=Path, nargs="+", required=True, help="world files/folders")
    parser.add_argument("--out", type=Path, default=None, help="folder for bench_general.json")
    parser.add_argument("--seed", type=int, default=0, help="query rotations")
    args = parser.parse_args()
    torch.set_num_threads(1)
    samples, _, metas = gather_samples(args.data, load_dataset=None, allow_test=True)
    splits = sorted({m.get("split", "?") for m in metas})
    result: dict = {"data": [str(d) for d in args.data], "splits": splits, "checkpoints": {}}
    for ckpt in args.ckpt:
        model, config, _ = load_checkpoint(ckpt)
        t0 = time.perf_counter()
        recall = sample_recall(model, samples, radius_m=(5.0, 2.0), seed=args.seed)
        result["checkpoints"][str(ckpt)] = {
            "model": config.name,
            "input": f"{config.height}x{config.width}",
            "seconds": round(time.perf_counter() - t0, 1),
            "per_type": per_type(recall),
            "per_world": recall,
        }
    print(f"\nSample recall on {', '.join(splits)} worlds ({len(samples)} samples)\n")
    print("| checkpoint | world type | worlds | queries | R@1 2 m | R@1 5 m | R@1% 5 m | storey |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for ckpt, r in result["checkpoints"].items():
        name = f"{Path(ckpt).parent.name}/{Path(ckpt).name}"
        for t, row in r["per_type"].items():
            storey = f"{100 * row['same_storey']:.1f} %" if t == "multistory" else ""
            print(
                f"| {name} | {t} | {row.get('worlds', '')} | {row.get('queries', '')} "
                f"| {100 * row['recall@1_2m']:.1f} % | {100 * row['recall@1_5m']:.1f} % "
                f"| {100 * row['recall@1%_5m']:.1f} % | {storey} |"
            )
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        path = args.out / "bench_general.json"
        path.write_text(json.dumps(result, indent=2))
        print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
