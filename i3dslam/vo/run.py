"""Offline entry point of the VO stage: ``run_vo`` (a sequence -> a run folder); the run is
scored by ``i3dslam.evaluation.vo_eval.evaluate_vo`` (the stage never evaluates itself).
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
from ..prefetch import Prefetcher
from ..progress import NoProgress, Progress
from .config import VOConfig, adapt_to_width
from .results import TrackingStatus, write_vo_results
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
    log.info(
        "VO %s: %d/%d frames tracked in %d segments, %.1f fps",
        sequence.name,
        stats["tracked_frames"],
        n,
        stats["segments"],
        stats["fps"],
    )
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
