"""APE and RPE of an estimated trajectory against ground truth, computed with evo.

Conventions (as ``evo_ape`` / ``evo_rpe``):

* timestamps are associated with ``evo.core.sync.associate_trajectories`` (``max_diff_sec``,
  default ``i3dslam.timesync.MAX_DIFF_SEC``; the same matching as ``timesync.nearest_in_time``);
* ``align="none"`` scores a trajectory already in the map frame (fused localization),
  ``"se3"`` is ``evo_ape -a``, ``"sim3"`` is ``evo_ape -as`` (the convention for monocular
  VO, which has no metric scale);
* APE is on the translation part, in metres; RPE is the translation error over segments of
  ``delta_m`` metres travelled, reported in metres and in percent of ``delta_m``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Literal

import numpy as np

from ..errors import DataError
from ..geometry import Trajectory
from ..timesync import MAX_DIFF_SEC, nearest_in_time

Alignment = Literal["none", "se3", "sim3"]


@dataclass(frozen=True)
class ApeResult:
    rmse_m: float
    mean_m: float
    median_m: float
    max_m: float
    std_m: float
    n_poses: int
    alignment: str
    scale: float  # Sim(3) scale applied to the estimate (1 without sim3 alignment)

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class RpeResult:
    delta_m: float
    mean_m: float
    rmse_m: float
    mean_percent: float  # mean translation error per delta_m, in % of delta_m
    n_pairs: int
    alignment: str

    def as_dict(self) -> dict:
        return asdict(self)


def associate(traj_ref: Trajectory, traj_est: Trajectory, max_diff_sec: float = MAX_DIFF_SEC):
    """evo ``(ref, est)`` ``PoseTrajectory3D`` pair of the poses that match in time
    (``evo.core.sync.associate_trajectories``); fewer than 3 matches -> ``DataError``."""
    from evo.core import sync
    from evo.core.sync import SyncException

    try:
        ref, est = sync.associate_trajectories(
            traj_ref.to_evo(), traj_est.to_evo(), max_diff=max_diff_sec
        )
    except SyncException as exc:
        raise DataError(f"cannot associate estimate with ground truth: {exc}") from None
    if ref.num_poses < 3:
        raise DataError(f"only {ref.num_poses} poses match the ground truth in time")
    return ref, est


def per_pose_errors(
    traj_gt: Trajectory,
    traj_est: Trajectory,
    error: Callable[[np.ndarray, np.ndarray], np.ndarray],
    max_diff_sec: float = MAX_DIFF_SEC,
) -> np.ndarray:
    """``[N]`` errors of the poses of ``traj_est`` against the ground-truth pose nearest in
    time: ``error(est_mask, gt_index)`` for the poses that have one within ``max_diff_sec``
    (``est_mask`` ``[N]`` bool, ``gt_index`` ``[n]``), NaN for the others."""
    idx = nearest_in_time(traj_gt.t_sec, traj_est.t_sec, max_diff_sec)
    err = np.full(len(traj_est), np.nan)
    ok = idx >= 0
    err[ok] = error(ok, idx[ok])
    return err


def require_shared_times(
    traj_gt: Trajectory,
    estimates: dict[str, Trajectory],
    gt_name: str,
    max_diff_sec: float = MAX_DIFF_SEC,
) -> None:
    """``DataError`` naming the files when the ``estimates`` (file name -> trajectory) have
    poses but none of them has a ground-truth pose within ``max_diff_sec`` (a ground truth
    of another sequence, or times in other units). Estimates without poses pass."""
    with_poses = {name: traj for name, traj in estimates.items() if len(traj)}
    for traj in with_poses.values():
        if np.any(nearest_in_time(traj_gt.t_sec, traj.t_sec, max_diff_sec) >= 0):
            return
    if with_poses:
        name, traj = max(with_poses.items(), key=lambda item: len(item[1]))
        raise DataError(
            f"{gt_name}: no timestamp within {max_diff_sec:g} s of any of the {len(traj)} "
            f"poses of {name} (ground truth {_span(traj_gt)}, estimate {_span(traj)})"
        )


def _span(traj: Trajectory) -> str:
    return f"{traj.t_sec[0]:.3f}..{traj.t_sec[-1]:.3f} s" if len(traj) else "empty"


def _align(ref, est, alignment: Alignment) -> float:
    if alignment == "none":
        return 1.0
    _, _, scale = est.align(ref, correct_scale=alignment == "sim3")
    return float(scale)


def ape(
    traj_ref: Trajectory,
    traj_est: Trajectory,
    alignment: Alignment = "none",
    max_diff_sec: float = MAX_DIFF_SEC,
) -> ApeResult:
    """Absolute position error of ``traj_est`` against ``traj_ref`` (evo APE, translation)."""
    from evo.core import metrics

    ref, est = associate(traj_ref, traj_est, max_diff_sec)
    scale = _align(ref, est, alignment)
    metric = metrics.APE(metrics.PoseRelation.translation_part)
    metric.process_data((ref, est))
    s = metric.get_all_statistics()
    s = {k: float(v) for k, v in s.items()}
    return ApeResult(
        s["rmse"], s["mean"], s["median"], s["max"], s["std"], ref.num_poses, alignment, scale
    )


def rpe(
    traj_ref: Trajectory,
    traj_est: Trajectory,
    delta_m: float = 10.0,
    alignment: Alignment = "sim3",
    max_diff_sec: float = MAX_DIFF_SEC,
) -> RpeResult:
    """Relative position error over ``delta_m`` metres travelled (evo RPE, all pairs off)."""
    from evo.core import metrics
    from evo.core.filters import FilterException

    ref, est = associate(traj_ref, traj_est, max_diff_sec)
    _align(ref, est, alignment)
    metric = metrics.RPE(
        metrics.PoseRelation.translation_part,
        delta=delta_m,
        delta_unit=metrics.Unit.meters,
        all_pairs=False,
    )
    try:
        metric.process_data((ref, est))
    except (FilterException, metrics.MetricsException) as exc:
        raise DataError(f"RPE over {delta_m} m: {exc} (trajectory too short?)") from None
    s = metric.get_all_statistics()
    return RpeResult(
        delta_m, s["mean"], s["rmse"], 100.0 * s["mean"] / delta_m, len(metric.error), alignment
    )


def split_by_segment(traj: Trajectory, segment_ids: np.ndarray) -> dict[int, Trajectory]:
    """Per-segment sub-trajectories (``segment_ids`` ``[N]``, one per pose)."""
    segment_ids = np.asarray(segment_ids)
    if len(segment_ids) != len(traj):
        raise DataError(f"{len(segment_ids)} segment ids for {len(traj)} poses")
    return {
        int(s): Trajectory(traj.t_sec[segment_ids == s], traj.T_world_cam[segment_ids == s])
        for s in np.unique(segment_ids)
    }
