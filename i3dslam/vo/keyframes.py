"""Keyframe insertion: new points by triangulation, window bundle adjustment, culling, and
the relative motions (with covariances) reported for every refined keyframe."""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np

from ..geometry import invert_pose, transform_points
from .config import KeyframeConfig, RefineConfig
from .features import match_epipolar
from .local_map import LocalMap, MapKeyframe
from .refine import GroundConstraint, bundle_adjust, relative_covariance
from .results import Keyframe
from .two_view import triangulate

log = logging.getLogger(__name__)

_MAX_HAMMING_NEW = 64  # new points come from unguided matches; BA culls the rest
_RATIO_NEW = 0.9
_MIN_FOUND_RATIO = 0.25
_UP_CAM = np.array([0.0, -1.0, 0.0])  # an upright camera's up axis (COLMAP frame: y down)
# Kernel width of the ground-height mode, on log height (~4 %): at 1024x512 the floor
# points spread ~2 %, at 256x128 ~10 % (docs/experiments.md, 2026-12-16 second fix).
MODE_BANDWIDTH_LOG = 0.04


class KeyframeInserter:
    """Grows and refines the local map each time the tracker decides on a keyframe."""

    def __init__(
        self,
        keyframes: KeyframeConfig,
        refine: RefineConfig,
        max_error_rad: float,
        huber_rad: float,
    ) -> None:
        self.triangulate_with = keyframes.triangulate_with
        self.min_parallax_rad = np.radians(keyframes.min_parallax_deg)
        self.window = refine.window
        self.n_fixed = refine.n_fixed
        self.covisible = refine.covisible
        self.iterations = refine.iterations
        self.min_obs = refine.min_point_observations
        self.ground_sigma = refine.ground_height_sigma
        self.ground_sin = np.sin(np.radians(refine.ground_min_depression_deg))
        self.ground_min_points = refine.ground_min_points
        self.ground_start = refine.ground_start_keyframes
        self.ground_gate_above = refine.ground_gate_above_sigma
        self.ground_max_slope = refine.ground_max_slope
        self.ground_slope_span = refine.ground_slope_span
        self.max_error_rad, self.huber_rad = max_error_rad, huber_rad

    def insert(self, local_map: LocalMap, kf: MapKeyframe, keyframes: list[Keyframe]) -> None:
        """``kf`` was just appended to ``local_map``: add points, refine, cull."""
        tracked = kf.point_ids >= 0
        local_map.descriptors[kf.point_ids[tracked]] = kf.features.descriptors[tracked]
        local_map.n_obs[kf.point_ids[tracked]] += 1
        n_new = sum(
            self._triangulate(local_map, kf, prev)
            for prev in local_map.keyframes[-1 - self.triangulate_with : -1][::-1]
        )
        self.refine(local_map, keyframes)
        protect = np.flatnonzero(kf.point_ids >= 0)
        n_culled = local_map.cull(_MIN_FOUND_RATIO, kf.point_ids[protect])
        log.debug("keyframe %d: %d new points, %d culled", kf.kf_id, n_new, n_culled)

    def _triangulate(self, local_map: LocalMap, kf: MapKeyframe, prev: MapKeyframe) -> int:
        """New points from unmatched keypoints of ``kf`` and ``prev``; returns their number."""
        free_prev = np.flatnonzero(prev.point_ids < 0)
        free_cur = np.flatnonzero(kf.point_ids < 0)
        T_cur_prev = kf.T_cam_vo @ invert_pose(prev.T_cam_vo)
        kp_prev, kp_cur = match_epipolar(
            prev.features,
            free_prev,
            kf.features,
            free_cur,
            T_cur_prev,
            self.max_error_rad,
            _MAX_HAMMING_NEW,
            _RATIO_NEW,
        )
        if len(kp_prev) == 0:
            return 0
        X_prev, ok = triangulate(
            T_cur_prev,
            prev.features.bearings[kp_prev],
            kf.features.bearings[kp_cur],
            self.min_parallax_rad,
            self.max_error_rad,
        )
        if not ok.any():
            return 0
        X_vo = transform_points(invert_pose(prev.T_cam_vo), X_prev[ok])
        ids = local_map.add_points(X_vo, kf.features.descriptors[kp_cur[ok]])
        prev.point_ids[kp_prev[ok]] = ids
        kf.point_ids[kp_cur[ok]] = ids
        return len(ids)

    def refine(self, local_map: LocalMap, keyframes: list[Keyframe]) -> None:
        """Bundle-adjust the last ``window`` keyframes (the oldest ``n_fixed`` held still)
        with their points, write back poses and points, drop outlier observations, update
        the reports. Older keyframes (up to ``covisible`` of them) that observe the window's
        points join as fixed cameras: their observations keep the points, and with them the
        scale, tied to the structure the window inherited."""
        window = local_map.window(self.window)
        K = len(window)
        older = local_map.keyframes[-K - self.covisible : -K] if self.covisible else []
        cams, pids, bearings, kps = local_map.observations(window)
        if older:
            o_cams, o_pids, o_bearings, o_kps = local_map.observations(older)
            seen = np.isin(o_pids, pids)
            used, o_cams = np.unique(o_cams[seen], return_inverse=True)
            older = [older[i] for i in used]
            cams = np.r_[cams, K + o_cams]
            pids = np.r_[pids, o_pids[seen]]
            bearings = np.concatenate([bearings, o_bearings[seen]])
            kps = np.r_[kps, o_kps[seen]]
        _, point_index, counts = np.unique(pids, return_inverse=True, return_counts=True)
        use = counts[point_index] >= (self.min_obs if K > 2 else 2)
        uniq, point_index = np.unique(pids[use], return_inverse=True)
        cams, bearings, kps = cams[use], bearings[use], kps[use]
        cameras = window + older
        fixed = np.arange(len(cameras)) < (self.n_fixed if K > self.n_fixed else 1)
        fixed[K:] = True
        ground, level = self._ground(local_map, cameras, cams, uniq[point_index], bearings)
        result = bundle_adjust(
            np.stack([kf.T_cam_vo for kf in cameras]),
            local_map.positions_vo[uniq],
            cams,
            point_index,
            bearings,
            fixed,
            self.max_error_rad,
            self.huber_rad,
            self.iterations,
            ground,
        )
        T, X = result.T_cam_vo, result.points_vo
        if K == 2:  # two-view map: the scale is free, keep the baseline at 1
            scale = 1.0 / max(np.linalg.norm(T[1, :3, 3]), 1e-12)
            T[:, :3, 3] *= scale
            X = X * scale
        local_map.positions_vo[uniq] = X
        for k, kf in enumerate(cameras):
            bad = kps[(cams == k) & ~result.inlier]
            np.subtract.at(local_map.n_obs, kf.point_ids[bad], 1)
            kf.point_ids[bad] = -1
            if k >= K:
                continue
            kf.T_cam_vo = T[k]
            update = {  # reports are values: replaced, not edited
                "T_vo_cam": invert_pose(T[k]),
                "camera_height_vo": local_map.ground_height
                if ground is not None and level[k]
                else None,
            }
            if k > 0 and not fixed[k]:
                prev = window[k - 1]
                update["T_prev_cur"] = prev.T_cam_vo @ update["T_vo_cam"]
                block = np.r_[6 * (k - 1) : 6 * k + 6]
                cov = result.covariance[np.ix_(block, block)]
                update["cov_prev_cur"] = relative_covariance(prev.T_cam_vo, T[k], cov)
            keyframes[kf.kf_id] = replace(keyframes[kf.kf_id], **update)

    def _ground(self, local_map: LocalMap, cameras, cams, pids, bearings):
        """The camera-height constraint of this BA (None while the segment's height is not
        known yet, or when disabled) and which cameras ``[C]`` stand on level ground (None
        with the constraint): observations ``[O]`` looking at least the configured angle
        below the horizon, the cameras' mean up axis as the VO frame's up. The height is the
        densest level of those points (``ground_mode``): the ground between the low objects
        above it and the badly triangulated points on both sides."""
        if self.ground_sigma is None or len(cameras) < 3:
            return None, None
        R = np.stack([kf.T_cam_vo[:3, :3] for kf in cameras])  # R_cam_vo
        up_vo = np.einsum("kji,j->i", R, _UP_CAM)  # sum of R^T up_cam
        up_vo /= np.linalg.norm(up_vo)
        u = R[cams] @ up_vo  # up in each observing camera
        is_ground = np.einsum("ni,ni->n", bearings, u) < -self.ground_sin
        level = self._on_level_ground(local_map, cameras, up_vo)
        is_ground &= level[cams]
        if local_map.ground_height is None:
            if len(local_map.keyframes) < self.ground_start or not is_ground.any():
                return None, None
            c = np.stack([-Rk.T @ kf.T_cam_vo[:3, 3] for Rk, kf in zip(R, cameras)])
            h = (c[cams[is_ground]] - local_map.positions_vo[pids[is_ground]]) @ up_vo
            h = h[h > 0]
            if len(h) < self.ground_min_points:
                return None, None
            local_map.ground_height = ground_mode(h)
            log.debug("segment camera height: %.3f VO units", local_map.ground_height)
        h = local_map.ground_height
        constraint = GroundConstraint(
            is_ground, up_vo, h, self.ground_sigma * h, self.huber_rad**2, self.ground_gate_above
        )
        return constraint, level

    def _on_level_ground(self, local_map: LocalMap, cameras, up_vo: np.ndarray) -> np.ndarray:
        """``[C]`` bool: the cameras of this BA whose own path is level (``level_keyframes``
        over the segment's recent keyframes)."""
        if self.ground_max_slope is None:
            return np.ones(len(cameras), bool)
        tail = local_map.keyframes[-(len(cameras) + self.covisible + self.ground_slope_span) :]
        centres = np.stack([-kf.T_cam_vo[:3, :3].T @ kf.T_cam_vo[:3, 3] for kf in tail])
        level = level_keyframes(centres, up_vo, self.ground_max_slope, self.ground_slope_span)
        position = {id(kf): i for i, kf in enumerate(tail)}
        return level[[position[id(kf)] for kf in cameras]]


def level_keyframes(
    centres_vo: np.ndarray, up_vo: np.ndarray, max_slope: float, span: int
) -> np.ndarray:
    """``[K]`` bool: keyframes (centres ``[K, 3]`` in path order) whose path rises or falls
    by at most ``max_slope`` of its horizontal length between the keyframes ``span`` before
    and after them. On stairs, ramps and hills the points below the horizon are no level
    ground at the camera's height. Scale-free: a ratio of VO distances."""
    rise = centres_vo @ up_vo
    steps = np.diff(centres_vo, axis=0)
    horizontal = np.linalg.norm(steps - np.outer(steps @ up_vo, up_vo), axis=1)
    run = np.r_[0.0, np.cumsum(horizontal)]
    i = np.arange(len(centres_vo))
    lo, hi = np.maximum(i - span, 0), np.minimum(i + span, len(centres_vo) - 1)
    return np.abs(rise[hi] - rise[lo]) <= max_slope * (run[hi] - run[lo])


def ground_mode(heights: np.ndarray, bandwidth_log: float = MODE_BANDWIDTH_LOG) -> float:
    """The densest height of 'ground' points ``heights`` ``[N]`` (> 0): the mode of a
    Gaussian kernel density of ``log(heights)`` (``bandwidth_log`` ~ a relative width),
    searched between the 2nd and 98th percentiles. The ground is the one level many points
    share; points on low objects spread above it, badly triangulated ones on both sides."""
    x = np.log(np.asarray(heights, dtype=np.float64))
    lo, hi = np.quantile(x, [0.02, 0.98])
    grid = np.linspace(lo, hi, max(2, int(np.ceil((hi - lo) / (0.1 * bandwidth_log))) + 1))
    density = np.zeros(len(grid))
    for chunk in np.array_split(x, max(1, len(x) // 2048)):  # bounded [grid, chunk] blocks
        density += np.exp(-0.5 * ((grid[:, None] - chunk[None, :]) / bandwidth_log) ** 2).sum(1)
    return float(np.exp(grid[np.argmax(density)]))
