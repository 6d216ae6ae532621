"""Score a localization run folder against ground truth: ``evaluate_run(run_dir, gt_path)``.

Conventions (see ``trajectory_metrics``): the fused trajectory ``fused.tum`` is already in the
map frame, so its APE uses **no alignment at all**; the VO-only baseline ``vo.tum`` has no
metric scale nor map frame, so it is scored with **Sim(3) alignment per VO segment**
(length-weighted over segments, as ``evaluate_vo``). RPE is over ``delta_m`` metres. Poses
are paired with the ground truth by time, as everywhere, with ``i3dslam.timesync``.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np

from ..errors import DataError
from ..geometry import Trajectory, read_tum
from ..timesync import MAX_DIFF_SEC, nearest_in_time
from .trajectory_metrics import ape, associate, per_pose_errors, require_shared_times, rpe
from .vo_eval import evaluate_vo

__all__ = ["MAX_DIFF_SEC", "evaluate_run", "nearest_in_time", "position_errors_m", "sim3_aligned"]

logger = logging.getLogger(__name__)


def evaluate_run(run_dir: str | Path, gt_path: str | Path, delta_m: float = 10.0) -> dict:
    """APE / RPE of ``run_dir``'s ``fused.tum`` (no alignment) and ``vo.tum`` (Sim(3) per
    segment) against ``gt_path`` (TUM, one pose per frame); writes ``run_dir/eval.json``.

    Keys: ``fused`` (``ape``, ``rpe``, ``n_poses``, ``localized_fraction``, ``note``),
    ``fused_online`` (each frame's causal online pose) and ``fused_keyframes`` (the back
    end's final keyframe estimates), when present, ``vo``
    (``ape_rmse_m``, ``rpe_percent``, ``tracked_fraction``, per ``segments``) and
    ``ape_ratio_fused_to_vo``. A ground truth that shares no timestamp with the run's poses
    raises ``DataError`` before anything is written (an existing ``eval.json`` is kept).
    """
    run_dir, gt_path = Path(run_dir), Path(gt_path)
    if not run_dir.is_dir():
        raise DataError(f"{run_dir}: run folder not found")
    traj_gt = read_tum(gt_path)
    _require_shared_times(run_dir, traj_gt, gt_path)
    result: dict = {
        "run_dir": str(run_dir),
        "gt": str(gt_path),
        "delta_m": delta_m,
        "alignment": {"fused": "none", "vo": "sim3 per segment"},
    }
    result["fused"] = _score_map_frame(run_dir / "fused.tum", traj_gt, delta_m)
    for key in ("fused_online", "fused_keyframes"):
        if (run_dir / f"{key}.tum").is_file():
            result[key] = _score_map_frame(run_dir / f"{key}.tum", traj_gt, delta_m)
    vo = evaluate_vo(run_dir, gt_path, delta_m)
    result["vo"] = {
        "ape_rmse_m": vo["overall"]["ape_rmse_m"],
        "rpe_percent": vo["overall"]["rpe_percent"],
        "tracked_fraction": vo["overall"]["tracked_fraction"],
        "n_segments": vo["overall"]["n_segments"],
        "segments": vo["segments"],
    }
    fused_ape = (result["fused"]["ape"] or {}).get("rmse_m")
    vo_ape = result["vo"]["ape_rmse_m"]
    result["ape_ratio_fused_to_vo"] = (
        fused_ape / vo_ape if fused_ape is not None and vo_ape else None
    )
    (run_dir / "eval.json").write_text(json.dumps(result, indent=1))
    return result


def _score_map_frame(path: Path, traj_gt: Trajectory, delta_m: float) -> dict:
    """APE and RPE without alignment of a map-frame TUM file; missing / empty -> a note."""
    from evo.core.geometry import GeometryException

    row = {
        "path": str(path),
        "n_poses": 0,
        "localized_fraction": 0.0,
        "ape": None,
        "rpe": None,
        "note": None,
    }
    if not path.is_file() or not path.read_text().strip():
        row["note"] = "no localized poses" if path.is_file() else "file not found"
        return row
    traj = read_tum(path)
    row["n_poses"] = len(traj)
    row["localized_fraction"] = len(traj) / max(len(traj_gt), 1)
    try:
        row["ape"] = ape(traj_gt, traj, alignment="none", max_diff_sec=MAX_DIFF_SEC).as_dict()
    except DataError as exc:
        row["note"] = str(exc)
        return row
    if traj.path_length_m() < delta_m:
        row["note"] = f"too short for RPE ({traj.path_length_m():.1f} m < {delta_m:g} m)"
        return row
    try:
        result = rpe(traj_gt, traj, delta_m=delta_m, alignment="none", max_diff_sec=MAX_DIFF_SEC)
        row["rpe"] = result.as_dict()
    except (DataError, GeometryException) as exc:
        row["note"] = f"RPE: {exc}"
    return row


def position_errors_m(
    traj_gt: Trajectory, traj_est: Trajectory, max_diff_sec: float = MAX_DIFF_SEC
) -> np.ndarray:
    """Position error ``[N]`` (m, no alignment) of each pose of ``traj_est`` against the
    ground-truth pose nearest in time; NaN where none is within ``max_diff_sec``."""
    return per_pose_errors(
        traj_gt,
        traj_est,
        lambda ok, i: np.linalg.norm(traj_est.positions_xyz[ok] - traj_gt.positions_xyz[i], axis=1),
        max_diff_sec,
    )


def sim3_aligned(traj_gt: Trajectory, traj_est: Trajectory) -> Trajectory | None:
    """``traj_est`` (its poses that match the ground truth in time) Sim(3)-aligned to
    ``traj_gt`` as ``evo_ape -as`` aligns it; None when it cannot be aligned."""
    from evo.core.geometry import GeometryException

    try:
        ref, est = associate(traj_gt, traj_est, MAX_DIFF_SEC)
        est.align(ref, correct_scale=True)
    except (DataError, GeometryException):
        return None
    return Trajectory(np.asarray(est.timestamps), np.asarray(est.poses_se3))


def _require_shared_times(run_dir: Path, traj_gt: Trajectory, gt_path: Path) -> None:
    """``DataError`` unless some pose of the run (``fused*.tum``, ``vo.tum``) matches the
    ground truth in time; a run without any pose is scored (and reported as such)."""
    paths = [run_dir / f"{name}.tum" for name in ("fused", "fused_online", "fused_keyframes", "vo")]
    estimates = {str(p): read_tum(p) for p in paths if p.is_file() and p.read_text().strip()}
    require_shared_times(traj_gt, estimates, str(gt_path))
