"""Benchmark: re-fix after a camera black-out, each run through the real ``i3dslam localize``.

For each traversal of a dataset, copies with a 5 s and a 10 s black-out (black frames,
``bench_faults.faulty_sequence``) starting ``--start-frac`` of the way in (default: the
middle) are localized in the map database by ``i3dslam localize``, each in its own process
as a user runs it; the clean traversal is either localized the same way or taken from an
earlier run folder (``--clean-runs DIR``: ``DIR/<traversal>/metrics.json``). Per row: exit
code, the online localized fraction of the frames *with light* (black frames are found in
the images, and any pose given to one is counted and flagged), time to first fix, time to
re-fix counted from the first frame with light after the black-out to the first online
pose from then on, the run's own ``fix`` re-fix times, online APE mean, fused APE (RMSE, no
alignment) and the online heading error. Prints a markdown table, writes
``bench_refix.{md,json}`` under ``--out``.

Issue targets: a 5 s black-out re-fixed <= 3 s after light returns; a 10 s black-out in the
middle of a 60 s traversal: >= 85 % of the frames with light localized online.

    .venv/bin/python eval/bench_refix.py --dataset DATA --db map_db.npz --out runs/refix \\
        [--sequences eval_01_snow ...] [--clean-runs runs/demo] [--reuse]

``--reuse`` keeps a row's finished run (its ``metrics.json``) from an earlier call. Each
localize run of a 600-frame 1024 x 512 traversal took 1-2 min on 2 shared cores (2026-12-16).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_faults import cli, faulty_sequence  # noqa: E402

TARGET_REFIX_SEC = {"blackout 5 s": 3.0}
TARGET_LIT_LOCALIZED = {"blackout 10 s": 0.85}


def black_frames(seq_dir: Path) -> np.ndarray:
    """``[N]`` bool: which of the sequence's frames are all black."""
    import cv2

    from i3dslam.dataset import Sequence

    seq = Sequence.open(seq_dir)
    return np.array([not cv2.imread(str(seq.image_path(i))).any() for i in range(len(seq))])


def localize_row(seq_dir: Path, run_dir: Path, args: argparse.Namespace) -> tuple[int, str]:
    """``i3dslam localize`` of ``seq_dir`` into ``run_dir`` (kept with ``--reuse``)."""
    if args.reuse and (run_dir / "metrics.json").is_file():
        return 0, ""
    extra = ["--ckpt", str(args.ckpt)] if args.ckpt else []
    extra += ["--config", str(args.config)] if args.config else []
    return cli(
        "localize", str(seq_dir), "--db", str(args.db), "--out", str(run_dir), "--overwrite", *extra
    )


def score(fault: str, seq_dir: Path, run_dir: Path) -> dict:
    """The row's numbers from the run folder and the (faulty) sequence's frames."""
    from i3dslam.dataset import Sequence
    from i3dslam.evaluation import evaluate_run
    from i3dslam.geometry import read_tum
    from i3dslam.timesync import nearest_in_time

    t_sec = Sequence.open(seq_dir).poses_gt.t_sec
    black = black_frames(seq_dir) if fault != "clean" else np.zeros(len(t_sec), bool)
    m = json.loads((run_dir / "metrics.json").read_text())
    done = run_dir / "eval.json"  # an earlier run's scores are read, not rewritten
    fresh = done.is_file() and done.stat().st_mtime >= (run_dir / "metrics.json").stat().st_mtime
    e = json.loads(done.read_text()) if fresh else evaluate_run(run_dir, seq_dir / "poses_gt.tum")
    online = np.zeros(len(t_sec), bool)
    online_path = run_dir / "fused_online.tum"
    if online_path.is_file() and online_path.read_text().strip():
        idx = nearest_in_time(t_sec, read_tum(online_path).t_sec)
        online[idx[idx >= 0]] = True
    fused_black = 0
    if (run_dir / "fused.tum").is_file() and (run_dir / "fused.tum").read_text().strip():
        idx = nearest_in_time(t_sec, read_tum(run_dir / "fused.tum").t_sec)
        fused_black = int(black[idx[idx >= 0]].sum())
    row = {
        "n_frames": len(t_sec),
        "n_black": int(black.sum()),
        "black_with_online_pose": int((online & black).sum()),
        "black_with_fused_pose": fused_black,
        "lit_localized_online": float(online[~black].mean()),
        "time_to_first_fix_sec": m["fix"]["time_to_first_fix_sec"],
        "run_refix_sec": m["fix"]["time_to_refix_sec"],
        "segments": m["fix"]["segments"],
        "refix_after_light_sec": None,
        "online_ape_mean_m": (e.get("fused_online", {}).get("ape") or {}).get("mean_m"),
        "fused_ape_m": (e["fused"]["ape"] or {}).get("rmse_m"),
        "heading_median_deg": m["online_heading_error"]["median_deg"],
        "heading_p95_deg": m["online_heading_error"]["p95_deg"],
        "backend": m.get("backend", {}),
    }
    if black.any():
        light = int(np.flatnonzero(black)[-1]) + 1  # the first frame with light again
        row["t_light_sec"] = float(t_sec[light]) if light < len(t_sec) else None
        fixed = np.flatnonzero(online[light:])
        if len(fixed):
            row["refix_after_light_sec"] = float(t_sec[light + fixed[0]] - t_sec[light])
    return row


def _fmt(value, pattern: str = "{:.2f}") -> str:
    return "-" if value is None else pattern.format(value)


def _target(r: dict) -> str:
    if r["fault"] in TARGET_REFIX_SEC:
        limit, value = TARGET_REFIX_SEC[r["fault"]], r.get("refix_after_light_sec")
        ok = value is not None and value <= limit
        return f"re-fix <= {limit:g} s " + ("met" if ok else "MISSED")
    if r["fault"] in TARGET_LIT_LOCALIZED:
        limit = TARGET_LIT_LOCALIZED[r["fault"]]
        ok = r.get("lit_localized_online", 0.0) >= limit
        return f"lit localized >= {limit:.0%} " + ("met" if ok else "MISSED")
    return ""


def table(rows: list[dict]) -> str:
    lines = [
        "| traversal | fault | exit | localized online (frames with light) | black frames "
        "(with a pose) | first fix (s) | re-fix after light (s) | run's re-fix (s) | "
        "online APE mean (m) | fused APE (m) | heading median / p95 (deg) | target |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if r["exit"]:
            lines.append(f"| {r['sequence']} | {r['fault']} | {r['exit']} | {r['message']} |")
            continue
        refix = ", ".join(_fmt(x, "{:.1f}") for x in r["run_refix_sec"]) or "-"
        lines.append(
            f"| {r['sequence']} | {r['fault']} | 0 | {r['lit_localized_online']:.0%} | "
            f"{r['n_black']} ({r['black_with_online_pose']} / {r['black_with_fused_pose']}) | "
            f"{_fmt(r['time_to_first_fix_sec'], '{:.1f}')} | "
            f"{_fmt(r['refix_after_light_sec'], '{:.1f}')} | {refix} | "
            f"{_fmt(r['online_ape_mean_m'])} | {_fmt(r['fused_ape_m'])} | "
            f"{_fmt(r['heading_median_deg'], '{:.1f}')} / "
            f"{_fmt(r['heading_p95_deg'], '{:.1f}')} | {_target(r)} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", type=Path, required=True, help="dataset folder")
    parser.add_argument("--db", type=Path, required=True, help="map database (.npz)")
    parser.add_argument("--out", type=Path, required=True, help="work folder and results")
    parser.add_argument("--sequences", nargs="*", help="traversal names (default: eval split)")
    parser.add_argument("--blackouts", default="5,10", help="black-out lengths (s), comma list")
    parser.add_argument("--start-frac", type=float, default=0.5, help="where black-outs start")
    parser.add_argument("--clean-runs", type=Path, help="folder of finished clean runs")
    parser.add_argument("--ckpt", type=Path, help="descriptor model (default: localize's)")
    parser.add_argument("--config", type=Path, help="localize config (default: localize's)")
    parser.add_argument("--reuse", action="store_true", help="keep finished runs")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    from i3dslam.dataset import Dataset

    names = args.sequences or [s.name for s in Dataset.open(args.dataset).split("eval")]
    faults = ["clean"] + [f"blackout {float(s):g} s" for s in args.blackouts.split(",")]
    rows = []
    for name in names:
        clean = args.dataset / "sequences" / name
        for fault in faults:
            row_dir = args.out / name / fault.replace(" ", "_")
            seq_dir, run_dir = clean, row_dir / "run"
            if fault == "clean" and args.clean_runs:
                run_dir, code, msg = args.clean_runs / name, 0, ""
            else:
                if fault != "clean":
                    rng = np.random.default_rng(args.seed)
                    if not (args.reuse and (run_dir / "metrics.json").is_file()):
                        faulty_sequence(clean, row_dir / "sequence", fault, rng, args.start_frac)
                    seq_dir = row_dir / "sequence"
                code, msg = localize_row(seq_dir, run_dir, args)
            row = {"sequence": name, "fault": fault, "exit": code, "message": msg}
            if code == 0:
                row |= score(fault, seq_dir, run_dir) | {"run_dir": str(run_dir)}
            rows.append(row)
            print(f"{name} {fault}: {row}", file=sys.stderr, flush=True)
    text = f"Black-outs in {args.dataset} (start {args.start_frac:.0%} in)\n\n{table(rows)}\n"
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bench_refix.md").write_text(text)
    (args.out / "bench_refix.json").write_text(json.dumps(rows, indent=1, default=float))
    print(text)


if __name__ == "__main__":
    main()
