"""How soon a localization run is localized, and how well it knows its heading.

* **Time to fix** per VO segment: from when the segment could have started -- the first frame
  with light (not skipped by the frame check) after the previous segment's last tracked frame,
  or after the start for the first segment -- to its first localized frame. The first
  segment's is the *time to first fix*, the others' the *times to re-fix* after a loss.
* **Wrong fixes** (with ground truth): a segment's first online pose more than ``WRONG_FIX_M``
  off is a wrong fix; how long and how many keyframes until the segment's online poses are
  within it again is how soon it was corrected (the relocalization's work).
* **Heading error**: the yaw difference (``geometry.yaw_of_R_world_cam``, wrapped) of each
  estimated pose to the ground-truth pose nearest in time.
"""

from __future__ import annotations

import numpy as np

from ..geometry import Trajectory, wrap_angle_rad, yaw_of_R_world_cam
from ..timesync import MAX_DIFF_SEC
from .trajectory_metrics import per_pose_errors


def fix_times(
    t_sec: np.ndarray,
    segment_id: np.ndarray,
    tracking: np.ndarray,
    skipped: np.ndarray,
    localized: np.ndarray,
) -> list[dict]:
    """Per VO segment (in order) ``segment_id``, ``t_start_sec``, ``t_fix_sec`` and
    ``time_to_fix_sec`` (None when never localized) from per-frame ``[N]`` arrays: time,
    VO segment id, whether the frame was tracked, skipped (no light) and localized."""
    t_sec = np.asarray(t_sec, dtype=np.float64)
    tracking, skipped, localized = (
        np.asarray(a, dtype=bool) for a in (tracking, skipped, localized)
    )
    segment_id = np.asarray(segment_id)
    rows, after = [], 0  # frames from index `after` on may start the next segment
    for seg in dict.fromkeys(segment_id[tracking].tolist()):
        frames = np.flatnonzero(tracking & (segment_id == seg))
        lit = np.flatnonzero(~skipped[after : frames[0] + 1])
        start = after + (int(lit[0]) if len(lit) else frames[0] - after)
        fixed = frames[localized[frames]]
        t_fix = float(t_sec[fixed[0]]) if len(fixed) else None
        rows.append(
            {
                "segment_id": int(seg),
                "t_start_sec": float(t_sec[start]),
                "t_fix_sec": t_fix,
                "time_to_fix_sec": None if t_fix is None else t_fix - float(t_sec[start]),
            }
        )
        after = int(frames[-1]) + 1
    return rows


def fix_summary(rows: list[dict], t_first_sec: float) -> dict:
    """``time_to_first_fix_sec`` (from ``t_first_sec``, the run's first frame, to its first
    localized frame; None if none), ``time_to_refix_sec`` of every later segment, and the
    ``segments`` themselves."""
    fixes = [r["t_fix_sec"] for r in rows if r["t_fix_sec"] is not None]
    return {
        "time_to_first_fix_sec": fixes[0] - t_first_sec if fixes else None,
        "time_to_refix_sec": [r["time_to_fix_sec"] for r in rows[1:]],
        "segments": rows,
    }


WRONG_FIX_M = 10.0  # a first fix farther off than this is a wrong one (#14's measure)


def fix_errors(
    rows: list[dict],
    t_sec: np.ndarray,
    error_m: np.ndarray,
    is_keyframe: np.ndarray,
    wrong_m: float = WRONG_FIX_M,
) -> dict:
    """Adds to each ``fix_times`` row ``fix_error_m`` (the online position error at its fix;
    None without one) and, for a wrong fix (above ``wrong_m``), ``corrected_after_sec`` and
    ``corrected_after_keyframes``: from the fix to the segment's first later online pose
    within ``wrong_m`` (None: never). Per-frame ``[N]`` arrays: time, online error (m, NaN
    where not localized or without ground truth), whether the frame became a keyframe.
    Returns ``n_wrong_fixes`` and ``n_corrected``."""
    t_sec = np.asarray(t_sec, dtype=np.float64)
    error_m = np.asarray(error_m, dtype=np.float64)
    is_keyframe = np.asarray(is_keyframe, dtype=bool)
    n_wrong = n_corrected = 0
    for i, row in enumerate(rows):
        row.update(fix_error_m=None, corrected_after_sec=None, corrected_after_keyframes=None)
        if row["t_fix_sec"] is None:
            continue
        t_end = rows[i + 1]["t_start_sec"] if i + 1 < len(rows) else np.inf
        window = np.flatnonzero((t_sec >= row["t_fix_sec"]) & (t_sec < t_end))
        if not len(window) or not np.isfinite(error_m[window[0]]):
            continue
        row["fix_error_m"] = float(error_m[window[0]])
        if row["fix_error_m"] <= wrong_m:
            continue
        n_wrong += 1
        within = window[error_m[window] <= wrong_m]  # NaN compares False
        if len(within):
            n_corrected += 1
            row["corrected_after_sec"] = float(t_sec[within[0]] - row["t_fix_sec"])
            row["corrected_after_keyframes"] = int(is_keyframe[window[1] : within[0] + 1].sum())
    return {"n_wrong_fixes": n_wrong, "n_corrected": n_corrected}


def heading_errors_deg(
    traj_gt: Trajectory, traj_est: Trajectory, max_diff_sec: float = MAX_DIFF_SEC
) -> np.ndarray:
    """Absolute heading error ``[N]`` (deg) of each pose of ``traj_est`` against the
    ground-truth pose nearest in time; NaN where none is within ``max_diff_sec``."""

    def error(ok: np.ndarray, i: np.ndarray) -> np.ndarray:
        d = yaw_of_R_world_cam(traj_est.T_world_cam[ok, :3, :3]) - yaw_of_R_world_cam(
            traj_gt.T_world_cam[i, :3, :3]
        )
        return np.abs(np.degrees(wrap_angle_rad(d)))

    return per_pose_errors(traj_gt, traj_est, error, max_diff_sec)


def heading_summary(errors_deg: np.ndarray) -> dict:
    """``median_deg``, ``p95_deg`` and ``n`` of heading errors (NaNs dropped; None if none)."""
    e = np.asarray(errors_deg, dtype=np.float64)
    e = e[np.isfinite(e)]
    if not len(e):
        return {"median_deg": None, "p95_deg": None, "n": 0}
    return {"median_deg": float(np.median(e)), "p95_deg": float(np.percentile(e, 95)), "n": len(e)}
