"""APE and RPE of an estimated trajectory against ground truth, computed with evo.

Conventions (as ``evo_ape`` / ``evo_rpe``):

* timestamps are associated with ``evo.core.sync.associate_trajectories`` (``max_diff_sec``);
* ``align="none"`` scores a trajectory already in the map frame (fused localization),
  ``"se3"`` is ``evo_ape -a``, ``"sim3"`` is ``evo_ape -as`` (the convention for monocular
  VO, which has no metric scale);
* APE is on the translation part, in metres; RPE is the translation error over segments of
  ``delta_m`` metres travelled, reported in metres and in percent of ``delta_m``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Literal

import numpy as np

from ..errors import DataError
from ..geometry import Trajectory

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


def _associate(traj_ref: Trajectory, traj_est: Trajectory, max_diff_sec: float):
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


def _align(ref, est, alignment: Alignment) -> float:
    if alignment == "none":
        return 1.0
    _, _, scale = est.align(ref, correct_scale=alignment == "sim3")
    return float(scale)


def ape(
    traj_ref: Trajectory,
    traj_est: Trajectory,
    alignment: Alignment = "none",
    max_diff_sec: float = 0.01,
) -> ApeResult:
    """Absolute position error of ``traj_est`` against ``traj_ref`` (evo APE, translation)."""
    from evo.core import metrics

    ref, est = _associate(traj_ref, traj_est, max_diff_sec)
    scale = _align(ref, est, alignment)
    metric = metrics.APE(metrics.PoseRelation.translation_part)
    metric.process_data((ref, est))
    s = metric.get_all_statistics()
    s = {k: float(v) for k, v in s.items()}
    return ApeResult(s["rmse"], s["mean"], s["median"], s["max"], s["std"], ref.num_poses,
                     alignment, scale)  # fmt: skip


def rpe(
    traj_ref: Trajectory,
    traj_est: Trajectory,
    delta_m: float = 10.0,
    alignment: Alignment = "sim3",
    max_diff_sec: float = 0.01,
) -> RpeResult:
    """Relative position error over ``delta_m`` metres travelled (evo RPE, all pairs off)."""
    from evo.core import metrics
    from evo.core.filters import FilterException

    ref, est = _associate(traj_ref, traj_est, max_diff_sec)
    _align(ref, est, alignment)
    metric = metrics.RPE(metrics.PoseRelation.translation_part, delta=delta_m,
                         delta_unit=metrics.Unit.meters, all_pairs=False)  # fmt: skip
    try:
        metric.process_data((ref, est))
    except (FilterException, metrics.MetricsException) as exc:
        raise DataError(f"RPE over {delta_m} m: {exc} (trajectory too short?)") from None
    s = metric.get_all_statistics()
    return RpeResult(delta_m, s["mean"], s["rmse"], 100.0 * s["mean"] / delta_m,
                     len(metric.error), alignment)  # fmt: skip


def split_by_segment(traj: Trajectory, segment_ids: np.ndarray) -> dict[int, Trajectory]:
    """Per-segment sub-trajectories (``segment_ids`` ``[N]``, one per pose)."""
    segment_ids = np.asarray(segment_ids)
    if len(segment_ids) != len(traj):
        raise DataError(f"{len(segment_ids)} segment ids for {len(traj)} poses")
    return {int(s): Trajectory(traj.t_sec[segment_ids == s], traj.T_world_cam[segment_ids == s])
            for s in np.unique(segment_ids)}  # fmt: skip
