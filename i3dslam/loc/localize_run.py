"""Offline entry point of online localization: ``localize(sequence, db, model, config, out)``.

Plays a sequence frame by frame through a ``Localizer`` (exactly as live: each frame sees
only the past) and writes the run folder::

    fused.tum              T_world_cam of every localized frame after the last back-end update
                           (smoothed: ``Localizer.trajectories``; map frame, metres)
    fused_online.tum       each frame's pose as it was output online (causal)
    fused_keyframes.tum    the back end's final keyframe estimates
    vo.tum, vo_keyframes.json   the VO-only baseline (``write_vo_results``)
    priors.txt             the retrieval priors used (``t x y z sigma_m [yaw_rad sigma_yaw_rad]``)
    timing.json            ms per stage per frame, mean / p95, real-time factor
    localize_config.yaml   the resolved config
    metrics.json           run statistics (``Localizer.summary``, the queries made, time to
                           first fix / re-fix per segment, online heading error with ``gt``)

Scoring and plots are not made here: ``i3dslam.evaluation`` does them on the run folder
(``pipelines.localize_eval.evaluate_and_plot``, as ``i3dslam localize`` does after it).
"""

from __future__ import annotations

import json
import logging
import resource
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from ..backend import PriorSet, write_priors
from ..config import save_config
from ..dataset import Sequence
from ..evaluation.fix_metrics import (
    fix_errors,
    fix_summary,
    fix_times,
    heading_errors_deg,
    heading_summary,
)
from ..geometry import Trajectory, write_tum
from ..models.base import DescriptorModel
from ..models.factory import resolve_device
from ..prefetch import Prefetcher
from ..progress import NoProgress, Progress
from ..timesync import nearest_in_time
from ..vo import TrackingStatus, write_vo_results
from ..vo.config import adapt_to_width
from .config import LocalizeConfig
from .database import MapDatabase
from .localizer import STAGES, LocalizerTrajectories, StepResult, get_localizer
from .retriever import Retriever

logger = logging.getLogger(__name__)

FrameCallback = Callable[[StepResult, float | None], None]


def localize(
    sequence: Sequence,
    db: MapDatabase,
    model: DescriptorModel,
    config: LocalizeConfig,
    out_dir: Path,
    progress: Progress | None = None,
    gt: Trajectory | None = None,
    on_frame: FrameCallback | None = None,
    max_frames: int | None = None,
    retriever: Retriever | None = None,
) -> Path:
    """Localize every frame of ``sequence`` (the first ``max_frames``) in the map ``db`` and
    write the run folder ``out_dir`` (layout in the module docstring); returns it.
    ``retriever``: the localizer's (``get_localizer``), e.g. a benchmark's fault injector.

    ``gt`` (``T_world_cam`` per frame, e.g. ``sequence.poses_gt``) gives the running error
    passed to ``on_frame(step, position_error_m or None)``, called after every frame.
    Timings exclude image decoding.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    cam = sequence.meta.camera
    config = config.model_copy(update={"vo": adapt_to_width(config.vo, cam.width)})
    save_config(config, out_dir / "localize_config.yaml")
    torch.set_num_threads(config.threads)
    model = model.to(resolve_device(config.device)).eval()
    localizer = get_localizer(config, model, db, cam.width, cam.height, retriever)
    n = len(sequence) if max_frames is None else min(max_frames, len(sequence))
    advance = (progress or NoProgress()).task(f"localize {sequence.name}", n)
    gt_index = None if gt is None else nearest_in_time(gt.t_sec, sequence.t_sec[:n])
    steps: list[StepResult] = []
    cpu_ms = np.zeros(n)
    online_error_m = np.full(n, np.nan)  # against the ground truth, where localized
    prefetcher = Prefetcher(sequence.load_image, range(n))
    for i, image in prefetcher:  # decoded ahead, on the other core
        cpu_start, loader_start = time.process_time(), prefetcher.loader_cpu_sec
        step = localizer.step(image, float(sequence.t_sec[i]))
        cpu_ms[i] = 1000.0 * (
            time.process_time() - cpu_start - (prefetcher.loader_cpu_sec - loader_start)
        )
        steps.append(step)
        error_m = None
        if step.localized and gt_index is not None and gt_index[i] >= 0:
            p_gt = gt.T_world_cam[gt_index[i], :3, 3]
            error_m = float(np.linalg.norm(step.T_world_cam[:3, 3] - p_gt))
            online_error_m[i] = error_m
        if on_frame is not None:
            on_frame(step, error_m)
        advance(1)
    peak_rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    trajectories = localizer.trajectories()
    timing = _write_results(out_dir, trajectories, steps, cpu_ms, cam.rate_hz)
    metrics = _run_stats(sequence, steps, localizer.summary(), timing)
    metrics["peak_rss_mb"] = peak_rss_mb
    metrics["fix"] = _fix_stats(steps, None if gt is None else online_error_m[: len(steps)])
    if gt is not None:
        errors = heading_errors_deg(gt, trajectories.online)
        metrics["online_heading_error"] = heading_summary(errors)
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=1))
    logger.info("localize %s: %d/%d frames localized", sequence.name, metrics["n_localized"], n)
    return out_dir


# --------------------------------------------------------------------------- outputs


def _write_results(
    out_dir: Path, out: LocalizerTrajectories, steps: list[StepResult], cpu_ms, rate_hz: float
) -> dict:
    write_tum(out_dir / "fused_online.tum", out.online)
    write_tum(out_dir / "fused.tum", out.smoothed)
    write_tum(out_dir / "fused_keyframes.tum", out.keyframes)
    write_vo_results(out_dir, list(out.vo_keyframes), [s.vo for s in steps], out.vo_segments)
    used = [s.retrieval.prior for s in steps if s.retrieval is not None and s.retrieval.prior]
    t_used = [s.t_sec for s in steps if s.retrieval is not None and s.retrieval.prior]
    priors = PriorSet(
        np.array(t_used),
        np.array([p.position_world_m for p in used]).reshape(-1, 3),
        np.array([p.sigma_m for p in used]),
        np.array([np.nan if p.yaw_world_rad is None else p.yaw_world_rad for p in used]),
        np.array([np.nan if p.sigma_yaw_rad is None else p.sigma_yaw_rad for p in used]),
    )
    write_priors(out_dir / "priors.txt", priors)
    timing = timing_summary(steps, rate_hz, cpu_ms)
    (out_dir / "timing.json").write_text(json.dumps(timing, indent=1))
    return timing


def timing_summary(
    steps: list[StepResult], rate_hz: float, cpu_ms: np.ndarray | None = None
) -> dict:
    """Per stage mean / p95 / max wall-clock ms over all frames (``descriptor`` also over
    the frames that ran it), the total per frame, and the real-time factor at ``rate_hz``
    (sequence duration over processing time: > 1 is faster than real time). ``cpu_ms``
    ``[N]``: process CPU time per frame (all threads), less disturbed by other jobs on a
    shared machine; gives ``cpu_ms`` and ``realtime_factor_cpu``."""
    ms = np.array([[s.timing_ms[k] for k in STAGES] for s in steps]).reshape(-1, len(STAGES))
    total = ms.sum(axis=1)

    def stats(values: np.ndarray) -> dict:
        if not len(values):
            return {"mean": None, "p95": None, "max": None, "n": 0}
        return {
            "mean": float(values.mean()),
            "p95": float(np.percentile(values, 95)),
            "max": float(values.max()),
            "n": int(len(values)),
        }

    ran = ms[:, STAGES.index("descriptor")] > 0
    total_sec = float(total.sum()) / 1000.0
    cpu_sec = float(np.sum(cpu_ms)) / 1000.0 if cpu_ms is not None else 0.0
    return {
        "rate_hz": rate_hz,
        "n_frames": len(steps),
        "stages": list(STAGES),
        "per_stage_ms": {k: stats(ms[:, i]) for i, k in enumerate(STAGES)},
        "descriptor_ms_when_run": stats(ms[ran, STAGES.index("descriptor")]),
        "total_ms": stats(total),
        "realtime_factor": (len(steps) / rate_hz) / total_sec if total_sec > 0 else None,
        "cpu_ms": stats(np.asarray(cpu_ms if cpu_ms is not None else [], dtype=float)),
        "realtime_factor_cpu": (len(steps) / rate_hz) / cpu_sec if cpu_sec > 0 else None,
        "frames_columns": ["frame_index", *STAGES],
        "frames": [[s.frame_index, *(round(s.timing_ms[k], 3) for k in STAGES)] for s in steps],
    }


def _fix_stats(steps: list[StepResult], online_error_m: np.ndarray | None) -> dict:
    """Time to first fix and to re-fix per VO segment, and with the per-frame online error
    against the ground truth the wrong fixes (``evaluation.fix_metrics``)."""
    if not steps:
        return fix_summary([], 0.0)
    t_sec = np.array([s.t_sec for s in steps])
    rows = fix_times(
        t_sec,
        np.array([s.vo.segment_id for s in steps]),
        np.array([s.vo_status is TrackingStatus.TRACKING for s in steps]),
        np.array([s.vo_status is TrackingStatus.SKIPPED for s in steps]),
        np.array([s.localized for s in steps]),
    )
    summary = fix_summary(rows, steps[0].t_sec)
    if online_error_m is not None:
        is_keyframe = np.array([s.keyframe is not None for s in steps], dtype=bool)
        summary.update(fix_errors(rows, t_sec, online_error_m, is_keyframe))
    return summary


def _run_stats(sequence: Sequence, steps: list[StepResult], summary: dict, timing: dict):
    queries = [s.retrieval for s in steps if s.retrieval is not None]
    n_loc = sum(s.localized for s in steps)
    return {
        "sequence": sequence.name,
        "condition": sequence.meta.condition,
        "resolution": [sequence.meta.camera.width, sequence.meta.camera.height],
        "n_frames": len(steps),
        "n_localized": n_loc,
        "localized_fraction": n_loc / max(len(steps), 1),
        "n_keyframes": summary["n_keyframes"],
        "n_skipped_frames": summary["n_skipped_frames"],  # frozen / black / bad timestamp
        "n_queries": {
            "global": sum(q.mode == "global" for q in queries),
            "local": sum(q.mode == "local" for q in queries),
        },
        "n_priors": sum(q.prior is not None for q in queries),
        "backend": summary["backend"],
        "scale_per_segment": summary["scale_per_segment"],
        "mean_ms_per_frame": timing["total_ms"]["mean"],
        "realtime_factor": timing["realtime_factor"],
        "realtime_factor_cpu": timing["realtime_factor_cpu"],
    }
