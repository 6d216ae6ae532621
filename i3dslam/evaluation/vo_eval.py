"""Score a VO run folder against ground truth: ``evaluate_vo(run_dir, gt_path)``.

Monocular VO has no metric scale and restarts in a new frame after each tracking loss, so
each VO segment is Sim(3)-aligned on its own (``evo_ape -as``); ``overall`` weights the
segments by their ground-truth length. Writes ``run_dir/vo_metrics.json``.
"""

from __future__ import annotations

import json
from pathlib import Path

from ..errors import DataError
from ..geometry import Trajectory, read_tum
from ..vo.results import read_vo_trajectory
from .trajectory_metrics import ape, require_shared_times, rpe, split_by_segment


def evaluate_vo(run_dir: Path, gt_path: Path, delta_m: float = 10.0) -> dict:
    """APE (Sim(3)-aligned, per segment: monocular scale is per segment) and RPE per
    ``delta_m`` metres of a run folder against the ground truth ``gt_path`` (TUM).

    ``overall`` averages the segments weighted by their ground-truth length; a segment too
    short for RPE (or for an alignment) says so in ``rpe_note`` / ``ape_note``. The result
    is also written to ``run_dir/vo_metrics.json``; a ground truth that shares no timestamp
    with the run raises ``DataError`` before anything is written.
    """
    run_dir, gt_path = Path(run_dir), Path(gt_path)
    if not run_dir.is_dir():
        raise DataError(f"{run_dir}: run folder not found")
    traj_gt = read_tum(gt_path)
    spans = _segment_spans(run_dir)
    per_segment = []
    if spans:
        traj_est, segment_ids = read_vo_trajectory(run_dir)
        require_shared_times(traj_gt, {str(run_dir / "vo.tum"): traj_est}, str(gt_path))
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
    except json.JSONDecodeError as exc:
        raise DataError(f"{path}: malformed VO results (not JSON: {exc})") from None
    except (KeyError, TypeError):
        raise DataError(f"{path}: malformed VO results (no 'segments' list)") from None


def _evaluate_segment(segment_id: int, traj: Trajectory, traj_gt: Trajectory, delta_m: float):
    from evo.core.geometry import GeometryException

    inside = (traj_gt.t_sec >= traj.t_sec[0] - 1e-6) & (traj_gt.t_sec <= traj.t_sec[-1] + 1e-6)
    length_m = Trajectory(traj_gt.t_sec[inside], traj_gt.T_world_cam[inside]).path_length_m()
    row = {
        "segment_id": segment_id,
        "n_poses": len(traj),
        "length_m": length_m,
        "ape_rmse_m": None,
        "ape_scale": None,
        "rpe_percent": None,
        "rpe_mean_m": None,
        "rpe_pairs": 0,
        "ape_note": None,
        "rpe_note": None,
    }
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
