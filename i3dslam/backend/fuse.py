"""Standalone fusion: any odometry ``Trajectory`` + a ``PriorSet`` -> a metric map-frame path.

``fuse`` replays the odometry through the online ``FusionBackend`` exactly as the live
pipeline would (one ``update`` per pose, priors matched to odometry timestamps within
``match_tolerance_sec``; priors with a yaw are 4-DoF), then refines the whole graph once in
batch. With
``odometry_scale="unknown"`` (monocular) the scale is estimated per pose in the Sim(3) graph;
with ``"metric"`` it is pinned to 1 and the alignment is rigid.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Literal

import numpy as np

from ..geometry import Trajectory
from ..progress import NoProgress, Progress
from .config import BackendConfig
from .isam import FusionBackend
from .priors import PriorSet, match_priors
from .state import BackendStats

logger = logging.getLogger(__name__)


@dataclass
class FuseResult:
    """``trajectory``: localized poses only (map frame, metric); ``localized_mask`` ``[N]`` over
    the input odometry poses; ``scale_per_segment`` metres per odometry unit (median of the
    graph's estimates) and ``alignment_scale_per_segment`` (RANSAC initialization)."""

    trajectory: Trajectory
    localized_mask: np.ndarray
    n_priors: int
    n_priors_matched: int
    n_inliers: int
    stats: BackendStats
    scale_per_segment: dict[int, float]
    alignment_scale_per_segment: dict[int, float]

    def summary(self) -> dict:
        return {
            "n_poses": int(len(self.localized_mask)),
            "n_localized": int(self.localized_mask.sum()),
            "n_priors": self.n_priors,
            "n_priors_matched": self.n_priors_matched,
            "n_inliers": self.n_inliers,
            "n_priors_gated_out": self.stats.n_priors_gated_out,  # n_priors_held included
            "n_priors_held": self.stats.n_priors_held,
            "n_priors_ransac_out": self.stats.n_priors_ransac_out,
            "n_recoveries": self.stats.n_recoveries,
            "n_relocalizations": self.stats.n_relocalizations,
            "scale_per_segment": self.scale_per_segment,
        }


def fuse(
    odometry: Trajectory,
    priors: PriorSet,
    config: BackendConfig,
    odometry_scale: Literal["metric", "unknown"] = "unknown",
    progress: Progress | None = None,
    segment_ids: np.ndarray | None = None,
) -> FuseResult:
    """Fuse ``odometry`` (poses ``T_odom_cam``, increasing ``t_sec``; ``segment_ids`` ``[N]``
    marks tracking-loss breaks, each segment in its own frame) with map-frame ``priors``."""
    from . import get_backend

    if odometry_scale not in ("metric", "unknown"):
        raise ValueError(f"odometry_scale must be 'metric' or 'unknown', got {odometry_scale!r}")
    n = len(odometry)
    segment_ids = np.zeros(n, dtype=int) if segment_ids is None else np.asarray(segment_ids)
    if len(segment_ids) != n:
        raise ValueError(f"{len(segment_ids)} segment ids for {n} poses")
    backend: FusionBackend = get_backend(config, metric_scale=odometry_scale == "metric")
    matched = match_priors(odometry.t_sec, priors.t_sec, config.match_tolerance_sec)
    priors_of: dict[int, list[int]] = {}
    for j, i in enumerate(matched):
        if i >= 0:
            priors_of.setdefault(int(i), []).append(j)
    logger.info(
        "%d of %d priors matched to %d odometry poses", (matched >= 0).sum(), len(priors), n
    )
    advance = (progress or NoProgress()).task("fusing", n)
    for i in range(n):
        backend.add_keyframe(
            i, float(odometry.t_sec[i]), int(segment_ids[i]), T_vo_cam=odometry.T_world_cam[i]
        )
        for j in priors_of.get(i, []):
            backend.add_prior(
                i, priors.position_world_m[j], float(priors.sigma_m[j]), *priors.yaw_of(j)
            )
        backend.update()
        advance(1)
    backend.refine()
    trajectory, mask = backend.trajectory()
    return FuseResult(
        trajectory=trajectory,
        localized_mask=mask,
        n_priors=len(priors),
        n_priors_matched=int((matched >= 0).sum()),
        n_inliers=backend.stats.n_priors_accepted,
        stats=backend.stats,
        scale_per_segment=backend.scales(),
        alignment_scale_per_segment=backend.alignment_scales(),
    )
