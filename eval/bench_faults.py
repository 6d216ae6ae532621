"""Benchmark: faults injected into one traversal, each run through the real commands.

The camera faults (20 % dropped frames, 5 s and 10 s black-outs, a frozen camera, a corrupt
frame) are written into copies of the traversal and tracked by ``i3dslam vo``; the prior
faults corrupt the position priors: scattered outliers 30 / 50 %, a consistent 30 % burst
shifted 50 m at the start or in the middle, and wrong retrievals 40 / 60 % (map keyframe
positions, as a model that does not know the world returns them: half in runs of 5-15 that
move along the map with the camera, half at random). Every row then runs ``i3dslam fuse``
(VO odometry + priors -> map-frame trajectory), each command in its own process, so that
exit codes and stderr are the user's. Priors stand in for the localizer's retrievals: the
ground truth every second with 0.5 m noise (sigma 1 m), so that the faults are the only
errors. Per row: exit codes, the fraction of frames with a fused pose, fused APE (no
alignment) and its ratio to the clean run, the VO-only APE with a Sim(3) alignment over its
first 30 m (the do-no-harm bar: fused must not be worse) and the fused error after the fault.
Prints a markdown table, writes ``bench_faults.{md,json}``.

    .venv/bin/python eval/bench_faults.py --out runs/bench_faults --frames 400 \
        [--dataset DIR --sequence NAME]   # default: simulates the tiny campus (256 x 128)
        [--world-seed 1]                  # ... of another world

Do no harm on a long traversal of a world no model knows (largescale, 1.5 km, 256 x 128;
simulating took 22 min, its VO 23, each fuse row 3-7 min on 2 busy cores):

    i3dslam sim --world largescale --preset LS.yaml --seed 0 --out data/ls_1500
    .venv/bin/python eval/bench_faults.py --out runs/no_harm --dataset data/ls_1500 \
        --faults "retrievals 40% wrong,retrievals 60% wrong,burst 30% in middle"

(``LS.yaml``: the tiny preset's camera and LiDAR, ``max_frames_per_traversal: null`` and
``worlds: {largescale: {route_length_m: 1500, traversals: {train: [], eval: [overcast]}}}``.)
``--faults`` picks rows (clean always runs); ``--reuse-vo`` keeps the finished VO runs of an
earlier call; ``--backend-config YAML`` is passed to ``fuse --config``. On the tiny preset
150 frames (30 s at 5 Hz) take about 7 minutes on 2 busy cores, 400 frames (80 s, about
100 m) about 12; with 150 the VO segments around a black-out
are too short (9 s) for the back end to align them, so the black-out rows localize nothing.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

FRAME_FAULTS = (
    "clean",
    "dropped 20%",
    "blackout 5 s",
    "blackout 10 s",
    "frozen 30 frames",
    "corrupt frame",
)
PRIOR_FAULTS = (
    "outliers 30%",
    "outliers 50%",
    "burst 30% at start",
    "burst 30% in middle",
    "retrievals 40% wrong",
    "retrievals 60% wrong",
)
TARGET_RATIO = {
    "outliers 30%": 1.1,
    "outliers 50%": 1.3,
    "burst 30% at start": 2.0,
    "burst 30% in middle": 2.0,
}


def cli(*args: str) -> tuple[int, str]:
    """Run ``i3dslam ARGS`` in a fresh process -> (exit code, last stderr line)."""
    cmd = [sys.executable, "-c", "from i3dslam.cli import main; main()", *args]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    return proc.returncode, (lines[-1].strip() if lines else "")


def simulate_dataset(out: Path, frames: int, world_seed: int = 0) -> Path:
    """The tiny campus preset (world ``world_seed``) with one longer eval traversal
    (``frames`` at 5 Hz)."""
    from i3dslam.config import SimConfig, TraversalPlan, load_preset
    from i3dslam.sim.simulate import simulate

    if (out / "splits.yaml").is_file():
        return out
    config = load_preset("sim", "tiny", SimConfig)
    campus = config.worlds["campus"].model_copy(
        update={
            "route_length_m": 1.3 * frames / config.camera.rate_hz * config.camera.speed_mps,
            "traversals": TraversalPlan(train=[], eval=["sunny_noon"]),
        }
    )
    config = config.model_copy(
        update={"worlds": {"campus": campus}, "max_frames_per_traversal": frames}
    )
    return simulate("campus", config, world_seed, out, overwrite=True)


def faulty_sequence(
    clean: Path, out: Path, fault: str, rng: np.random.Generator, start_frac: float = 0.3
) -> Path:
    """A copy of sequence ``clean`` with ``fault`` written into its frames (a black-out or
    frozen stretch starts ``start_frac`` of the way in)."""
    import cv2

    from i3dslam.dataset import Sequence, image_name
    from i3dslam.geometry import Trajectory, write_tum

    seq = Sequence.open(clean)
    if out.exists():
        shutil.rmtree(out)
    (out / "images").mkdir(parents=True)
    shutil.copy(clean / "meta.yaml", out / "meta.yaml")
    n, t = len(seq), seq.poses_gt.t_sec
    keep = np.ones(n, bool)
    if fault == "dropped 20%":
        keep[rng.choice(np.arange(1, n), int(0.2 * n), replace=False)] = False
    source = {i: i for i in range(n)}
    black = set()
    start = int(start_frac * n)
    if fault.startswith("blackout"):
        seconds = float(fault.split()[1])
        black = set(np.flatnonzero((t >= t[start]) & (t < t[start] + seconds)))
    if fault == "frozen 30 frames":
        source.update({i: start for i in range(start, min(n, start + 30))})
    kept = np.flatnonzero(keep)
    for j, i in enumerate(kept):
        dst = out / "images" / image_name(j)
        if i in black:
            cam = seq.meta.camera
            cv2.imwrite(str(dst), np.zeros((cam.height, cam.width, 3), np.uint8))
        else:
            shutil.copy(seq.image_path(source[i]), dst)
    if fault == "corrupt frame":
        (out / "images" / image_name(len(kept) // 2)).write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    write_tum(out / "poses_gt.tum", Trajectory(t[kept], seq.poses_gt.T_world_cam[kept]))
    return out


def priors_of(gt, fault: str, rng: np.random.Generator, map_xyz: np.ndarray):
    """GT positions every second (0.5 m noise, sigma 1 m) with ``fault`` injected;
    ``map_xyz`` ``[K, 3]``: the map keyframes a wrong retrieval returns."""
    from i3dslam.backend import PriorSet

    rate = 1.0 / np.median(np.diff(gt.t_sec))
    idx = np.arange(0, len(gt), max(1, round(rate)))
    p = gt.positions_xyz[idx] + rng.normal(0.0, 0.5, (len(idx), 3)) * [1.0, 1.0, 0.2]
    m = len(idx)
    if fault.startswith("retrievals"):
        step_m = np.linalg.norm(np.diff(gt.positions_xyz[idx], axis=0), axis=1)
        travelled_m = np.concatenate([[0.0], np.cumsum(step_m)])
        share = float(fault.split()[1].rstrip("%")) / 100.0
        bad, p_bad = wrong_retrievals(travelled_m, share, rng, map_xyz)
        p[bad] = p_bad[bad]
    if fault.startswith("outliers"):
        bad = rng.random(m) < float(fault.split()[1].rstrip("%")) / 100.0
        angle = rng.uniform(0, 2 * np.pi, bad.sum())
        dist = rng.uniform(10.0, 60.0, bad.sum())
        p[bad, :2] += np.stack([np.cos(angle), np.sin(angle)], 1) * dist[:, None]
    elif fault.startswith("burst"):
        first = 0 if "start" in fault else int(0.35 * m)
        p[first : first + int(0.3 * m), :2] += [50.0, 0.0]  # one block, consistent shift
    return PriorSet(gt.t_sec[idx], p, np.ones(m))


def wrong_retrievals(
    travelled_m: np.ndarray, share: float, rng: np.random.Generator, map_xyz: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """What a model that does not know the world returns for ``share`` of the priors (at
    travelled distances ``[M]``): map keyframe positions ``map_xyz`` ``[K, 3]``, half of them
    in runs of 5-15 consecutive priors that move along the map with the camera (a similar
    place elsewhere), the rest at random. Returns the wrong mask ``[M]`` and positions."""
    m, k = len(travelled_m), len(map_xyz)
    bad, p = np.zeros(m, dtype=bool), np.zeros((m, 3))
    n_bad = int(share * m)
    for _ in range(10 * m):  # runs, until half the wrong ones are placed
        if bad.sum() >= n_bad // 2:
            break
        length = int(rng.integers(5, 16))
        first = int(rng.integers(0, max(1, m - length)))
        if bad[first : first + length].any():
            continue
        along_m = travelled_m[first : first + length] - travelled_m[first]
        j = int(rng.integers(k)) + rng.choice([-1, 1]) * np.round(along_m).astype(int)
        p[first : first + length] = map_xyz[np.clip(j, 0, k - 1)]
        bad[first : first + length] = True
    rest = rng.choice(np.flatnonzero(~bad), max(0, n_bad - int(bad.sum())), replace=False)
    p[rest], bad[rest] = map_xyz[rng.integers(k, size=len(rest))], True
    return bad, p


def map_keyframe_positions(dataset: Path) -> np.ndarray:
    """``[K, 3]`` camera positions of the map keyframes (every metre of the mapping route)."""
    import yaml

    from i3dslam.geometry import read_tum
    from i3dslam.loc.map_keyframes import map_keyframe_poses

    rig = dataset / "map" / "rig.yaml"
    offset_m = (
        yaml.safe_load(rig.read_text())["camera_height_above_lidar_m"] if rig.is_file() else 0
    )
    lidar_poses = read_tum(dataset / "map" / "lidar_poses.tum")
    return map_keyframe_poses(lidar_poses, 1.0, float(offset_m))[:, :3, 3]


def score(gt, fused_path: Path, vo_dir: Path, n_frames: int, after_sec: float | None) -> dict:
    """Localized fraction, fused APE (no alignment), VO APE over its first 30 m alignment."""
    from evo.core import sync

    from i3dslam.geometry import read_tum
    from i3dslam.vo.results import read_vo_trajectory

    row = {"localized": 0.0, "fused_ape_m": None, "after_m": None}
    row["vo_ape_first30m_m"] = vo_ape_first_m(gt, read_vo_trajectory(vo_dir)[0])
    if not fused_path.is_file() or not fused_path.read_text().strip():
        return row
    fused = read_tum(fused_path)
    ref, est = sync.associate_trajectories(gt.to_evo(), fused.to_evo(), max_diff=0.01)
    err = est.positions_xyz - ref.positions_xyz
    row["localized"] = len(fused) / n_frames
    row["fused_ape_m"] = _rmse(err)
    if after_sec is not None and (ref.timestamps > after_sec).any():
        row["after_m"] = _rmse(err[ref.timestamps > after_sec])
    return row


def vo_ape_first_m(gt, vo, first_m: float | None = 30.0) -> float | None:
    """APE RMSE (m) of the VO trajectory ``vo`` after one Sim(3) fit to the ground truth
    ``gt`` over its first ``first_m`` metres (no hindsight: what a first fix gives), or over
    the whole route (``first_m`` None); None with fewer than 4 poses."""
    from evo.core import sync

    if len(vo) <= 3:
        return None
    ref, est = sync.associate_trajectories(gt.to_evo(), vo.to_evo(), max_diff=0.01)
    n = -1
    if first_m is not None:
        step_m = np.linalg.norm(np.diff(ref.positions_xyz, axis=0), axis=1)
        n = max(3, int(np.searchsorted(np.concatenate([[0], np.cumsum(step_m)]), first_m)))
    est.align(ref, correct_scale=True, n=n)
    return _rmse(est.positions_xyz - ref.positions_xyz)


def _rmse(err: np.ndarray) -> float:
    return float(np.sqrt((np.linalg.norm(err, axis=1) ** 2).mean()))


def run_row(
    fault: str,
    seq_dir: Path,
    work: Path,
    clean_vo: Path | None,
    seed: int,
    map_xyz: np.ndarray,
    reuse_vo: bool = False,
    backend_config: Path | None = None,
) -> dict:
    """Track (unless a prior fault reuses ``clean_vo``; ``reuse_vo``: keep a finished VO run
    of an earlier call), write priors, fuse, score."""
    from i3dslam.backend import write_priors
    from i3dslam.dataset import Sequence
    from i3dslam.vo.results import read_vo_trajectory

    rng = np.random.default_rng(seed)
    row_dir = work / fault.replace(" ", "_").replace("%", "pct")
    row_dir.mkdir(parents=True, exist_ok=True)
    if clean_vo is None:
        if fault != "clean":
            seq_dir = faulty_sequence(seq_dir, row_dir / "sequence", fault, rng)
        vo_dir = row_dir / "vo"
        if reuse_vo and (vo_dir / "vo_stats.json").is_file():
            vo_exit, vo_msg = 0, ""
        else:
            vo_exit, vo_msg = cli("vo", str(seq_dir), "--out", str(vo_dir), "--overwrite")
    else:
        vo_dir, vo_exit, vo_msg = clean_vo, 0, ""
    gt = Sequence.open(seq_dir).poses_gt if vo_exit == 0 else None
    row = {"fault": fault, "vo_exit": vo_exit, "fuse_exit": None, "message": vo_msg}
    if gt is None:
        return row
    priors = write_priors(row_dir / "priors.txt", priors_of(gt, fault, rng, map_xyz))
    traj, segment_ids = read_vo_trajectory(vo_dir)
    np.savetxt(row_dir / "segments.txt", segment_ids, fmt="%d")
    fused = row_dir / "fused.tum"
    fused.unlink(missing_ok=True)
    row["fuse_exit"], msg = cli(
        "fuse",
        "--odometry",
        str(vo_dir / "vo.tum"),
        "--priors",
        str(priors),
        "--segments",
        str(row_dir / "segments.txt"),
        "--out",
        str(fused),
        *([] if backend_config is None else ["--config", str(backend_config)]),
    )
    row["message"] = msg if row["fuse_exit"] else ""
    stats = json.loads((vo_dir / "vo_stats.json").read_text())
    row["skipped_frames"] = sum(stats.get("skipped_frames", {}).values())
    row["after_sec"] = _fault_end_sec(fault, gt)
    row.update(score(gt, fused, vo_dir, len(gt), row["after_sec"]))
    return row


def _fault_end_sec(fault: str, gt) -> float | None:
    """When a camera fault in the middle ends (its error afterwards is reported)."""
    t = gt.t_sec
    start = t[int(0.3 * len(t))]
    if fault.startswith("blackout"):
        return start + float(fault.split()[1])
    if fault.startswith("frozen"):
        return t[min(len(t) - 1, int(0.3 * len(t)) + 30)]
    return None


def _fmt(value, pattern: str = "{:.2f}") -> str:
    return "-" if value is None else pattern.format(value)


def table(rows: list[dict]) -> str:
    clean = rows[0]
    lines = [
        "| fault | exit (vo / fuse) | localized | fused APE (m) | x clean | VO APE, "
        "first-30 m Sim(3) (m) | after the fault (m) | target | note |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        ratio = None
        if r.get("fused_ape_m") is not None and clean.get("fused_ape_m"):
            ratio = r["fused_ape_m"] / clean["fused_ape_m"]
        target, ok = _target(r, ratio)
        after = _fmt(r.get("after_m"))
        if r.get("clean_after_m") is not None:
            after += f" (clean {r['clean_after_m']:.2f})"
        note = r["message"] or (
            f"{r['skipped_frames']} frames skipped" if r.get("skipped_frames") else ""
        )
        lines.append(
            f"| {r['fault']} | {r['vo_exit']} / {_fmt(r['fuse_exit'], '{}')} | "
            f"{_fmt(r.get('localized'), '{:.0%}')} | {_fmt(r.get('fused_ape_m'))} | "
            f"{_fmt(ratio)} | {_fmt(r.get('vo_ape_first30m_m'))} | {after} | "
            f"{target} {'' if ok is None else ('met' if ok else 'MISSED')} | "
            f"{note.replace('|', '/')} |"
        )
    return "\n".join(lines)


def _target(r: dict, ratio: float | None) -> tuple[str, bool | None]:
    fault = r["fault"]
    if fault in TARGET_RATIO:
        limit = TARGET_RATIO[fault]
        return f"<= {limit}x clean", ratio is not None and ratio <= limit
    if fault.startswith("frozen"):
        ok = (
            r.get("skipped_frames", 0) >= 29
            and r.get("after_m") is not None
            and (r["after_m"] <= r.get("clean_after_m", np.inf) + 0.5)
        )
        return "skipped, after <= clean + 0.5 m", ok
    if fault == "corrupt frame":
        return "exit 1, one line", r["vo_exit"] == 1
    if r.get("fused_ape_m") is None or r.get("vo_ape_first30m_m") is None:
        return "fused <= VO", None
    return "fused <= VO", r["fused_ape_m"] <= r["vo_ape_first30m_m"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="work folder and results")
    parser.add_argument("--dataset", type=Path, help="dataset folder (default: simulate tiny)")
    parser.add_argument("--sequence", help="traversal name (default: the first eval one)")
    parser.add_argument("--frames", type=int, default=150, help="frames of the simulated one")
    parser.add_argument("--seed", type=int, default=0, help="seed of the injected faults")
    parser.add_argument("--world-seed", type=int, default=0, help="world of the simulated one")
    parser.add_argument(
        "--faults", help="comma-separated rows to run (default: all; clean always runs)"
    )
    parser.add_argument(
        "--reuse-vo", action="store_true", help="keep finished VO runs of an earlier call"
    )
    parser.add_argument("--backend-config", type=Path, help="fuse --config (back-end YAML)")
    args = parser.parse_args()
    from i3dslam.dataset import Dataset
    from i3dslam.geometry import read_tum

    data = args.dataset or simulate_dataset(args.out / "dataset", args.frames, args.world_seed)
    name = args.sequence or Dataset.open(data).splits.eval[0]
    seq_dir = Path(data) / "sequences" / name
    work = args.out / "rows"
    chosen = FRAME_FAULTS + PRIOR_FAULTS
    if args.faults:
        chosen = [f.strip() for f in args.faults.split(",")]
        unknown = sorted(set(chosen) - set(FRAME_FAULTS + PRIOR_FAULTS))
        if unknown:
            parser.error(f"unknown faults {unknown}; known: {FRAME_FAULTS + PRIOR_FAULTS}")
    map_xyz = map_keyframe_positions(Path(data))
    rows, clean_vo = [], work / "clean" / "vo"
    for fault in ["clean"] + [f for f in chosen if f != "clean"]:
        vo = clean_vo if fault in PRIOR_FAULTS else None
        rows.append(
            run_row(
                fault, seq_dir, work, vo, args.seed, map_xyz, args.reuse_vo, args.backend_config
            )
        )
        print(f"{fault}: {rows[-1]}", file=sys.stderr, flush=True)
    clean_fused = work / "clean" / "fused.tum"
    for r in rows:  # the clean run's error over the same stretch, for comparison
        if r.get("after_sec") is not None and clean_fused.is_file():
            gt = read_tum(seq_dir / "poses_gt.tum")
            r["clean_after_m"] = score(gt, clean_fused, clean_vo, len(gt), r["after_sec"])[
                "after_m"
            ]
    text = f"Faults injected into {seq_dir}\n\n{table(rows)}\n"
    (args.out / "bench_faults.md").write_text(text)
    (args.out / "bench_faults.json").write_text(json.dumps(rows, indent=1, default=float))
    print(text)


if __name__ == "__main__":
    main()
