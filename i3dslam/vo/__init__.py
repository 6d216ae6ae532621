"""Monocular visual odometry on equirectangular frames (the "ORB-SLAM drift" baseline).

``get_visual_odometry(config, width, height).track(image_rgb, t_sec) -> FrameResult``; the
keyframes (poses ``T_vo_cam``, relative motions with covariances, segment ids) are written
by ``write_vo_results``. Offline: ``run_vo(sequence, config, out_dir)`` writes a run folder;
``i3dslam.evaluation.evaluate_vo(run_dir, gt_path)`` scores it.
"""

from .config import VOConfig
from .results import (
    FrameResult,
    Keyframe,
    TrackingStatus,
    keyframe_trajectory,
    read_vo_keyframes,
    write_vo_results,
)
from .run import run_vo
from .visual_odometry import VisualOdometry, get_visual_odometry

__all__ = [
    "FrameResult",
    "Keyframe",
    "TrackingStatus",
    "VOConfig",
    "VisualOdometry",
    "get_visual_odometry",
    "keyframe_trajectory",
    "read_vo_keyframes",
    "run_vo",
    "write_vo_results",
]
