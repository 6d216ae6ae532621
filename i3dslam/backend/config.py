"""Configuration of the factor-graph back end (``BackendConfig``), online and in ``fuse``.

Defaults live here, once; ``configs/backend/*.yaml`` presets list only what they change.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from ..config import StrictModel, reject_renamed_keys


class BackendConfig(StrictModel):
    """iSAM2 Sim(3) pose graph with robust, gated position priors."""

    robust_kernel: Literal["cauchy", "huber", "none"] = "cauchy"
    kernel_param: float = Field(2.0, gt=0, description="kernel width, in sigmas of the prior")
    gate_chi2: float = Field(
        16.27, gt=0, description="Mahalanobis^2 gate of a prior (3 dof; 16.27 = p 0.999)"
    )
    gate_inflation_m: float = Field(
        2.0, ge=0, description="extra std added to the gate (absorbs VO drift under-estimation)"
    )
    drift_growth_per_m: float = Field(
        0.5,  # measured on a 1.5 km largescale route: docs/experiments.md 2026-12-17
        ge=0,
        description="extra std (m) of a predicted position per metre travelled since its "
        "segment's last accepted prior: VO drift its covariances miss (widens gate and search)",
    )
    min_priors_for_alignment: int = Field(6, ge=3, description="priors before RANSAC alignment")
    min_inliers_for_alignment: int = Field(5, ge=3)
    ransac_inlier_threshold_m: float = Field(3.0, gt=0, description="plus 1 sigma of the prior")
    ransac_iterations: int = Field(200, ge=1)
    alignment_window: int = Field(100, ge=3, description="most recent priors used to align")
    min_spread_ratio: float = Field(
        0.03, ge=0, description="2nd/1st singular value of aligned VO positions (no straight line)"
    )
    smoother_lag_keyframes: int = Field(
        300, ge=0, description="keyframes kept in iSAM2; older ones are marginalized (0: all)"
    )
    factorization: Literal["QR", "CHOLESKY"] = "QR"
    relinearize_threshold: float = Field(0.05, gt=0)
    relinearize_skip: int = Field(10, ge=1)
    partial_relinearization_check: bool = True
    odom_sigma_rot_rad: float = Field(0.01, gt=0, description="default VO rotation sigma")
    odom_sigma_trans_rel: float = Field(
        0.05, gt=0, description="default VO translation sigma, fraction of the step length"
    )
    odom_sigma_trans_floor: float = Field(
        0.01, gt=0, description="minimum VO translation sigma (odometry units)"
    )
    scale_drift_sigma: float = Field(
        0.01, gt=0, description="log-scale random walk per keyframe (monocular VO)"
    )
    metric_scale_sigma: float = Field(1e-4, gt=0, description="log-scale sigma, metric odometry")
    anchor_sigma_rot_rad: float = Field(0.5, gt=0, description="weak gauge prior of a segment")
    anchor_sigma_trans_m: float = Field(10.0, gt=0)
    anchor_sigma_log_scale: float = Field(0.5, gt=0)
    up_axis_cam: tuple[float, float, float] | None = Field(
        (0.0, -1.0, 0.0),
        description="the odometry body's up axis when carried level (COLMAP camera: -y); "
        "null: no gravity assumption (full Sim(3) alignment, needs a non-straight path)",
    )
    tilt_sigma_deg: float | None = Field(
        10.0, gt=0, description="weak prior keeping up_axis_cam near map +z (null: none)"
    )
    max_alignment_rel_std: float = Field(
        0.1,
        gt=0,
        description="align a segment once its scale is pinned this well: prior "
        "sigma / (RMS spread of the inlier priors x sqrt(distinct places))",
    )
    yaw_gate_chi2: float = Field(
        6.63, gt=0, description="squared normalized yaw residual gate (1 dof; 6.63 = p 0.99)"
    )
    yaw_gate_inflation_deg: float = Field(
        5.0, ge=0, description="extra std added to the yaw gate (VO heading drift)"
    )
    height_scale_sigma: float = Field(
        0.1, gt=0, description="log-scale sigma of the scale from the camera height"
    )
    single_shot_alignment: bool = Field(
        True,
        description="align a segment from one prior with a yaw once its scale is known "
        "(camera height, or metric odometry); needs up_axis_cam",
    )
    single_shot_min_priors: int = Field(
        2, ge=1, description="... once this many priors agree with it (it included)"
    )
    scale_gate_k_sigma: float = Field(
        3.0,
        gt=0,
        description="an alignment to priors whose scale is this many log-sigmas off the "
        "segment's measured scale (camera height, map ranges) is refused",
    )
    single_shot_min_fraction: float = Field(
        0.5,
        ge=0,
        le=1,
        description="... and at least this share of the segment's buffered priors (where "
        "most disagree, the retrievals are unreliable: wait for a spread-out alignment)",
    )
    relocalize: bool = Field(
        True,
        description="re-align a whole VO segment when the priors its estimate rejects agree "
        "on another alignment with a larger consensus",
    )
    relocalize_min_offset_m: float = Field(
        10.0, gt=0, description="... that moves their keyframes at least this far"
    )
    relocalize_min_priors: int = Field(
        4,
        ge=3,
        description="... once at least this many priors it rejects (and as many of them, "
        "min_inliers_for_alignment at most, back the challenger)",
    )
    relocalize_support_ratio: float = Field(
        1.25,
        gt=0,
        description="... and is backed by this many times the segment's priors that agree "
        "with its current estimate",
    )
    relocalize_max_priors: int = Field(
        300, ge=10, description="the segment's priors weighed, evenly subsampled (bounds cost)"
    )
    relocalize_drift_window: int = Field(
        10,
        ge=1,
        description="a challenger's consensus follows the VO's drift: the mean residual of "
        "this many neighbouring priors",
    )
    match_tolerance_sec: float = Field(0.05, ge=0, description="prior-to-odometry time match")

    @model_validator(mode="before")
    @classmethod
    def _renamed(cls, data: object) -> object:
        return reject_renamed_keys(
            data, {"retrieval_sigma": "retrieval.prior_sigma (of the localize config)"}
        )
