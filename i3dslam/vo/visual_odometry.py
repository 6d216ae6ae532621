"""Monocular visual odometry on equirect frames: ``VisualOdometry.track(image, t_sec)``.

One step: extract ORB -> predict the pose (constant velocity) -> match the local map by a
guided search -> refine the pose -> check it -> maybe insert a keyframe (triangulate,
window bundle adjustment, cull). Without a map it looks for a two-view initialization. A
frame that is blank (black, white, fog), blurred, has too few keypoints, too few or too
inconsistent pose inliers, or whose pose jumps away from the motion model is LOST: the VO
reports why, drops the map and re-initializes a new segment, whose frame and scale are
unrelated to the previous one. No pose is reported for a LOST frame.
"""

from __future__ import annotations

import logging

import numpy as np
from scipy.spatial.transform import Rotation

from ..geometry import Trajectory, invert_pose, transform_points
from .config import (
    InitConfig,
    KeyframeConfig,
    MatchConfig,
    QualityConfig,
    RefineConfig,
    TrackConfig,
    VOConfig,
    adapt_to_width,
)
from .features import Features, OrbExtractor, get_orb_extractor, match_guided
from .frame_check import FrameCheck
from .keyframes import KeyframeInserter
from .local_map import LocalMap, MapKeyframe
from .refine import orthonormalize, refine_pose
from .results import FrameResult, Keyframe, TrackingStatus
from .two_view import absolute_pose, initialize

log = logging.getLogger(__name__)


class VisualOdometry:
    """Tracks frames of one camera; ``keyframes`` collects every segment's keyframes."""

    def __init__(
        self,
        extractor: OrbExtractor,
        matching: MatchConfig,
        init: InitConfig,
        tracking: TrackConfig,
        keyframes: KeyframeConfig,
        refine: RefineConfig,
        quality: QualityConfig | None = None,
    ) -> None:
        self.extractor = extractor
        self.matching, self.init, self.tracking = matching, init, tracking
        self.quality = quality or QualityConfig()
        self.kf_policy = keyframes
        self.inserter = KeyframeInserter(
            keyframes, refine, np.radians(tracking.max_error_deg), np.radians(tracking.huber_deg)
        )
        self.keyframes: list[Keyframe] = []
        self.frame_check = FrameCheck()  # input faults, skipped before tracking
        self.segment_id = -1
        self.map: LocalMap | None = None
        self._reference: tuple[Features, int, float] | None = None
        self._frame_index = -1
        self._T_cam_vo = np.eye(4)  # last tracked pose
        self._velocity = np.eye(4)  # T_cur_last of the last two tracked frames
        self._frames: list[tuple[float, int, int, np.ndarray]] = []  # t, segment, kf, T_kf_cam
        self._steps: list[float] = []  # translation per frame of the current segment
        self._window_ids: tuple | None = None  # ((map, n_keyframes), point ids)

    def track(self, image_rgb: np.ndarray, t_sec: float) -> FrameResult:
        """Process one ``[H, W, 3]`` uint8 RGB frame taken at ``t_sec`` (or its ``[h, w]``
        uint8 grey version, e.g. decoded at the extractor's working size). The result lists
        the keyframes the frame created and the earlier ones its bundle adjustment refined."""
        n_before = len(self.keyframes)
        start = max(0, n_before - self.inserter.window)  # only the BA window is refined
        before = self.keyframes[start:n_before]
        result = self._process(image_rgb, t_sec)
        result.new_keyframes = tuple(self.keyframes[n_before:])
        result.updated_keyframes = tuple(
            kf for kf, old in zip(self.keyframes[start:n_before], before) if kf is not old
        )
        return result

    def segment_trajectories(self) -> dict[int, Trajectory]:
        """Every segment's tracked frames (``trajectory``), by segment id."""
        return {s: self.trajectory(s) for s in range(self.segment_id + 1)}

    def _process(self, image_rgb: np.ndarray, t_sec: float) -> FrameResult:
        self._frame_index += 1
        if (fault := self.frame_check.check(image_rgb, t_sec, self._frame_index)) is not None:
            return FrameResult(
                self._frame_index, t_sec, TrackingStatus.SKIPPED, -1, 0, 0, lost_reason=fault
            )  # frozen / black / bad timestamp: no pose
        features = self.extractor.extract(image_rgb)
        if features.contrast < self.quality.min_contrast:
            return self._lose(
                t_sec, len(features), f"blank frame (contrast {features.contrast:.1f})"
            )
        if features.sharpness < self.quality.min_sharpness:
            reason = f"blurred frame (sharpness {features.sharpness:.2f})"
            return self._lose(t_sec, len(features), reason)
        if len(features) < self.tracking.min_features:
            return self._lose(t_sec, len(features), f"only {len(features)} keypoints")
        if self.map is None:
            return self._initialize(features, t_sec)
        return self._track(features, t_sec)

    # ------------------------------------------------------------------ initialization

    def _initialize(self, features: Features, t_sec: float) -> FrameResult:
        result = FrameResult(
            self._frame_index, t_sec, TrackingStatus.INITIALIZING, -1, len(features)
        )
        ref = self._reference
        if ref is None or self._frame_index - ref[1] > self.init.max_frames:
            self._reference = (features, self._frame_index, t_sec)
            return result
        init = initialize(ref[0], features, self.init, self.matching)
        if init is None:
            return result
        self.segment_id += 1
        self.map = LocalMap()
        kf0 = self._add_keyframe(ref[0], ref[1], ref[2], np.eye(4), init.ref_point_ids)
        kf1 = self._add_keyframe(
            features, self._frame_index, t_sec, init.T_cur_ref, init.cur_point_ids
        )
        self.map.add_points(init.points_vo, init.descriptors)
        self.inserter.refine(self.map, self.keyframes)
        n_frames = self._frame_index - ref[1]
        self._T_cam_vo = kf1.T_cam_vo.copy()
        self._velocity = _fraction_of(kf1.T_cam_vo @ invert_pose(kf0.T_cam_vo), 1.0 / n_frames)
        self._reference = None
        self._steps = [float(np.linalg.norm(self._velocity[:3, 3]))]
        log.info(
            "segment %d initialized at frame %d with %d points",
            self.segment_id,
            self._frame_index,
            len(init.points_vo),
        )
        self._frames.append((ref[2], self.segment_id, kf0.kf_id, np.eye(4)))
        result.status, result.segment_id = TrackingStatus.TRACKING, self.segment_id
        return self._tracked(result, len(init.points_vo), self.keyframes[kf1.kf_id], t_sec)

    def _add_keyframe(self, features, frame_index, t_sec, T_cam_vo, point_ids) -> MapKeyframe:
        kf = MapKeyframe(len(self.keyframes), frame_index, t_sec, T_cam_vo, features, point_ids)
        self.map.add_keyframe(kf)
        self.keyframes.append(
            Keyframe(
                kf.kf_id,
                frame_index,
                t_sec,
                self.segment_id,
                invert_pose(T_cam_vo),
                int((point_ids >= 0).sum()),
                len(self.map.keyframes) == 1,
            )
        )
        return kf

    # ------------------------------------------------------------------ tracking

    def _track(self, features: Features, t_sec: float) -> FrameResult:
        T_pred = self._velocity @ self._T_cam_vo
        ids = self._window_point_ids()
        self.map.n_visible[ids] += 1
        tracked = None
        for radius_deg in (self.matching.search_radius_deg, self.matching.wide_search_radius_deg):
            tracked = self._match_and_refine(features, T_pred, ids, np.radians(radius_deg))
            if tracked is not None and tracked[1].sum() >= 2 * self.tracking.min_inliers:
                break
        if tracked is None or tracked[1].sum() < self.tracking.min_inliers:
            tracked = self._relocalize(features, ids)
        if tracked is None or tracked[1].sum() < self.tracking.min_inliers:
            n = 0 if tracked is None else int(tracked[1].sum())
            return self._lose(t_sec, len(features), f"only {n} tracked points")
        T_cam_vo, inlier, i_map, i_frame = tracked
        reason = self.implausibility(T_cam_vo, T_pred, inlier, ids[i_map[inlier]])
        if reason is not None:
            return self._lose(t_sec, len(features), reason)
        point_ids = np.full(len(features), -1)
        point_ids[i_frame[inlier]] = ids[i_map[inlier]]
        self.map.n_found[ids[i_map[inlier]]] += 1
        self._velocity = T_cam_vo @ invert_pose(self._T_cam_vo)
        self._velocity[:3, :3] = orthonormalize(self._velocity[:3, :3])
        self._steps = [*self._steps[-9:], float(np.linalg.norm(self._velocity[:3, 3]))]
        self._T_cam_vo = T_cam_vo
        n_tracked = int(inlier.sum())
        keyframe = None
        if self._needs_keyframe(n_tracked):
            kf = self._add_keyframe(features, self._frame_index, t_sec, T_cam_vo, point_ids)
            self.inserter.insert(self.map, kf, self.keyframes)
            self._T_cam_vo = kf.T_cam_vo.copy()
            keyframe = self.keyframes[kf.kf_id]
        result = FrameResult(
            self._frame_index, t_sec, TrackingStatus.TRACKING, self.segment_id, len(features)
        )
        return self._tracked(result, n_tracked, keyframe, t_sec)

    def _window_point_ids(self) -> np.ndarray:
        """Live points of the tracking window; the map only changes when a keyframe is
        inserted, so they are cached per map and keyframe count."""
        key = (self.map, len(self.map.keyframes))
        if self._window_ids is None or self._window_ids[0] != key:
            ids = self.map.point_ids_of(self.map.window(self.inserter.window))
            self._window_ids = (key, ids)
        return self._window_ids[1]

    def implausibility(self, T_cam_vo, T_pred, inlier, point_ids) -> str | None:
        """Why the tracked pose should not be trusted, or None: too few of the matches are
        inliers, or it left the motion-model prediction by more than a walker can."""
        t = self.tracking
        ratio = inlier.mean() if len(inlier) else 0.0
        if ratio < t.min_inlier_ratio:
            return f"inconsistent matches ({ratio:.0%} inliers)"
        delta = T_cam_vo @ invert_pose(T_pred)
        cos_angle = 0.5 * (np.trace(orthonormalize(delta[:3, :3])) - 1.0)
        angle_deg = np.degrees(np.arccos(np.clip(cos_angle, -1.0, 1.0)))
        if angle_deg > t.max_rotation_jump_deg:
            return f"pose jump ({angle_deg:.0f} deg off the motion model)"
        # Typical step of this segment, floored by the scene depth (a walker at rest).
        p_cam = self.map.positions_vo[point_ids] @ T_cam_vo[:3, :3].T + T_cam_vo[:3, 3]
        depth = float(np.median(np.linalg.norm(p_cam, axis=1))) if len(p_cam) else 1.0
        step = max(float(np.median(self._steps)) if self._steps else 0.0, 0.01 * depth)
        jump = np.linalg.norm(invert_pose(T_cam_vo)[:3, 3] - invert_pose(T_pred)[:3, 3])
        if jump > t.max_translation_jump * step:
            return f"pose jump ({jump / step:.1f} steps off the motion model)"
        return None

    def _match_and_refine(self, features: Features, T_pred: np.ndarray, ids, radius_rad):
        """Guided matching of map points ``ids`` predicted by ``T_pred``, then pose refinement."""
        X = self.map.positions_vo[ids]
        i_map, i_frame = self._guided_matches(
            features, ids, T_pred, radius_rad, self.matching.max_candidates
        )
        if len(i_map) < self.tracking.min_inliers:
            return None
        t = self.tracking
        mature = self.map.n_obs[ids[i_map]] >= t.mature_observations
        weights = None
        if t.young_point_weight < 1.0 and mature.sum() >= t.min_inliers:
            weights = np.where(mature, 1.0, t.young_point_weight)
        T, inlier = refine_pose(
            T_pred,
            X[i_map],
            features.bearings[i_frame],
            np.radians(t.max_error_deg),
            np.radians(t.huber_deg),
            t.pose_iterations,
            weights,
        )
        return T, inlier, i_map, i_frame

    def _relocalize(self, features: Features, ids: np.ndarray):
        """Fallback when the motion model failed: wide guided search around the last pose,
        PnP RANSAC, then refinement."""
        X = self.map.positions_vo[ids]
        m = self.matching
        i_map, i_frame = self._guided_matches(
            features,
            ids,
            self._T_cam_vo,
            np.radians(3 * m.wide_search_radius_deg),
            2 * m.max_candidates,
        )
        est = absolute_pose(
            features.bearings[i_frame],
            X[i_map],
            np.radians(self.tracking.pnp_ransac_max_error_deg),
            min_inliers=self.tracking.min_inliers,
        )
        if est is None:
            return None
        return self._match_and_refine(features, est[0], ids, np.radians(m.search_radius_deg))

    def _guided_matches(self, features: Features, ids, T_cam_vo, radius_rad, max_candidates):
        """Match map points ``ids``, projected by ``T_cam_vo``, to the frame's features within
        ``radius_rad`` of their predicted bearings: ``(i_map, i_frame)`` index arrays."""
        p_cam = self.map.positions_vo[ids] @ T_cam_vo[:3, :3].T + T_cam_vo[:3, 3]
        bearings = p_cam / np.maximum(np.linalg.norm(p_cam, axis=1, keepdims=True), 1e-12)
        m = self.matching
        return match_guided(
            bearings,
            self.map.descriptors[ids],
            features,
            radius_rad,
            m.max_hamming,
            m.ratio,
            max_candidates,
        )

    def _needs_keyframe(self, n_tracked: int) -> bool:
        last = self.map.keyframes[-1]
        since = self._frame_index - last.frame_index
        if since < self.kf_policy.min_interval:
            return False
        ref_tracked = int((last.point_ids >= 0).sum())  # after its triangulation
        return (
            since >= self.kf_policy.max_interval
            or n_tracked < self.kf_policy.track_ratio * ref_tracked
            or n_tracked < 3 * self.tracking.min_inliers
        )

    # ------------------------------------------------------------------ bookkeeping

    def _tracked(self, result: FrameResult, n_tracked, keyframe, t_sec) -> FrameResult:
        result.n_tracked = n_tracked
        result.keyframe = keyframe
        result.T_vo_cam = invert_pose(self._T_cam_vo)
        kf = self.map.keyframes[-1]
        self._frames.append((t_sec, self.segment_id, kf.kf_id, kf.T_cam_vo @ result.T_vo_cam))
        return result

    def _lose(self, t_sec: float, n_features: int, reason: str) -> FrameResult:
        if self.map is not None:
            log.warning(
                "tracking lost at frame %d (%s): segment %d ends",
                self._frame_index,
                reason,
                self.segment_id,
            )
        self.map, self._reference, self._steps = None, None, []
        return FrameResult(
            self._frame_index, t_sec, TrackingStatus.LOST, -1, n_features, lost_reason=reason
        )

    def keyframe_points(
        self, kf_id: int, min_observations: int = 2
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """The map points keyframe ``kf_id`` of the current segment observes, seen by at
        least ``min_observations`` keyframes, as unit ``bearings_cam`` ``[N, 3]`` (its camera
        frame) and ``depths_vo`` ``[N]`` (VO units), at their current refined values; None
        once the keyframe's segment has ended. Points of two keyframes only are the last
        pair's fresh triangulations: their depths are the least settled."""
        local_map = self.map
        kf = None if local_map is None else local_map.keyframe(kf_id)
        if kf is None:
            return None
        ids = kf.point_ids[kf.point_ids >= 0]
        ids = ids[local_map.alive[ids] & (local_map.n_obs[ids] >= min_observations)]
        points_cam = transform_points(kf.T_cam_vo, local_map.positions_vo[ids])
        depths_vo = np.linalg.norm(points_cam, axis=1)
        keep = depths_vo > 0
        return points_cam[keep] / depths_vo[keep, None], depths_vo[keep]

    def trajectory(self, segment_id: int) -> Trajectory:
        """Poses ``T_vo_cam`` of every tracked frame of a segment, expressed relative to
        their reference keyframes' refined poses (so later refinement carries over)."""
        rows = [(t, kf, T) for t, seg, kf, T in self._frames if seg == segment_id]
        T_vo_cam = [self.keyframes[kf].T_vo_cam @ T_kf_cam for _, kf, T_kf_cam in rows]
        return Trajectory(np.array([r[0] for r in rows]), np.array(T_vo_cam).reshape(-1, 4, 4))


def _fraction_of(T: np.ndarray, fraction: float) -> np.ndarray:
    """A pose ``fraction`` of the way along ``T`` (rotation vector and translation scaled)."""
    out = np.eye(4)
    out[:3, :3] = Rotation.from_rotvec(
        Rotation.from_matrix(T[:3, :3]).as_rotvec() * fraction
    ).as_matrix()
    out[:3, 3] = T[:3, 3] * fraction
    return out


def get_visual_odometry(config: VOConfig, width: int, height: int) -> VisualOdometry:
    """A ``VisualOdometry`` for ``width x height`` equirect frames (``config`` is adapted to
    ``width`` first, see ``adapt_to_width``)."""
    config = adapt_to_width(config, width)
    return VisualOdometry(
        get_orb_extractor(config.features, width, height),
        config.matching,
        config.init,
        config.tracking,
        config.keyframes,
        config.refine,
        config.quality,
    )
