"""Typed settings of the monocular visual odometry (one model per concern, one tree).

Angular thresholds are in degrees of bearing error, counts in keypoints. The defaults suit
``reference_width`` (1024 x 512 frames at ``image_scale`` 0.5: 0.7 degrees per pixel);
``adapt_to_width`` rescales the pixel-bound ones for another image width, so the same
config works from 256 x 128 to 2048 x 1024.
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import Field, model_validator

from ..config import StrictModel


class FeatureConfig(StrictModel):
    """ORB on the (optionally downscaled) equirect image, with the unusable parts masked."""

    n_features: int = Field(1500, ge=50, description="ORB keypoints per frame")
    image_scale: float = Field(0.5, gt=0, le=1, description="resize factor before ORB")
    scale_factor: float = Field(1.2, gt=1, description="ORB pyramid scale step")
    n_levels: int = Field(4, ge=1, le=12, description="ORB pyramid levels")
    fast_threshold: int = Field(12, ge=1, description="FAST corner threshold")
    grid_cols: int = Field(16, ge=1, description="keypoints are spread over this grid")
    grid_rows: int = Field(6, ge=1)
    pole_mask_lat_deg: float = Field(65.0, gt=0, le=90, description="keep |lat| <= this")
    bottom_mask_lat_deg: float = Field(
        -45.0, ge=-90, le=90, description="keep lat >= this (hides the carrier's body)"
    )
    median_blur_px: Literal[0, 3, 5] = Field(
        0, description="median filter before detection (0: none); removes specks (snowflakes)"
    )
    speck_min_contrast: int = Field(
        30,
        ge=0,
        le=255,
        description="drop keypoints on isolated bright spots (snowflakes): the keypoint's grey "
        "level exceeds every pixel 3-4 px around it by more than this (0: keep all)",
    )
    fallback_fast_threshold: int | None = Field(
        5,
        ge=1,
        description="a frame with fewer corners than sparse_fraction x n_features (fog, dusk) is "
        "detected again at this FAST threshold, as ORB-SLAM's minimum threshold (None: never)",
    )
    sparse_fraction: float = Field(0.5, gt=0, le=1, description="see fallback_fast_threshold")


class MatchConfig(StrictModel):
    max_hamming: int = Field(64, ge=1, le=256, description="largest accepted descriptor distance")
    ratio: float = Field(0.85, gt=0, le=1, description="best / second-best distance ratio")
    search_radius_deg: float = Field(3.0, gt=0, description="guided search around predictions")
    wide_search_radius_deg: float = Field(8.0, gt=0, description="retry radius after a miss")
    max_candidates: int = Field(8, ge=2, description="keypoints examined per prediction")


class InitConfig(StrictModel):
    """Two-view initialization from an essential matrix."""

    search_radius_deg: float = Field(12.0, gt=0, description="matching window to the reference")
    min_flow_deg: float = Field(1.0, gt=0, description="median bearing change before trying")
    min_parallax_deg: float = Field(2.0, gt=0, description="median parallax of the inliers")
    min_point_parallax_deg: float = Field(1.0, gt=0, description="parallax of each new point")
    ransac_max_error_deg: float = Field(0.8, gt=0, description="essential-matrix inlier angle")
    min_inliers: int = Field(120, ge=8)
    min_points: int = Field(80, ge=8, description="triangulated points with enough parallax")
    max_frames: int = Field(30, ge=2, description="replace a reference older than this")


class TrackConfig(StrictModel):
    max_error_deg: float = Field(1.2, gt=0, description="angular inlier threshold for poses")
    huber_deg: float = Field(0.6, gt=0, description="robust-loss knee of pose/BA residuals")
    pose_iterations: int = Field(8, ge=1)
    pnp_ransac_max_error_deg: float = Field(1.2, gt=0, description="fallback PnP threshold")
    min_inliers: int = Field(40, ge=6, description="fewer tracked points = tracking lost")
    min_features: int = Field(100, ge=8, description="fewer keypoints = frame unusable")
    min_inlier_ratio: float = Field(0.3, ge=0, le=1, description="pose inliers / matches")
    max_rotation_jump_deg: float = Field(
        20.0, gt=0, description="largest rotation away from the motion-model prediction"
    )
    max_translation_jump: float = Field(
        5.0, gt=0, description="largest translation away from the prediction, in typical steps"
    )
    # Points seen by only the two keyframes that triangulated them have depths biased
    # towards the camera (measured against ground truth: median 0.92 of the true depth, 0.70
    # at 1-2 degrees of parallax); poses that lean on them shrink the scale.
    young_point_weight: float = Field(
        0.0, ge=0, le=1, description="pose weight of points seen by < mature_observations KFs"
    )
    mature_observations: int = Field(3, ge=2, description="keyframes seeing a mature point")


class QualityConfig(StrictModel):
    """Frames too blank (black, white, fog) or too blurred to track are rejected up front."""

    min_contrast: float = Field(3.0, ge=0, description="std of grey levels (0..255) at least")
    min_sharpness: float = Field(
        1.2, ge=0, description="mean |Laplacian| of the working image (grey levels) at least"
    )


class KeyframeConfig(StrictModel):
    track_ratio: float = Field(0.5, gt=0, le=1, description="new KF below this x KF's tracks")
    min_interval: int = Field(3, ge=1, description="frames between keyframes, at least")
    max_interval: int = Field(10, ge=1, description="frames between keyframes, at most")
    # Low on purpose: a high bar keeps only points whose noise made them look close, which
    # biases depths low and shrinks the scale keyframe after keyframe (measured: 23 % per
    # 50 m at 1.0 degree; window BA settles the weak points instead).
    min_parallax_deg: float = Field(0.3, gt=0, description="triangulation needs this parallax")
    triangulate_with: int = Field(2, ge=1, description="previous keyframes matched for new points")


class RefineConfig(StrictModel):
    """Local bundle adjustment over a sliding window of keyframes."""

    # 20 keyframes (~20 m) measured: RPE 3.3 % on sunny_noon vs 6.8 % with 10.
    window: int = Field(20, ge=3, description="keyframes in the local BA (incl. fixed ones)")
    n_fixed: int = Field(2, ge=1, description="oldest window keyframes held fixed (gauge)")
    covisible: int = Field(
        20, ge=0, description="older keyframes whose observations of window points join, fixed"
    )
    iterations: int = Field(4, ge=1)
    # 3: two-view points (depths biased low) stay out until a third keyframe sees them;
    # with 2 they pull the new keyframe towards its own short tracked step. Measured with
    # young_point_weight 0: RPE overcast 3.04 -> 1.36 %, sunny_morning 3.90 -> 1.20 %.
    min_point_observations: int = Field(
        3, ge=2, description="keyframes observing a point for it to join the BA (first BA: 2)"
    )

    # A camera carried upright at a constant height over locally flat ground: the BA holds
    # its height above the ground points it sees (below ground_min_depression_deg) at the
    # value measured over the segment's first ground_start_keyframes keyframes. Points
    # more than ground_gate_above_sigma sigma above that ground (on low objects) are left
    # out, there and in every BA after.
    ground_height_sigma: float | None = Field(
        0.1, gt=0, description="per ground point, relative to the height (null: no constraint)"
    )
    # 15: shallower 'ground' points are far (poorly conditioned depths) and mix in wall feet,
    # kerbs and hedges; with 8 the carrying height came out 8-12 % low, with 15 3-6 %
    # (docs/experiments.md, 2026-12-16 second fix).
    ground_min_depression_deg: float = Field(
        15.0, gt=0, lt=90, description="points this far below the horizon count as ground"
    )
    ground_start_keyframes: int = Field(
        10, ge=3, description="keyframes whose ground points fix the segment's height"
    )
    ground_min_points: int = Field(
        30, ge=5, description="ground observations the first height measurement needs"
    )
    ground_gate_above_sigma: float = Field(
        1.0, gt=0, description="'ground' points this many sigma above the ground are ignored"
    )
    # Stairs, ramps and hills: a keyframe whose own path climbs or descends (rise over run
    # of the VO's keyframe centres within ground_slope_span keyframes of it) stands on no
    # level ground, so its ground observations are left out of the height term; on level
    # ground again the term comes back with the segment's height.
    ground_max_slope: float | None = Field(
        0.1,
        gt=0,
        description="rise over run above which a keyframe's ground points are ignored "
        "(null: never)",
    )
    ground_slope_span: int = Field(
        2, ge=1, description="keyframes on each side over which a keyframe's slope is measured"
    )

    @model_validator(mode="after")
    def _fixed_fits(self) -> RefineConfig:
        if self.n_fixed >= self.window:
            raise ValueError(f"n_fixed ({self.n_fixed}) must be below window ({self.window})")
        return self


class VOConfig(StrictModel):
    """Everything ``VisualOdometry`` needs besides the image size."""

    reference_width: int | None = Field(
        1024, ge=16, description="image width the thresholds are tuned for (null: use as given)"
    )
    features: FeatureConfig = FeatureConfig()
    quality: QualityConfig = QualityConfig()
    matching: MatchConfig = MatchConfig()
    init: InitConfig = InitConfig()
    tracking: TrackConfig = TrackConfig()
    keyframes: KeyframeConfig = KeyframeConfig()
    refine: RefineConfig = RefineConfig()


_REFERENCE_WORK_WIDTH_MIN = 128  # never detect ORB on a working image narrower than this


def adapt_to_width(config: VOConfig, width: int) -> VOConfig:
    """``config`` resolved for ``width``-pixel-wide frames (idempotent).

    The working image (the one ORB sees) keeps the reference working width where the frames
    allow it: larger frames are downscaled more, smaller ones less (never upscaled). Where
    the working image is still narrower, angular thresholds grow with the pixel size and
    keypoint counts shrink with the image size (square root of the area ratio: small images
    lose features less than in proportion). The result has ``reference_width = width``.
    """
    if config.reference_width is None or config.reference_width == width:
        return config
    ref_work_w = config.reference_width * config.features.image_scale
    image_scale = min(1.0, max(ref_work_w, _REFERENCE_WORK_WIDTH_MIN) / width)
    work_w = width * image_scale
    px = max(1.0, ref_work_w / work_w)  # angular size of a working pixel vs the reference
    count = 1.0 / px

    def n(value: int, floor: int) -> int:
        return max(floor, math.ceil(value * count))

    f, m, i, t, k = config.features, config.matching, config.init, config.tracking, config.keyframes
    return config.model_copy(
        update={
            "reference_width": width,
            "features": f.model_copy(
                update={"image_scale": image_scale, "n_features": n(f.n_features, 50)}
            ),
            "matching": m.model_copy(
                update={
                    "search_radius_deg": m.search_radius_deg * px,
                    "wide_search_radius_deg": m.wide_search_radius_deg * px,
                }
            ),
            "init": i.model_copy(
                update={
                    "ransac_max_error_deg": i.ransac_max_error_deg * px,
                    "min_flow_deg": i.min_flow_deg * px,
                    "min_inliers": n(i.min_inliers, 8),
                    "min_points": n(i.min_points, 8),
                }
            ),
            "tracking": t.model_copy(
                update={
                    "max_error_deg": t.max_error_deg * px,
                    "huber_deg": t.huber_deg * px,
                    "pnp_ransac_max_error_deg": t.pnp_ransac_max_error_deg * px,
                    "min_inliers": n(t.min_inliers, 6),
                    "min_features": n(t.min_features, 8),
                }
            ),
            "keyframes": k.model_copy(update={"min_parallax_deg": k.min_parallax_deg * px}),
        }
    )
