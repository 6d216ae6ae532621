"""Baseline: COLMAP's offline incremental mapping on the same panoramas as our VO.

pycolmap 4.2.1 extracts SIFT directly on equirect images (the ``EQUIRECTANGULAR`` camera
model, ``params=[W, H]``; ``params=[]`` would segfault), matches consecutive images
(``match_sequential``) and maps them (``incremental_mapping``). Every ``--step``-th frame of
one traversal is used. COLMAP's registered poses and our VO's poses at the same frames are
both scored with APE after Sim(3) alignment (issue target: ours within 3x of COLMAP's).

    .venv/bin/python eval/colmap_baseline.py \
        --sequence data/campus_small/sequences/train_00_sunny_noon --out runs/colmap_baseline
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import shutil
import time
from pathlib import Path

import numpy as np

from i3dslam.config import load_config
from i3dslam.dataset import Sequence, image_name
from i3dslam.evaluation.formatting import fmt
from i3dslam.evaluation.trajectory_metrics import ape, split_by_segment
from i3dslam.geometry import Trajectory, invert_pose, make_pose, write_tum
from i3dslam.timesync import nearest_in_time
from i3dslam.vo.config import VOConfig
from i3dslam.vo.results import read_vo_trajectory
from i3dslam.vo.run import run_vo

ROOT = Path(__file__).resolve().parent.parent


def colmap_trajectory(
    seq: Sequence, frames: list[int], work: Path, threads: int, overlap: int = 8
) -> dict:
    """Run pycolmap on ``frames`` of ``seq`` in ``work``; returns poses and timings."""
    import pycolmap

    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    database = work / "database.db"
    names = [image_name(i) for i in frames]
    cam = seq.meta.camera
    reader = pycolmap.ImageReaderOptions(
        camera_model="EQUIRECTANGULAR", camera_params=f"{cam.width},{cam.height}"
    )
    extraction = pycolmap.FeatureExtractionOptions(num_threads=threads, use_gpu=False)
    extraction.sift.max_num_features = 4000
    timings = {}
    t0 = time.perf_counter()
    pycolmap.extract_features(
        database,
        seq.root / "images",
        image_names=names,
        camera_mode=pycolmap.CameraMode.SINGLE,
        reader_options=reader,
        extraction_options=extraction,
        device=pycolmap.Device.cpu,
    )
    timings["extract_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    pycolmap.match_sequential(
        database,
        matching_options=pycolmap.FeatureMatchingOptions(num_threads=threads, use_gpu=False),
        pairing_options=pycolmap.SequentialPairingOptions(overlap=overlap),
        device=pycolmap.Device.cpu,
    )
    timings["match_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    options = pycolmap.IncrementalPipelineOptions(num_threads=threads)
    # A walker's consecutive panoramas have little parallax: the default 16 degrees of
    # triangulation angle finds no initial pair on short runs.
    options.mapper.init_min_tri_angle = 4.0
    models = pycolmap.incremental_mapping(database, seq.root / "images", work, options=options)
    timings["map_s"] = time.perf_counter() - t0
    if not models:
        return {"registered": 0, "models": 0, "trajectory": None, **timings}
    best = max(models.values(), key=lambda r: r.num_reg_images())
    t_sec, poses = [], []
    for image in best.images.values():
        if not image.has_pose:
            continue
        frame = int(Path(image.name).stem)
        rigid = image.cam_from_world()
        T_cam_world = make_pose(np.asarray(rigid.rotation.matrix()), np.asarray(rigid.translation))
        t_sec.append(float(seq.poses_gt.t_sec[frame]))
        poses.append(invert_pose(T_cam_world))
    order = np.argsort(t_sec)
    traj = Trajectory(np.asarray(t_sec)[order], np.asarray(poses)[order])
    return {
        "registered": len(traj),
        "models": len(models),
        "points3D": best.num_points3D(),
        "trajectory": traj,
        **timings,
    }


def at_times(traj: Trajectory, t_sec: np.ndarray) -> Trajectory:
    """The poses of ``traj`` paired in time (``nearest_in_time``) with one of ``t_sec``."""
    idx = nearest_in_time(traj.t_sec, t_sec)
    keep = np.unique(idx[idx >= 0])
    return Trajectory(traj.t_sec[keep], traj.T_world_cam[keep])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    day = ROOT / "data" / "campus_small" / "sequences" / "train_00_sunny_noon"
    parser.add_argument("--sequence", type=Path, default=day)
    parser.add_argument("--step", type=int, default=5, help="use every step-th frame")
    parser.add_argument("--max-frames", type=int, default=None, help="first frames only")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--config", type=Path, default=ROOT / "configs" / "vo" / "default.yaml")
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "colmap_baseline")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING, format="%(message)s")

    seq = Sequence.open(args.sequence)
    n = len(seq) if args.max_frames is None else min(args.max_frames, len(seq))
    frames = list(range(0, n, args.step))
    args.out.mkdir(parents=True, exist_ok=True)
    t_all = seq.poses_gt.t_sec[frames]
    gt = seq.poses_gt

    t0 = time.perf_counter()
    colmap = colmap_trajectory(seq, frames, args.out / "colmap", args.threads)
    colmap["total_s"] = time.perf_counter() - t0
    colmap_traj = colmap.pop("trajectory")
    result = {
        "sequence": str(args.sequence),
        "condition": seq.meta.condition,
        "frames": n,
        "step": args.step,
        "images": len(frames),
        "load_average_1min": os.getloadavg()[0],
        "colmap": colmap,
    }
    if colmap_traj is not None and len(colmap_traj) >= 3:
        write_tum(args.out / "colmap.tum", colmap_traj)
        res = ape(gt, colmap_traj, alignment="sim3")
        colmap.update(ape_sim3_m=res.rmse_m, registered_fraction=len(colmap_traj) / len(frames))

    # Our VO on every frame; scored at the same subsampled frames, per segment (Sim(3)).
    t0 = time.perf_counter()
    run_dir = run_vo(seq, load_config(args.config, VOConfig), args.out / "vo", max_frames=n)
    traj, segment_ids = read_vo_trajectory(run_dir)
    ours: dict = {"total_s": time.perf_counter() - t0}
    sq_err, count = 0.0, 0
    for segment in split_by_segment(traj, segment_ids).values():
        seg = at_times(segment, t_all)
        if len(seg) < 3:
            continue
        res = ape(gt, seg, alignment="sim3")
        sq_err += res.rmse_m**2 * res.n_poses
        count += res.n_poses
    ours["ape_sim3_m"] = float(np.sqrt(sq_err / count)) if count else None
    ours["evaluated_fraction"] = count / len(frames)
    ours["segments"] = int(len(np.unique(segment_ids)))
    result["ours"] = ours
    if colmap.get("ape_sim3_m") and ours["ape_sim3_m"] is not None:
        result["ratio_ours_to_colmap"] = ours["ape_sim3_m"] / colmap["ape_sim3_m"]
    (args.out / "colmap_baseline.json").write_text(json.dumps(result, indent=1))

    md = [
        f"COLMAP baseline on {seq.name} ({seq.meta.condition}), frames 0..{n - 1}, every "
        f"{args.step}th ({len(frames)} images), load average {result['load_average_1min']:.1f}",
        "",
        "| method | poses scored | APE Sim(3) (m) | time (s) |",
        "|---|---|---|---|",
        f"| COLMAP incremental (SIFT, sequential) | {colmap['registered']}/{len(frames)} | "
        f"{fmt(colmap.get('ape_sim3_m'))} | {colmap['total_s']:.0f} |",
        f"| ours (VO, every frame, scored at the same frames) | {count}/{len(frames)} | "
        f"{fmt(ours['ape_sim3_m'])} | {ours['total_s']:.0f} |",
        "",
        f"ratio ours / COLMAP: {fmt(result.get('ratio_ours_to_colmap'), '.2f')} (target <= 3)",
    ]
    (args.out / "colmap_baseline.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
