"""Two-view geometry on the sphere: relative pose from an essential matrix, triangulation.

All inputs are unit bearings in camera frames; pycolmap sees them as pixels of its
``EQUIRECTANGULAR`` camera, which shares the conventions of ``i3dslam.geometry``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import pycolmap

from ..geometry import bearing_to_pixel, make_pose
from .features import match_guided

log = logging.getLogger(__name__)

# Working size of the pycolmap camera; thresholds are converted with it (px per radian).
_CAM_W, _CAM_H = 2048, 1024
_PX_PER_RAD = _CAM_W / (2.0 * np.pi)


def equirect_camera(width: int = _CAM_W, height: int = _CAM_H) -> pycolmap.Camera:
    """pycolmap's equirect camera; its params must be given (``params=[]`` segfaults)."""
    return pycolmap.Camera(
        model="EQUIRECTANGULAR", width=width, height=height, params=[width, height]
    )


def _ransac(max_error_rad: float, min_inlier_ratio: float = 0.05) -> pycolmap.RANSACOptions:
    return pycolmap.RANSACOptions(
        max_error=max_error_rad * _PX_PER_RAD,
        min_inlier_ratio=min_inlier_ratio,
        min_num_trials=50,
        max_num_trials=2000,
        random_seed=0,
    )


@dataclass
class RelativePose:
    """``T_c2_c1`` ``[4, 4]`` with unit-norm translation and the inlier mask ``[N]``."""

    T_c2_c1: np.ndarray
    inlier: np.ndarray


# Fewest RANSAC inliers a pose is returned from. With 6-9 inliers among wide-baseline
# indoor panoramas the essential matrix was random (yaw errors up to 178 deg).
MIN_RELATIVE_INLIERS = 30
MIN_ABSOLUTE_INLIERS = 15


def _enough(inlier: np.ndarray, min_inliers: int, what: str) -> bool:
    if inlier.sum() >= min_inliers:
        return True
    log.debug("%s rejected: %d inliers < %d", what, inlier.sum(), min_inliers)
    return False


def relative_pose(
    bearings1: np.ndarray,
    bearings2: np.ndarray,
    max_error_rad: float,
    min_inliers: int = MIN_RELATIVE_INLIERS,
) -> RelativePose | None:
    """Essential-matrix RANSAC on matched unit bearings ``[N, 3]`` of two cameras; None
    unless at least ``min_inliers`` (>= 8) matches agree with the pose."""
    if len(bearings1) < max(8, min_inliers):
        return None
    cam = equirect_camera()
    p1 = bearing_to_pixel(bearings1, _CAM_W, _CAM_H)
    p2 = bearing_to_pixel(bearings2, _CAM_W, _CAM_H)
    est = pycolmap.estimate_relative_pose(cam, p1, cam, p2, _ransac(max_error_rad))
    if est is None:
        return None
    rigid = est["cam2_from_cam1"]
    t = np.asarray(rigid.translation, dtype=np.float64)
    T = make_pose(np.asarray(rigid.rotation.matrix()), t / max(np.linalg.norm(t), 1e-12))
    inlier = np.asarray(est["inlier_mask"], bool).reshape(-1)
    return RelativePose(T, inlier) if _enough(inlier, min_inliers, "relative pose") else None


def absolute_pose(
    bearings: np.ndarray,
    points_vo: np.ndarray,
    max_error_rad: float,
    min_inliers: int = MIN_ABSOLUTE_INLIERS,
) -> tuple[np.ndarray, np.ndarray] | None:
    """PnP RANSAC + refinement: unit bearings ``[N, 3]`` of points ``[N, 3]`` ->
    ``(T_cam_vo [4, 4], inlier [N])``, or None unless ``min_inliers`` (>= 6) agree."""
    if len(bearings) < max(6, min_inliers):
        return None
    options = pycolmap.AbsolutePoseEstimationOptions(ransac=_ransac(max_error_rad, 0.1))
    pixels = bearing_to_pixel(bearings, _CAM_W, _CAM_H)
    est = pycolmap.estimate_and_refine_absolute_pose(pixels, points_vo, equirect_camera(), options)
    if est is None:
        return None
    rigid = est["cam_from_world"]
    T = make_pose(np.asarray(rigid.rotation.matrix()), np.asarray(rigid.translation))
    inlier = np.asarray(est["inlier_mask"], bool).reshape(-1)
    return (T, inlier) if _enough(inlier, min_inliers, "absolute pose") else None


def triangulate(
    T_c2_c1: np.ndarray,
    bearings1: np.ndarray,
    bearings2: np.ndarray,
    min_parallax_rad: float,
    max_error_rad: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Midpoint triangulation of matched unit bearings ``[N, 3]``.

    Returns points ``[N, 3]`` in camera-1 coordinates and a mask ``[N]`` of the trustworthy
    ones: in front of both cameras (positive ray lengths), parallax above
    ``min_parallax_rad``, and angular reprojection errors below ``max_error_rad`` in both.
    """
    R, t = T_c2_c1[:3, :3], T_c2_c1[:3, 3]
    c2 = -R.T @ t  # camera-2 centre in camera-1 coordinates
    d1, d2 = bearings1, bearings2 @ R  # both directions in camera-1 coordinates
    # Closest points of the rays lam1 d1 and c2 + lam2 d2.
    b = np.einsum("ni,ni->n", d1, d2)
    e1, e2 = d1 @ c2, d2 @ c2
    denom = np.maximum(1.0 - b * b, 1e-12)
    lam1 = (e1 - b * e2) / denom
    lam2 = (b * e1 - e2) / denom
    X = 0.5 * (lam1[:, None] * d1 + c2 + lam2[:, None] * d2)
    ok = (lam1 > 0) & (lam2 > 0) & (b < np.cos(min_parallax_rad))
    cos_max = np.cos(max_error_rad)
    for centre, d in ((np.zeros(3), d1), (c2, d2)):
        ray = X - centre
        cos_err = np.einsum("ni,ni->n", ray, d) / np.maximum(np.linalg.norm(ray, axis=1), 1e-12)
        ok &= cos_err > cos_max
    return X, ok


def parallax_rad(T_c2_c1: np.ndarray, bearings1: np.ndarray, bearings2: np.ndarray) -> np.ndarray:
    """Angle ``[N]`` between matched rays after removing the rotation (pure parallax)."""
    d2 = bearings2 @ T_c2_c1[:3, :3]
    return np.arccos(np.clip(np.einsum("ni,ni->n", bearings1, d2), -1.0, 1.0))


@dataclass
class Initialization:
    """A two-view map: ``T_cur_ref`` ``[4, 4]`` (unit baseline), points ``[P, 3]`` in the
    reference camera frame (= the VO frame) with descriptors ``[P, 32]``, and per keypoint
    of each frame the index of its point (-1 for none)."""

    T_cur_ref: np.ndarray
    points_vo: np.ndarray
    descriptors: np.ndarray
    ref_point_ids: np.ndarray
    cur_point_ids: np.ndarray


def initialize(ref, cur, init, matching) -> Initialization | None:
    """Try to initialize from reference ``Features`` ``ref`` and current ``cur``.

    ``init`` is an ``InitConfig`` and ``matching`` a ``MatchConfig``. Returns None while
    there are too few matches, too little motion, or too few well-triangulated points.
    """
    i_ref, i_cur = match_guided(
        ref.bearings,
        ref.descriptors,
        cur,
        np.radians(init.search_radius_deg),
        matching.max_hamming,
        matching.ratio,
        2 * matching.max_candidates,
    )
    if len(i_ref) < init.min_inliers:
        return None
    b_ref, b_cur = ref.bearings[i_ref], cur.bearings[i_cur]
    flow = np.arccos(np.clip(np.einsum("ni,ni->n", b_ref, b_cur), -1.0, 1.0))
    if np.median(flow) < np.radians(init.min_flow_deg):
        return None
    max_error = np.radians(init.ransac_max_error_deg)
    rel = relative_pose(b_ref, b_cur, max_error, min_inliers=init.min_inliers)
    if rel is None:
        return None
    parallax = parallax_rad(rel.T_c2_c1, b_ref, b_cur)[rel.inlier]
    if np.median(parallax) < np.radians(init.min_parallax_deg):
        return None
    X, ok = triangulate(
        rel.T_c2_c1, b_ref, b_cur, np.radians(init.min_point_parallax_deg), 2.0 * max_error
    )
    ok &= rel.inlier
    if ok.sum() < init.min_points:
        return None
    n = int(ok.sum())
    ref_ids = np.full(len(ref), -1)
    cur_ids = np.full(len(cur), -1)
    ref_ids[i_ref[ok]] = np.arange(n)
    cur_ids[i_cur[ok]] = np.arange(n)
    return Initialization(rel.T_c2_c1, X[ok], cur.descriptors[i_cur[ok]], ref_ids, cur_ids)
