"""Benchmark: monocular VO on every traversal of simulated datasets, per world and condition.

Runs ``i3dslam.vo.run_vo`` on each train and eval traversal of each ``--data`` folder (one
per world type: campus, multistory stairs, largescale hills) and scores it with
``evaluate_vo`` (APE with Sim(3) alignment per segment, RPE per 10 m, length-weighted
over segments). Issue targets: RPE <= 2 % per 10 m in day conditions, >= 20 frames/s at
1024 x 512 on the 2-core machine, APE <= 1 % of the path on multistory and largescale;
failures (night, fog) are reported, not hidden. The frame rate is wall clock (tracking
only) next to the 1-minute load average, plus the rate in CPU seconds of this process
(what an idle machine would give).

    .venv/bin/python eval/bench_vo.py --data data/campus_small data/vo_terrain_multistory \
        data/vo_terrain_largescale --out runs/bench_vo

A dataset still being written (no ``splits.yaml`` yet) is benchmarked on its finished
traversals (those with ``poses_gt.tum``) and marked partial.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
from pathlib import Path

from i3dslam.config import load_config
from i3dslam.dataset import Dataset, Sequence
from i3dslam.evaluation.formatting import fmt
from i3dslam.evaluation.vo_eval import evaluate_vo
from i3dslam.geometry import Trajectory, write_tum
from i3dslam.vo.config import VOConfig
from i3dslam.vo.run import run_vo

ROOT = Path(__file__).resolve().parent.parent
TERRAIN = {"multistory", "largescale"}  # stairs and hills: APE <= 1 % of the path
DAY = {"sunny_noon", "overcast", "dusk", "rain", "autumn", "sunny_morning", "winter", "snow"}


def sequences_of(data: Path) -> tuple[list[Sequence], bool]:
    """All traversals (train then eval), and whether the dataset is complete."""
    if (data / "splits.yaml").is_file():
        ds = Dataset.open(data, load_map=False)
        return [*ds.split("train"), *ds.split("eval")], True
    done = sorted(p for p in (data / "sequences").iterdir() if (p / "poses_gt.tum").is_file())
    return [Sequence.open(p) for p in done], False


def bench_sequence(seq: Sequence, config: VOConfig, out: Path, max_frames: int | None) -> dict:
    run_dir = run_vo(seq, config, out / seq.name, max_frames=max_frames)
    stats = json.loads((run_dir / "vo_stats.json").read_text())
    n = stats["frames"]  # the ground truth of the frames run: tracked_fraction counts them
    gt = write_tum(
        run_dir / "poses_gt.tum", Trajectory(seq.poses_gt.t_sec[:n], seq.poses_gt.T_world_cam[:n])
    )
    metrics = evaluate_vo(run_dir, gt)
    o = metrics["overall"]
    length_m, ape_m = o["gt_length_m"], o["ape_rmse_m"]
    return {
        "sequence": seq.name,
        "world": seq.meta.world,
        "condition": seq.meta.condition,
        "frames": stats["frames"],
        "tracked_fraction": stats["tracked_frames"] / stats["frames"],
        "segments": stats["segments"],
        "lost_frames": stats["lost_frames"],
        "gt_length_m": o["gt_length_m"],
        "ape_sim3_m": ape_m,
        "ape_percent_of_path": None if ape_m is None or not length_m else 100 * ape_m / length_m,
        "rpe_percent_10m": o["rpe_percent"],
        "rpe_length_m": o["rpe_length_m"],
        "fps": stats["fps"],
        "fps_with_io": stats.get("fps_with_io"),
        "fps_cpu": stats["fps_cpu"],
        "fps_cpu_with_io": stats["fps_cpu_with_io"],
        "load_average_1min": stats["load_average_1min"],
        "resolution": stats["resolution"],
        "per_segment": metrics["segments"],
    }


def markdown(rows: list[dict], complete: bool) -> str:
    head = (
        "| world | sequence | condition | frames | tracked | segments | length (m) | "
        "APE Sim(3) (m) | APE (% of path) | RPE (% / 10 m) | fps (wall) | fps (wall, I/O) | "
        "fps (CPU) | fps (CPU, I/O) | load 1 min |"
    )
    lines = [head, "|" + "---|" * 15]
    for r in rows:
        lines.append(
            f"| {r['world']} | {r['sequence']} | {r['condition']} | {r['frames']} | "
            f"{r['tracked_fraction']:.0%} | {r['segments']} | {r['gt_length_m']:.1f} | "
            f"{fmt(r['ape_sim3_m'])} | {fmt(r['ape_percent_of_path'], '.2f')} | "
            f"{fmt(r['rpe_percent_10m'], '.2f')} | {r['fps']:.1f} | "
            f"{fmt(r.get('fps_with_io'), '.1f')} | {r['fps_cpu']:.1f} | "
            f"{r['fps_cpu_with_io']:.1f} | "
            f"{r['load_average_1min'][0]:.1f}-{r['load_average_1min'][1]:.1f} |"
        )
    notes = [
        "",
        "APE: RMSE after Sim(3) alignment of each segment (monocular scale); overall values "
        "are weighted by the ground-truth length of the segments. RPE: evo, translation, "
        "consecutive 10 m pairs. fps (wall): tracking only, on a shared 2-core machine at the "
        "load shown; fps (wall, I/O): the whole loop, frames decoded ahead in a loader thread; "
        "fps (CPU): tracking frames per CPU second of the process; with I/O: image decoding "
        "included.",
    ]
    if not complete:
        notes.append("Partial dataset: only the traversals finished when the benchmark ran.")
    return "\n".join(lines + notes) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--data", type=Path, nargs="+", default=[ROOT / "data" / "campus_small"], help="datasets"
    )
    parser.add_argument("--config", type=Path, default=ROOT / "configs" / "vo" / "default.yaml")
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "bench_vo")
    parser.add_argument("--max-frames", type=int, default=None, help="per traversal")
    parser.add_argument("--only", nargs="*", default=None, help="conditions to run")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING, format="%(message)s")

    config = load_config(args.config, VOConfig)
    sequences, complete = [], True
    for data in args.data:
        found, done = sequences_of(data)
        sequences += [(data, s) for s in found]
        complete &= done
    if args.only:
        sequences = [(d, s) for d, s in sequences if s.meta.condition in args.only]
    rows = []
    for data, seq in sequences:
        out = args.out / data.name if len(args.data) > 1 else args.out
        row = bench_sequence(seq, config, out, args.max_frames)
        rows.append(row)
        print(
            f"{seq.meta.world} {seq.name}: tracked {row['tracked_fraction']:.0%}, "
            f"{row['segments']} segments, APE {fmt(row['ape_sim3_m'])} m "
            f"({fmt(row['ape_percent_of_path'], '.2f')} % of the path), "
            f"RPE {fmt(row['rpe_percent_10m'], '.2f')} %, "
            f"{row['fps']:.1f} fps, {row['fps_cpu']:.1f} per CPU s",
            flush=True,
        )
    day = [r for r in rows if r["condition"] in DAY and r["rpe_percent_10m"] is not None]
    terrain = [r for r in rows if r["world"] in TERRAIN and r["ape_percent_of_path"] is not None]
    summary = {
        "datasets": [str(d) for d in args.data],
        "complete": complete,
        "max_frames": args.max_frames,
        "cpu_count": os.cpu_count(),
        "day_rpe_percent_max": max((r["rpe_percent_10m"] for r in day), default=None),
        "terrain_ape_percent_of_path_max": max(
            (r["ape_percent_of_path"] for r in terrain), default=None
        ),
        "fps_min": min((r["fps"] for r in rows), default=None),
        "fps_cpu_min": min((r["fps_cpu"] for r in rows), default=None),
        "target": {"day_rpe_percent": 2.0, "fps": 20.0, "terrain_ape_percent_of_path": 1.0},
        "rows": rows,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bench_vo.json").write_text(json.dumps(summary, indent=1))
    (args.out / "bench_vo.md").write_text(markdown(rows, complete))
    print(markdown(rows, complete))


if __name__ == "__main__":
    main()
