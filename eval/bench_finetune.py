"""Benchmark: fine-tuning the general i3dLoc model on a user's site, against training from
scratch in the same time, and online localization there with the general model.

A *site* is a dataset folder of a world seed no general checkpoint was trained on (the test
seeds of ``configs/sim/general.yaml``), simulated with ``configs/sim/site.yaml``: its LiDAR
map, a few ``train`` traversals (what a user records to fine-tune) and ``eval`` traversals
under conditions unseen in training. Per site, under ``--out/<site>/``:

1. ``general``: the chosen general checkpoint (of the ``--ckpt`` candidates the best on
   *validation*: the ``val.score`` its training stored; named with its sha256 prefix);
2. ``finetune``: ``i3dslam train --init GENERAL --data SITE --config finetune`` (the site's
   train traversals only), command wall time and training seconds;
3. ``scratch``: the same config from random weights at the general preset's learning rates
   (``scratch_config.yaml``; same epochs and tuples: about the same time);
4. recall on the site's eval traversals of each (map keyframes every 1 m of the mapping
   traversal, one query per metre, global retrieval): recall@1 within 2 / 5 / 10 m, re-ranked
   (``i3dslam recall``'s default) and descriptor only; the issue's target is re-ranked 10 m;
5. with ``--localize NAME ...``: ``i3dslam map build`` with that model and
   ``eval/bench_localize.py`` on the eval traversals (fused APE in the map frame).

A stage whose result file exists is kept (an interrupted run resumes); ``--redo`` drops them.
Prints a markdown table and writes ``bench_finetune.json``.

    .venv/bin/i3dslam sim --world campus --preset configs/sim/site.yaml --seed 3001 \\
        --out data/finetune/campus_3001          # and multistory 3201
    .venv/bin/python eval/bench_finetune.py --data data/finetune/campus_3001 \\
        --ckpt i3dslam/checkpoints/i3dloc_general.pt --ckpt runs/general.pt \\
        --localize general --out runs/bench_finetune
    .venv/bin/python eval/bench_finetune.py --data data/finetune/multistory_3201 \\
        --config finetune_indoor ...            # a building: no two places 20 m apart
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

from i3dslam.config import save_config
from i3dslam.dataset import Dataset
from i3dslam.loc.config import RerankConfig, RetrievalConfig
from i3dslam.loc.map_build import build_map_database, describe_sequence_images_and_ranges
from i3dslam.loc.map_keyframes import spaced_frame_indices
from i3dslam.loc.recall import recall
from i3dslam.loc.retriever import Retriever
from i3dslam.models import load_checkpoint
from i3dslam.train import load_train_config
from i3dslam.train.finetune import best_on_validation, from_scratch_config

ROOT = Path(__file__).resolve().parent.parent
RADII_M = (2.0, 5.0, 10.0)
RERANK_K = {"reranked": RerankConfig().top_k, "descriptor": 0}
MODELS = ("general", "finetune", "scratch")


def sha256_prefix(path: Path, n: int = 12) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:n]


def site_recall(dataset: Dataset, ckpt: Path, query_spacing_m: float = 1.0) -> dict:
    """Recall of ``ckpt`` on the eval traversals of ``dataset``: ``{"reranked" |
    "descriptor": {"overall" | <traversal>: {"recall@1_<r>m", "queries"}}, "map": K,
    "chance": {"recall@1_<r>m"}}``, chance being a random keyframe's (in a building 16 m
    across most keyframes lie within 10 m of any query)."""
    model, _, _ = load_checkpoint(ckpt)
    db = build_map_database(dataset, model)
    queries = []
    for seq in dataset.split("eval"):
        frames = spaced_frame_indices(seq.require_gt("recall").positions_xyz, query_spacing_m)
        desc, ranges = describe_sequence_images_and_ranges(seq, model, frames)
        queries.append((seq.name, desc, ranges, seq.poses_gt.positions_xyz[frames]))
    pooled = (
        "overall",
        np.concatenate([q[1] for q in queries]),
        None if queries[0][2] is None else np.concatenate([q[2] for q in queries]),
        np.concatenate([q[3] for q in queries]),
    )
    near_m = np.linalg.norm(pooled[3][:, None] - db.T_world_key[None, :, :3, 3], axis=2)
    chance = {f"recall@1_{r:g}m": float(np.mean(near_m <= r)) for r in RADII_M}
    out: dict = {"map": len(db), "chance": chance}  # a random keyframe's recall@1
    for how, k in RERANK_K.items():
        retriever = Retriever(db, model, RetrievalConfig(rerank=RerankConfig(top_k=k)))
        out[how] = {
            name: {
                **{f"recall@1_{r:g}m": recall(retriever, d, p, r, rg)["recall@1"] for r in RADII_M},
                "queries": len(d),
            }
            for name, d, rg, p in [*queries, pooled]
        }
    return out


def run_train(site: Path, out_ckpt: Path, config: str | Path, init: Path | None) -> dict:
    """``i3dslam train`` as a user runs it; its wall time and the checkpoint's own figures."""
    cmd = [str(Path(sys.executable).parent / "i3dslam"), "train", "--data", str(site)]
    cmd += ["--config", str(config), "--out", str(out_ckpt)]
    cmd += [] if init is None else ["--init", str(init)]
    t0 = time.perf_counter()
    run(cmd)
    wall_s = time.perf_counter() - t0
    extra = load_checkpoint(out_ckpt)[2]
    return {
        "command": " ".join(cmd),
        "wall_s": round(wall_s, 1),
        "train_seconds": extra.get("train_seconds"),
        "n_samples": extra.get("n_samples"),
        "epochs": extra.get("epochs"),
        "sha256": sha256_prefix(out_ckpt),
    }


def scratch_config(preset: str, path: Path) -> Path:
    """The fine-tuning preset from random weights (``from_scratch_config``) -> ``path``."""
    config = from_scratch_config(load_train_config(preset), load_train_config("i3dloc_general"))
    return save_config(config, path)


def run(cmd: list[str]) -> None:
    """A command of the benchmark; its failure ends the benchmark with one line."""
    print("$", " ".join(cmd), flush=True)
    try:
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    except subprocess.CalledProcessError as exc:
        raise SystemExit(f"failed (exit {exc.returncode}): {' '.join(cmd)}") from None


def localize(site: Path, ckpt: Path, out: Path) -> dict:
    """Map database of ``ckpt`` and ``eval/bench_localize.py`` on the eval traversals."""
    if (out / "bench_localize.json").is_file():
        return json.loads((out / "bench_localize.json").read_text())
    out.mkdir(parents=True, exist_ok=True)
    db = out / "db.npz"
    cli = str(Path(sys.executable).parent / "i3dslam")
    if not db.is_file():
        run([cli, "map", "build", "--data", str(site), "--ckpt", str(ckpt), "--out", str(db)])
    cmd = [sys.executable, str(ROOT / "eval" / "bench_localize.py"), "--data", str(site)]
    cmd += ["--db", str(db), "--ckpt", str(ckpt), "--out", str(out)]
    run(cmd)
    return json.loads((out / "bench_localize.json").read_text())


def cached(path: Path, make, *args) -> dict:
    """The JSON at ``path``, else ``make(*args)`` written there."""
    if path.is_file():
        return json.loads(path.read_text())
    result = make(*args)
    path.write_text(json.dumps(result, indent=1, default=str))
    return result


def bench_site(
    site: Path,
    general: Path,
    out: Path,
    models: list[str],
    localize_models: list[str],
    preset: str = "finetune",
) -> dict:
    """Stages 2-5 of one site. Results of the general model under ``out/general_<sha256
    prefix>/``, of the fine-tuned one in its ``finetune_<config hash>/``, of the model trained
    from scratch under ``out/scratch_<config hash>/`` (another checkpoint or config: other
    folders; each training run with its own sample cache)."""
    ft = hashlib.sha256(load_train_config(preset).model_dump_json().encode()).hexdigest()[:8]
    dirs = {
        "general": out / f"general_{sha256_prefix(general, 8)}",
        "scratch": out / f"scratch_{ft}",
    }
    dirs["finetune"] = dirs["general"] / f"finetune_{ft}"
    for d in dirs.values():
        d.mkdir(parents=True, exist_ok=True)
    dataset = Dataset.open(site)
    ckpts = {"general": general, **{n: dirs[n] / f"{n}.pt" for n in ("finetune", "scratch")}}
    cfg = scratch_config(preset, dirs["scratch"] / "scratch_config.yaml")
    result: dict = {"site": str(site), "train": {}, "recall": {}, "localize": {}}
    configs = {"finetune": (preset, general), "scratch": (cfg, None)}
    for name in [m for m in models if m in configs]:
        result["train"][name] = cached(
            dirs[name] / f"train_{name}.json",
            run_train,
            site,
            ckpts[name],
            *configs[name],
        )
    for name in models:
        result["recall"][name] = cached(
            dirs[name] / f"recall_{name}.json", site_recall, dataset, ckpts[name]
        )
    for name in localize_models:
        found = localize(site, ckpts[name], dirs[name] / f"localize_{name}")
        result["localize"][name] = found["summary"]
    return result


def print_table(result: dict) -> None:
    print("\n| site | model | train wall | R@1 2 m | R@1 5 m | R@1 10 m | descr. only 10 m |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for site, r in result["sites"].items():
        for name, rec in r["recall"].items():
            train = r["train"].get(name, {})
            wall = f"{train['wall_s']:.0f} s" if train else "–"
            cells = [
                f"{100 * rec['reranked']['overall'][f'recall@1_{x:g}m']:.1f} %" for x in RADII_M
            ]
            cells.append(f"{100 * rec['descriptor']['overall']['recall@1_10m']:.1f} %")
            print(f"| {site} | {name} | {wall} | " + " | ".join(cells) + " |")
        chance = next(iter(r["recall"].values())).get("chance")
        if chance:
            cells = [f"{100 * chance[f'recall@1_{x:g}m']:.1f} %" for x in RADII_M]
            print(f"| {site} | chance | | " + " | ".join(cells) + " | |")
    for site, r in result["sites"].items():
        for name, s in r["localize"].items():
            print(
                f"{site} localize ({name}): fused APE mean {s['fused_ape_mean_m']} m, "
                f"VO-only {s['vo_ape_mean_m']} m, localized {s['localized_fraction_mean']}"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, nargs="+", required=True, help="site datasets")
    parser.add_argument(
        "--ckpt", type=Path, action="append", help="general checkpoint candidates (repeatable)"
    )
    parser.add_argument(
        "--config", default="finetune", help="fine-tuning preset (finetune_indoor: a building)"
    )
    parser.add_argument("--models", nargs="+", default=list(MODELS), choices=MODELS)
    parser.add_argument("--localize", nargs="*", default=[], choices=MODELS, help="models")
    parser.add_argument("--out", type=Path, default=Path("runs/bench_finetune"))
    parser.add_argument("--redo", action="store_true", help="drop earlier results under --out")
    args = parser.parse_args()
    torch.set_num_threads(1)
    if args.redo and args.out.exists():
        shutil.rmtree(args.out)
    args.out.mkdir(parents=True, exist_ok=True)
    candidates = args.ckpt or [ROOT / "i3dslam/checkpoints/i3dloc_general.pt"]
    for c in candidates:
        print(f"candidate {c} (sha256 {sha256_prefix(c)})")
    general, score = best_on_validation(candidates)
    result = {
        "general": {"ckpt": str(general), "sha256": sha256_prefix(general), "val_score": score},
        "sites": {},
    }
    print(f"general checkpoint: {general} (sha256 {sha256_prefix(general)}, val {score})")
    for site in args.data:
        result["sites"][site.name] = bench_site(
            site, general, args.out / site.name, args.models, args.localize, args.config
        )
    print_table(result)
    (args.out / "bench_finetune.json").write_text(json.dumps(result, indent=1, default=str))
    print(f"\nwrote {args.out / 'bench_finetune.json'}")


if __name__ == "__main__":
    main()
