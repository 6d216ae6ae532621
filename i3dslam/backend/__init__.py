"""Factor-graph back end: fuses monocular VO keyframes with map-frame position priors.

See ``isam`` for the Sim(3) graph design. Entry points: ``get_backend(config)`` for the online
``FusionBackend`` and ``fuse(odometry, priors, config)`` for standalone fusion.
"""

from __future__ import annotations

from .alignment import Sim3Alignment, ransac_umeyama, umeyama
from .config import BackendConfig, RetrievalSigmaConfig
from .fuse import FuseResult, fuse
from .isam import FusionBackend
from .priors import PriorSet, match_priors, read_priors, sigma_from_retrieval, write_priors
from .state import BackendError, BackendStats, PositionPrediction


def get_backend(config: BackendConfig, metric_scale: bool = False) -> FusionBackend:
    """A ``FusionBackend`` built from ``config`` (``metric_scale``: odometry is metric)."""
    return FusionBackend(
        robust_kernel=config.robust_kernel,
        kernel_param=config.kernel_param,
        gate_chi2=config.gate_chi2,
        gate_inflation_m=config.gate_inflation_m,
        metric_scale=metric_scale,
        min_priors_for_alignment=config.min_priors_for_alignment,
        min_inliers_for_alignment=config.min_inliers_for_alignment,
        ransac_inlier_threshold_m=config.ransac_inlier_threshold_m,
        ransac_iterations=config.ransac_iterations,
        min_spread_ratio=config.min_spread_ratio,
        alignment_window=config.alignment_window,
        factorization=config.factorization,
        relinearize_threshold=config.relinearize_threshold,
        relinearize_skip=config.relinearize_skip,
        partial_relinearization_check=config.partial_relinearization_check,
        odom_sigma_rot_rad=config.odom_sigma_rot_rad,
        odom_sigma_trans_rel=config.odom_sigma_trans_rel,
        odom_sigma_trans_floor=config.odom_sigma_trans_floor,
        scale_drift_sigma=config.scale_drift_sigma,
        metric_scale_sigma=config.metric_scale_sigma,
        anchor_sigmas=(
            config.anchor_sigma_rot_rad,
            config.anchor_sigma_trans_m,
            config.anchor_sigma_log_scale,
        ),
        smoother_lag_keyframes=config.smoother_lag_keyframes,
        up_axis_cam=config.up_axis_cam,
        tilt_sigma_deg=config.tilt_sigma_deg,
        max_alignment_rel_std=config.max_alignment_rel_std,
        relocalize=config.relocalize,
        relocalize_min_offset_m=config.relocalize_min_offset_m,
        relocalize_support_ratio=config.relocalize_support_ratio,
    )


__all__ = [
    "BackendConfig",
    "BackendError",
    "BackendStats",
    "FuseResult",
    "FusionBackend",
    "PositionPrediction",
    "PriorSet",
    "RetrievalSigmaConfig",
    "Sim3Alignment",
    "fuse",
    "get_backend",
    "match_priors",
    "ransac_umeyama",
    "read_priors",
    "sigma_from_retrieval",
    "umeyama",
    "write_priors",
]
