"""Benchmark: online localization of a dataset's eval traversals in its prior map.

Each traversal runs ``i3dslam.loc.localize`` (VO -> i3dLoc descriptor -> retrieval ->
iSAM2, every frame only seeing the past) in a fresh process, so that its peak RSS is its
own. Per traversal: condition, VO-only APE (Sim(3) aligned per VO segment), fused APE (no
alignment: the map frame), their ratio, the fraction of frames localized, the real-time
factor (``timing.json``'s: sequence duration at the camera's ``meta.camera.rate_hz`` over
processing time, image decoding excluded) and peak RSS. Scores come from
``i3dslam.evaluation.evaluate_run`` on the run folder, traversals from the dataset's
``eval`` split (``Dataset.open(...).split("eval")``). Prints a markdown table and writes
``bench_localize.{md,json}`` plus one run folder per traversal under ``--out``.

Issue targets: fused APE mean <= 1/10 of the VO-only APE and <= 2 m; >= 2x real time at
1024 x 512; peak RSS <= 1.5 GB; time to first fix <= 3 s, online heading error median <= 2
deg and p95 <= 5 deg (``metrics.json``'s ``fix`` and ``online_heading_error``); every
wrong first fix (> 10 m off) corrected within 10 keyframes (``fix.segments``' ``fix_error_m``
and ``corrected_after_keyframes``).

    .venv/bin/python eval/bench_localize.py --data data/campus_small --db runs/db.npz \
        [--ckpt i3dslam/checkpoints/i3dloc_small.pt] [--sequences NAME ...] --out runs/bench

``--oracle`` replaces the descriptor by a perfect place recognizer (codes of the true
position against the map keyframes): a diagnostic of everything downstream of retrieval,
not a result of the method (no ``--db`` / ``--ckpt`` needed).

``--wrong-first-fix D`` makes every traversal start from a wrong first fix: its first three
queries are answered with a consistent wrong place at least D m away (``wrong_fix.py``,
drawn with ``--seed``), every later one by the real retrieval; the "wrong fixes" column then
says how many keyframes the run took to get back within 10 m of the truth.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import multiprocessing as mp
import os
import sys
import time
import zlib
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from i3dslam.dataset import Dataset
from i3dslam.errors import I3dslamError
from i3dslam.evaluation.fix_metrics import WRONG_FIX_M
from i3dslam.evaluation.formatting import fmt

sys.path.insert(0, str(Path(__file__).resolve().parent))  # wrong_fix.py, in spawned workers too

TARGETS = {
    "ape_ratio_max": 0.1,
    "fused_ape_max_m": 2.0,
    "realtime_min": 2.0,
    "peak_rss_max_mb": 1536.0,
}


def _sequences(data: Path, names: list[str] | None) -> list[Path]:
    """The named traversals, or the dataset's eval split (validated by ``Dataset.open``)."""
    if names:
        return [data / "sequences" / n for n in names]
    try:
        return [seq.root for seq in Dataset.open(data, load_map=False).split("eval")]
    except I3dslamError as exc:
        raise SystemExit(f"{exc}; or name --sequences") from None


def _oracle(sequence, lidar_poses):
    """A ``DescriptorModel`` that knows each frame's true position, and its ``MapDatabase``."""
    import torch

    from i3dslam.loc.database import MapDatabase
    from i3dslam.loc.inputs import image_input
    from i3dslam.loc.map_keyframes import map_keyframe_poses
    from i3dslam.models.base import DescriptorModel

    T_world_key = map_keyframe_poses(lidar_poses, 1.0)
    keys = T_world_key[:, :3, 3]

    def code(p: np.ndarray) -> np.ndarray:
        c = np.exp(-np.sum((keys - p) ** 2, axis=1) / (2.0 * 2.0**2))
        return (c / np.linalg.norm(c)).astype(np.float32)

    def key(a: np.ndarray) -> str:
        return hashlib.sha1(np.ascontiguousarray(a, dtype=np.float32).tobytes()).hexdigest()

    class Oracle(DescriptorModel):
        def __init__(self):
            super().__init__(64, 64, len(keys))
            self.dummy = torch.nn.Parameter(torch.zeros(1))
            self.position_of = {
                key(image_input(sequence.load_image(i))): p
                for i, p in enumerate(sequence.poses_gt.positions_xyz)
            }

        def _describe_images(self, x):
            return torch.from_numpy(np.stack([code(self.position_of[key(xi.numpy())]) for xi in x]))

    return Oracle(), MapDatabase(np.stack([code(k) for k in keys]), T_world_key, {"oracle": 1})


def run_one(args: dict) -> dict:
    """Localize one traversal (in a fresh process) and return its benchmark row."""
    import torch

    from i3dslam.config import load_config
    from i3dslam.dataset import Sequence
    from i3dslam.evaluation import evaluate_run
    from i3dslam.geometry import read_tum
    from i3dslam.loc.config import LocalizeConfig
    from i3dslam.loc.database import MapDatabase
    from i3dslam.loc.localize_run import localize
    from i3dslam.models import load_checkpoint

    torch.set_num_threads(1)
    seq = Sequence.open(Path(args["sequence"]))
    config = load_config(args["config"], LocalizeConfig)
    if args["oracle"]:
        model, db = _oracle(seq, read_tum(Path(args["data"]) / "map" / "lidar_poses.tum"))
    else:
        db = MapDatabase.load(args["db"])
        model, _, _ = load_checkpoint(args["ckpt"], config.device)
    retriever = None
    if args["wrong_first_fix_m"] is not None:
        from wrong_fix import WrongFirstFix, image_key

        truth_of = {image_key(seq.load_image(i)): T for i, T in enumerate(seq.poses_gt.T_world_cam)}
        rng = np.random.default_rng([args["seed"], zlib.crc32(seq.name.encode())])
        model = model.eval()
        retriever = WrongFirstFix(
            db, model, config.retrieval, truth_of, args["wrong_first_fix_m"], rng
        )
    start = time.perf_counter()
    run_dir = localize(
        seq,
        db,
        model,
        config,
        Path(args["out"]) / seq.name,
        gt=seq.poses_gt,
        max_frames=args["max_frames"],
        retriever=retriever,
    )
    wall_sec = time.perf_counter() - start
    m = json.loads((run_dir / "metrics.json").read_text())
    timing = json.loads((run_dir / "timing.json").read_text())
    e = evaluate_run(run_dir, seq.root / "poses_gt.tum")
    return {
        "sequence": seq.name,
        "condition": seq.meta.condition,
        "resolution": f"{seq.meta.camera.width}x{seq.meta.camera.height}",
        "frames": m["n_frames"],
        "vo_ape_sim3_m": e["vo"]["ape_rmse_m"],
        "vo_tracked_fraction": e["vo"]["tracked_fraction"],
        "fused_ape_m": (e["fused"]["ape"] or {}).get("rmse_m"),
        "fused_online_ape_m": (e.get("fused_online", {}).get("ape") or {}).get("rmse_m"),
        "ape_ratio": e["ape_ratio_fused_to_vo"],
        "localized_fraction": m["localized_fraction"],
        "time_to_first_fix_sec": m["fix"]["time_to_first_fix_sec"],
        "time_to_refix_sec": m["fix"]["time_to_refix_sec"],
        # keyframes each wrong first fix (> 10 m off) took to be corrected (None: never)
        "wrong_fix_corrected_after_keyframes": [
            seg.get("corrected_after_keyframes")
            for seg in m["fix"]["segments"]
            if (seg.get("fix_error_m") or 0.0) > WRONG_FIX_M
        ],
        "heading_error_median_deg": m["online_heading_error"]["median_deg"],
        "heading_error_p95_deg": m["online_heading_error"]["p95_deg"],
        "rate_hz": timing["rate_hz"],
        "realtime_factor": timing["realtime_factor"],
        "realtime_factor_cpu": timing["realtime_factor_cpu"],
        "mean_ms": timing["per_stage_ms"] | {"total": timing["total_ms"]},
        "peak_rss_mb": m["peak_rss_mb"],
        "wall_sec_with_io_and_eval": wall_sec,
        "run_dir": str(run_dir),
    }


def _wrong_fixes(corrected_after: list[int | None]) -> str:
    """The wrong fixes' count and each one's keyframes to correct ("never": not), or 0."""
    if not corrected_after:
        return "0"
    each = ", ".join("never" if k is None else str(k) for k in corrected_after)
    return f"{len(corrected_after)} ({each})"


def markdown(rows: list[dict], summary: dict, title: str) -> str:
    lines = [
        f"## {title}",
        "",
        "| traversal | condition | VO APE Sim(3) (m) | fused APE none (m) | online APE (m) | "
        "ratio | localized | first fix (s) | re-fix (s) | wrong fixes (keyframes to correct) | "
        "heading median / p95 (deg) | real time | ms/frame (vo/desc/retr/backend) | "
        "peak RSS (MB) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        ms = r["mean_ms"]
        stages = "/".join(
            fmt(ms[k]["mean"], ".1f") for k in ("vo", "descriptor", "retrieval", "backend")
        )
        lines.append(
            f"| {r['sequence']} | {r['condition']} | {fmt(r['vo_ape_sim3_m'], '.2f')} | "
            f"{fmt(r['fused_ape_m'], '.2f')} | {fmt(r['fused_online_ape_m'], '.2f')} | "
            f"{fmt(r['ape_ratio'])} | {r['localized_fraction']:.0%} | "
            f"{fmt(r['time_to_first_fix_sec'], '.1f')} | "
            f"{', '.join(fmt(x, '.1f') for x in r['time_to_refix_sec']) or '-'} | "
            f"{_wrong_fixes(r['wrong_fix_corrected_after_keyframes'])} | "
            f"{fmt(r['heading_error_median_deg'], '.1f')} / "
            f"{fmt(r['heading_error_p95_deg'], '.1f')} | "
            f"{fmt(r['realtime_factor'], '.1f', 'x')} @ {r['rate_hz']:g} Hz | {stages} | "
            f"{r['peak_rss_mb']:.0f} |"
        )
    s = summary
    meets = s["meets"]
    lines += [
        "",
        f"mean fused APE {fmt(s['fused_ape_mean_m'], '.2f')} m (target <= 2 m and <= 1/10 of "
        f"VO's {fmt(s['vo_ape_mean_m'], '.2f')} m: {meets['ape']}); real time "
        f"{fmt(s['realtime_min'], '.1f')}x worst (target >= 2x: {meets['realtime']}); "
        f"peak RSS {s['peak_rss_max_mb']:.0f} MB (target <= 1536: {meets['rss']})",
    ]
    return "\n".join(lines) + "\n"


def summarize(rows: list[dict]) -> dict:
    def mean(key):
        vals = [r[key] for r in rows if r[key] is not None]
        return float(np.mean(vals)) if vals else None

    fused, vo = mean("fused_ape_m"), mean("vo_ape_sim3_m")
    rt = min((r["realtime_factor"] for r in rows if r["realtime_factor"]), default=None)
    rss = max((r["peak_rss_mb"] for r in rows), default=0.0)
    ape_ok = (
        fused is not None
        and vo is not None
        and fused <= min(TARGETS["fused_ape_max_m"], TARGETS["ape_ratio_max"] * vo)
    )
    return {
        "fused_ape_mean_m": fused,
        "vo_ape_mean_m": vo,
        "localized_fraction_mean": mean("localized_fraction"),
        "realtime_min": rt,
        "peak_rss_max_mb": rss,
        "targets": TARGETS,
        "meets": {
            "ape": ape_ok,
            "realtime": rt is not None and rt >= TARGETS["realtime_min"],
            "rss": rss <= TARGETS["peak_rss_max_mb"],
        },
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True, help="dataset folder")
    parser.add_argument("--db", type=Path, help="map database (.npz)")
    parser.add_argument(
        "--ckpt",
        type=Path,
        default=Path(__file__).resolve().parent.parent
        / "i3dslam"
        / "checkpoints"
        / "i3dloc_small.pt",
    )
    parser.add_argument(
        "--config",
        type=Path,
        default=Path(__file__).resolve().parent.parent / "configs" / "localize" / "default.yaml",
    )
    parser.add_argument("--sequences", nargs="*", help="traversal names (default: eval split)")
    parser.add_argument("--max-frames", type=int, default=None)
    parser.add_argument("--oracle", action="store_true", help="perfect place recognition")
    parser.add_argument(
        "--wrong-first-fix", type=float, metavar="D", help="start each run from a wrong fix D m off"
    )
    parser.add_argument("--seed", type=int, default=0, help="draws the wrong fix's place")
    parser.add_argument("--out", type=Path, default=Path("runs/bench_localize"))
    args = parser.parse_args()
    if not args.oracle and args.db is None:
        parser.error("--db is required (or --oracle)")
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    ctx = mp.get_context("spawn")  # a fresh process per traversal: its own peak RSS
    for seq_dir in _sequences(args.data, args.sequences):
        job = {
            "sequence": str(seq_dir),
            "data": str(args.data),
            "db": args.db,
            "ckpt": args.ckpt,
            "config": args.config,
            "oracle": args.oracle,
            "max_frames": args.max_frames,
            "out": str(args.out),
            "wrong_first_fix_m": args.wrong_first_fix,
            "seed": args.seed,
        }
        with ProcessPoolExecutor(max_workers=1, mp_context=ctx) as pool:
            rows.append(pool.submit(run_one, job).result())
        print(
            f"{seq_dir.name}: fused {fmt(rows[-1]['fused_ape_m'], '.2f')} m, VO "
            f"{fmt(rows[-1]['vo_ape_sim3_m'], '.2f')} m",
            flush=True,
        )
    summary = summarize(rows)
    title = "bench_localize" + (" (ORACLE retrieval: diagnostic)" if args.oracle else "")
    if args.wrong_first_fix is not None:
        title += f" (a wrong first fix {args.wrong_first_fix:g} m off injected)"
    text = markdown(rows, summary, f"{title}: {args.data}, load {os.getloadavg()[0]:.1f}")
    print(text)
    (args.out / "bench_localize.md").write_text(text)
    payload = {"args": {k: str(v) for k, v in vars(args).items()}, "rows": rows, "summary": summary}
    (args.out / "bench_localize.json").write_text(json.dumps(payload, indent=1))


if __name__ == "__main__":
    main()
