"""Offline entry points of the VO stage: ``run_vo`` (a sequence -> a run folder) and
``evaluate_vo`` (a run folder + ground truth -> APE / RPE per segment and overall).
On a shared machine ``fps`` (wall clock) depends on the load, reported next to it;
``fps_cpu`` (tracking) and ``fps_cpu_with_io`` count this process's CPU seconds instead.

A run folder holds ``vo.tum`` (every tracked frame, ``T_vo_cam``, segments one after the
other), ``vo_keyframes.json`` (keyframes, relative motions and covariances, segments, lost
events, per-frame status), ``vo_config.yaml`` (the config resolved for the image width),
``vo_stats.json`` (counts and speed) and, after ``evaluate_vo``, ``vo_metrics.json``.
"""

from __future__ import annotations

import json
import logging
import os
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from ..config import save_config
from ..dataset import Sequence
from ..errors import DataError
from ..evaluation.trajectory_metrics import ape, rpe, split_by_segment
from ..geometry import Trajectory, read_tum
from ..prefetch import Prefetcher
from ..progress import NoProgress, Progress
from .config import VOConfig, adapt_to_width
from .results import TrackingStatus, read_vo_trajectory, write_vo_results
from .visual_odometry import get_visual_odometry

log = logging.getLogger(__name__)


def run_vo(
    sequence: Sequence,
    config: VOConfig,
    out_dir: Path,
    progress: Progress | None = None,
    max_frames: int | None = None,
) -> Path:
    """Track every frame of ``sequence`` (the first ``max_frames``) and write the run folder
    ``out_dir``; returns it. ``fps`` in ``vo_stats.json`` counts tracking time only (image
    decoding excluded); ``fps_with_io`` is the wall-clock rate with frames decoded ahead in
    a loader thread (``Prefetcher``), as a camera driver would deliver them."""
    progress = progress or NoProgress()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    cam = sequence.meta.camera
    resolved = adapt_to_width(config, cam.width)
    save_config(resolved, out_dir / "vo_config.yaml")
    vo = get_visual_odometry(resolved, cam.width, cam.height)
    n = len(sequence) if max_frames is None else min(max_frames, len(sequence))
    load = _frame_loader(sequence, (vo.extractor.work_w, vo.extractor.work_h))
    advance = progress.task(f"VO {sequence.name}", n)
    frames, track_sec, track_cpu_sec = [], 0.0, 0.0
    start, cpu_start = time.perf_counter(), time.process_time()
    load_avg = os.getloadavg()[0]
    prefetcher = Prefetcher(load, range(n))
    for i, image in prefetcher:  # decoded ahead, on the other core
        t0, c0, l0 = time.perf_counter(), time.process_time(), prefetcher.loader_cpu_sec
        frames.append(vo.track(image, float(sequence.t_sec[i])))
        track_sec += time.perf_counter() - t0
        track_cpu_sec += time.process_time() - c0 - (prefetcher.loader_cpu_sec - l0)
        advance(1)
    wall_sec, cpu_sec = time.perf_counter() - start, time.process_time() - cpu_start
    segments = {s: vo.trajectory(s) for s in range(vo.segment_id + 1)}
    write_vo_results(out_dir, vo.keyframes, frames, segments)
    status = [f.status for f in frames]
    stats = {
        "sequence": sequence.name,
        "condition": sequence.meta.condition,
        "resolution": [cam.width, cam.height],
        "frames": n,
        "tracked_frames": sum(len(t) for t in segments.values()),
        "lost_frames": status.count(TrackingStatus.LOST),
        "initializing_frames": status.count(TrackingStatus.INITIALIZING),
        "skipped_frames": vo.frame_check.summary(),  # frozen / black / bad timestamp
        "keyframes": len(vo.keyframes),
        "segments": sum(len(t) > 0 for t in segments.values()),
        "fps": n / max(track_sec, 1e-9),
        "fps_with_io": n / max(wall_sec, 1e-9),
        "fps_cpu": n / max(track_cpu_sec, 1e-9),  # tracking only, per CPU second
        "fps_cpu_with_io": n / max(cpu_sec, 1e-9),  # CPU seconds: what an idle machine gives
        "load_average_1min": [load_avg, os.getloadavg()[0]],  # at start and end
    }
    (out_dir / "vo_stats.json").write_text(json.dumps(stats, indent=1))
    log.info("VO %s: %d/%d frames tracked in %d segments, %.1f fps", sequence.name,
             stats["tracked_frames"], n, stats["segments"], stats["fps"])  # fmt: skip
    return out_dir


_REDUCED_GREY = {2: cv2.IMREAD_REDUCED_GRAYSCALE_2, 4: cv2.IMREAD_REDUCED_GRAYSCALE_4}


def _frame_loader(sequence: Sequence, work_size: tuple[int, int]) -> Callable[[int], np.ndarray]:
    """Frame ``i`` -> the image the VO tracks. Where the extractor works at 1/2 or 1/4 of the
    frame size, frames are decoded straight to grey at that size (``[h, w]`` uint8): no
    colour conversion nor resize of the full frame (PNG inflation itself costs the same)."""
    cam = sequence.meta.camera
    factor = cam.width // work_size[0]
    flag = _REDUCED_GREY.get(factor)
    if flag is None or (cam.width, cam.height) != (factor * work_size[0], factor * work_size[1]):
        return sequence.load_image

    def load(index: int) -> np.ndarray:
        grey = cv2.imread(str(sequence.image_path(index)), flag)
        if grey is None or grey.shape != (work_size[1], work_size[0]):
            return sequence.load_image(index)  # raises the dataset's DataError
        return grey

    return load


def evaluate_vo(run_dir: Path, gt_path: Path, delta_m: float = 10.0) -> dict:
    """APE (Sim(3)-aligned, per segment: monocular scale is per segment) and RPE per
    ``delta_m`` metres of a run folder against the ground truth ``gt_path`` (TUM).

    ``overall`` averages the segments weighted by their ground-truth length; a segment too
    short for RPE (or for an alignment) says so in ``rpe_note`` / ``ape_note``. The result
    is also written to ``run_dir/vo_metrics.json``.
    """
    run_dir, gt_path = Path(run_dir), Path(gt_path)
    traj_gt = read_tum(gt_path)
    spans = _segment_spans(run_dir)
    per_segment = []
    if spans:
        traj_est, segment_ids = read_vo_trajectory(run_dir)
        for segment_id, traj in split_by_segment(traj_est, segment_ids).items():
            per_segment.append(_evaluate_segment(segment_id, traj, traj_gt, delta_m))
    result = {
        "run_dir": str(run_dir),
        "gt": str(gt_path),
        "alignment": "sim3 per segment",
        "delta_m": delta_m,
        "segments": per_segment,
        "overall": _overall(per_segment, traj_gt),
    }
    (run_dir / "vo_metrics.json").write_text(json.dumps(result, indent=1))
    return result


def _segment_spans(run_dir: Path) -> list:
    path = run_dir / "vo_keyframes.json"
    if not path.is_file():
        raise DataError(f"{path}: file not found (not a VO run folder?)")
    try:
        return json.loads(path.read_text())["segments"]
    except (json.JSONDecodeError, KeyError) as exc:
        raise DataError(f"{path}: malformed VO results ({exc!r})") from None


def _evaluate_segment(segment_id: int, traj: Trajectory, traj_gt: Trajectory, delta_m: float):
    from evo.core.geometry import GeometryException

    inside = (traj_gt.t_sec >= traj.t_sec[0] - 1e-6) & (traj_gt.t_sec <= traj.t_sec[-1] + 1e-6)
    length_m = Trajectory(traj_gt.t_sec[inside], traj_gt.T_world_cam[inside]).path_length_m()
    row = {"segment_id": segment_id, "n_poses": len(traj), "length_m": length_m,
           "ape_rmse_m": None, "ape_scale": None, "rpe_percent": None, "rpe_mean_m": None,
           "rpe_pairs": 0, "ape_note": None, "rpe_note": None}  # fmt: skip
    try:
        result = ape(traj_gt, traj, alignment="sim3")
        row["ape_rmse_m"], row["ape_scale"] = result.rmse_m, result.scale
    except (DataError, GeometryException) as exc:
        row["ape_note"] = str(exc)
        return row
    if length_m < delta_m:
        row["rpe_note"] = f"too short for RPE ({length_m:.1f} m < {delta_m:g} m)"
        return row
    try:
        result = rpe(traj_gt, traj, delta_m=delta_m, alignment="sim3")
        row["rpe_percent"], row["rpe_mean_m"] = result.mean_percent, result.mean_m
        row["rpe_pairs"] = result.n_pairs
    except (DataError, GeometryException) as exc:
        row["rpe_note"] = str(exc)
    return row


def _overall(rows: list[dict], traj_gt: Trajectory) -> dict:
    def weighted(key: str) -> float | None:
        use = [r for r in rows if r[key] is not None]
        weight = sum(r["length_m"] for r in use)
        if not use or weight <= 0:
            return None
        return sum(r[key] * r["length_m"] for r in use) / weight

    n_poses = sum(r["n_poses"] for r in rows)
    return {
        "n_segments": len(rows),
        "n_poses": n_poses,
        "tracked_fraction": n_poses / len(traj_gt),
        "tracked_length_m": sum(r["length_m"] for r in rows),
        "gt_length_m": traj_gt.path_length_m(),
        "ape_rmse_m": weighted("ape_rmse_m"),
        "rpe_percent": weighted("rpe_percent"),
        "rpe_length_m": sum(r["length_m"] for r in rows if r["rpe_percent"] is not None),
    }
