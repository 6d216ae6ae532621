"""Benchmark: do no harm with real retrievals -- localize, then compare with the VO alone.

For each dataset, the real commands run in their own processes, as a user runs them:
``i3dslam map build`` (the database of ``--ckpt``), ``i3dslam localize`` of one eval
traversal with the same checkpoint, ``i3dslam eval``. Per dataset one row: route length,
frames, fused APE (no alignment: RMSE and mean) over the frames it localizes, online APE
(each frame's causal pose), the localized fractions of both, relocalizations and priors
held or gated out by the back end, and the VO-only baselines: one Sim(3) fitted to the truth
over the VO's first 30 m (no hindsight, the do-no-harm bar: fused must not be worse) and one
fitted to the whole truth (hindsight).
Targets (issues #15, #13): fused APE <= VO first-30 m; on a >= 1.5 km largescale test world
fused APE mean <= 3 m and <= 1/10 of VO first-30 m. Prints a markdown table, writes
``bench_no_harm.{md,json}`` under ``--out``.

    .venv/bin/python eval/bench_no_harm.py --out runs/no_harm \\
        --dataset data/burst_ls --dataset data/ls_test3101_fog \\
        [--ckpt i3dslam/checkpoints/i3dloc_general.pt] [--config LOCALIZE.yaml] \\
        [--max-frames N] [--reuse]

``--simulate SEED:CONDITION`` first simulates the last ``--dataset`` (unless it exists): a
largescale world with one 1.5 km eval traversal, the tiny preset's 256 x 128 camera at
5 Hz and LiDAR (``0:overcast`` made ``data/burst_ls``; ``3101:fog`` is a test world of
configs/sim/general.yaml, its condition unseen in training):

    .venv/bin/python eval/bench_no_harm.py --out runs/no_harm --simulate 3101:fog \\
        --dataset data/ls_test3101_fog

On 2 busy cores a 1.5 km simulation took ~22 min, its map build 5, localize ~25-60.
``--reuse`` keeps a finished database / run folder of an earlier call.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_faults import _fmt, cli, vo_ape_first_m  # noqa: E402

GENERAL_CKPT = Path(__file__).resolve().parents[1] / "i3dslam/checkpoints/i3dloc_general.pt"
TEST_MEAN_M, TEST_VO_SHARE = 3.0, 0.1  # issue #13's largescale row


def simulate_largescale(out: Path, seed: int, condition: str, route_m: float = 1500.0) -> Path:
    """One largescale world (``seed``) with a ``route_m`` eval traversal under ``condition``:
    the tiny preset's camera and LiDAR, every frame kept."""
    from i3dslam.config import SimConfig, TraversalPlan, load_preset
    from i3dslam.sim.simulate import simulate

    if (out / "splits.yaml").is_file():
        return out
    config = load_preset("sim", "tiny", SimConfig)
    world = config.worlds["largescale"].model_copy(
        update={
            "route_length_m": route_m,
            "traversals": TraversalPlan(train=[], eval=[condition]),
        }
    )
    config = config.model_copy(
        update={"worlds": {"largescale": world}, "max_frames_per_traversal": None}
    )
    return simulate("largescale", config, seed, out, overwrite=True)


def run_dataset(
    data: Path,
    work: Path,
    ckpt: Path,
    max_frames: int | None,
    reuse: bool,
    config: Path | None = None,
) -> dict:
    """Map build, localize (``config``: its YAML), eval of ``data``'s first eval traversal
    -> one row."""
    from i3dslam.dataset import Dataset

    name = Dataset.open(data).splits.eval[0]
    seq_dir, db, run = data / "sequences" / name, work / "db.npz", work / "localize"
    row = {"dataset": str(data), "sequence": name, "message": ""}
    work.mkdir(parents=True, exist_ok=True)
    steps = []
    if not (reuse and db.is_file()):
        steps.append(
            ("map", ["map", "build", "--data", str(data), "--out", str(db), "--ckpt", str(ckpt)])
        )
    if not (reuse and (run / "metrics.json").is_file()):
        args = ["localize", str(seq_dir), "--db", str(db), "--ckpt", str(ckpt)]
        args += ["--out", str(run), "--overwrite"]
        args += [] if max_frames is None else ["--max-frames", str(max_frames)]
        args += [] if config is None else ["--config", str(config)]
        steps.append(("localize", args))
    steps.append(("eval", ["eval", str(run), "--gt", str(seq_dir / "poses_gt.tum")]))
    for step, args in steps:
        exit_code, message = cli(*args)
        if exit_code:
            row["message"] = f"{step} exit {exit_code}: {message}"
            return row
    row.update(score_run(run))
    return row


def score_run(run: Path) -> dict:
    """The row's numbers from a localize run folder with its ``eval.json``."""
    from i3dslam.geometry import read_tum
    from i3dslam.vo.results import read_vo_trajectory

    result = json.loads((run / "eval.json").read_text())
    metrics = json.loads((run / "metrics.json").read_text())
    gt = read_tum(run / "poses_gt.tum")
    vo, _ = read_vo_trajectory(run)
    fused = result["fused"]["ape"] or {}
    online = (result.get("fused_online", {}).get("ape")) or {}
    backend = metrics["backend"]
    return {
        "route_m": float(gt.path_length_m()),
        "frames": metrics["n_frames"],
        "localized": result["fused"]["localized_fraction"],
        "localized_online": metrics["localized_fraction"],
        "fused_ape_m": fused.get("rmse_m"),
        "fused_mean_m": fused.get("mean_m"),
        "online_ape_m": online.get("rmse_m"),
        "n_priors": metrics["n_priors"],
        "relocalizations": backend["n_relocalizations"],
        "held": backend.get("n_priors_held", 0),
        "gated_out": backend["n_priors_gated_out"],
        "vo_first30m_m": vo_ape_first_m(gt, vo),
        "vo_whole_m": vo_ape_first_m(gt, vo, first_m=None),
        "vo_per_segment_m": result["vo"]["ape_rmse_m"],
    }


def verdict(row: dict) -> str:
    """``fused <= VO first-30 m`` (#15) and, for the test world, #13's two bounds."""
    fused, vo = row.get("fused_ape_m"), row.get("vo_first30m_m")
    if fused is None or vo is None:
        return "-"
    text = "no harm met" if fused <= vo else "no harm MISSED"
    mean = row["fused_mean_m"]
    ok = mean <= TEST_MEAN_M and mean <= TEST_VO_SHARE * vo
    return f"{text}; mean <= 3 m and <= VO/10 {'met' if ok else 'missed'}"


def table(rows: list[dict]) -> str:
    lines = [
        "| dataset | route (m) | frames | localized fused / online | fused APE RMSE / mean (m) "
        "| online APE (m) | reloc. / held / gated out | VO first-30 m Sim(3) (m) "
        "| VO whole Sim(3) (m) | verdict | note |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {Path(r['dataset']).name}/{r['sequence']} | {_fmt(r.get('route_m'), '{:.0f}')} "
            f"| {_fmt(r.get('frames'), '{}')} | {_fmt(r.get('localized'), '{:.0%}')} / "
            f"{_fmt(r.get('localized_online'), '{:.0%}')} | "
            f"{_fmt(r.get('fused_ape_m'))} / {_fmt(r.get('fused_mean_m'))} | "
            f"{_fmt(r.get('online_ape_m'))} | {_fmt(r.get('relocalizations'), '{}')} / "
            f"{_fmt(r.get('held'), '{}')} / {_fmt(r.get('gated_out'), '{}')} | "
            f"{_fmt(r.get('vo_first30m_m'))} | {_fmt(r.get('vo_whole_m'))} | {verdict(r)} | "
            f"{r['message'].replace('|', '/')} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="work folder and results")
    parser.add_argument("--dataset", type=Path, action="append", required=True)
    parser.add_argument("--ckpt", type=Path, default=GENERAL_CKPT, help="descriptor model")
    parser.add_argument("--simulate", help="SEED:CONDITION: simulate the (last) --dataset first")
    parser.add_argument("--max-frames", type=int, help="localize only the first N frames")
    parser.add_argument("--config", type=Path, help="localize config YAML")
    parser.add_argument("--reuse", action="store_true", help="keep finished steps")
    args = parser.parse_args()
    if args.simulate:
        seed, condition = args.simulate.split(":")
        simulate_largescale(args.dataset[-1], int(seed), condition)
    rows = []
    for data in args.dataset:
        work = args.out / data.name
        row = run_dataset(data, work, args.ckpt, args.max_frames, args.reuse, args.config)
        rows.append(row)
        print(f"{data}: {rows[-1]}", file=sys.stderr, flush=True)
    text = f"Real retrievals of {args.ckpt}\n\n{table(rows)}\n"
    (args.out / "bench_no_harm.md").write_text(text)
    (args.out / "bench_no_harm.json").write_text(json.dumps(rows, indent=1, default=float))
    print(text)


if __name__ == "__main__":
    main()
