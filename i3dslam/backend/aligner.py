"""Segment alignment of the back end (pure numpy, no gtsam).

The ``SegmentAligner`` keeps the back end's keyframes in their VO frames and its segments:
runs of keyframes sharing one alignment to the map. It decides *when* and *where* a segment
joins the map; the ``Relocalizer`` (``relocalization.py``) decides when it leaves a wrong
alignment, and the ``Sim3Smoother`` (``smoother.py``) then holds the graph.

* **Alignment**: an unaligned segment buffers its priors (at most ``alignment_window``);
  once ``min_priors_for_alignment`` are there, RANSAC-Umeyama of the keyframes' VO positions
  to the priors must find a non-degenerate consensus (``ransac_umeyama``). With
  ``up_axis_cam`` (the camera carried roughly level) the fit is gravity-aware: yaw,
  translation and scale only.
* **Single-shot alignment** (``single_shot_alignment``): once a segment's scale is known
  (metres per VO unit from the camera height or the map's ranges, or metric odometry), one
  prior with a yaw fixes the levelled 4-DoF + scale alignment alone: the hypothesis of each
  such prior is scored by the buffered priors it agrees with and the best taken at once;
  later priors confirm it through the gate, and a wrong one is left by the relocalization.
"""

from __future__ import annotations

import bisect
import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..geometry import invert_pose, rotation_about_z, wrap_angle_rad, yaw_of_R_world_cam
from .alignment import Sim3Alignment, leveling_rotation, ransac_umeyama
from .config import BackendConfig
from .state import BackendStats, KeyframeRecord, SegmentRecord

logger = logging.getLogger(__name__)

Prior = tuple[int, np.ndarray, float]  # kf_id, position_world_m [3], sigma_m


@dataclass(frozen=True)
class AlignmentDecision:
    """A segment's accepted alignment: its keyframes from the ``start``-th on enter the graph;
    ``priors`` are the buffered priors, ``inlier_mask`` ``[len(priors)]`` those that agree."""

    alignment: Sim3Alignment
    start: int
    priors: list[Prior]

    @property
    def inlier_mask(self) -> np.ndarray:
        return self.alignment.inlier_mask


class SegmentAligner:
    """Keyframes in their VO frames, segments, buffered priors and when to (re)align."""

    def __init__(self, config: BackendConfig, metric_scale: bool, stats: BackendStats) -> None:
        self.config, self.metric_scale, self.stats = config, metric_scale, stats
        self.up_axis_cam = (
            None if config.up_axis_cam is None else np.asarray(config.up_axis_cam, float)
        )
        self.keyframes: dict[int, KeyframeRecord] = {}
        self.order: list[int] = []  # keyframe ids in the order they were added
        self.segments: dict[int, SegmentRecord] = {}  # back-end segments by their own id
        self._t_sec_sorted: list[float] = []  # keyframe times, sorted, and their ids
        self._ids_by_t: list[int] = []
        self._current_segment: dict[int, int] = {}  # VO segment id -> its back-end segment
        self._last_kf_of_vo_segment: dict[int, KeyframeRecord] = {}  # the VO chain
        self.yaw_priors: dict[int, tuple[float, float]] = {}  # kf_id -> yaw, sigma (rad)
        self.scales: dict[int, tuple[float, float]] = {}  # kf_id -> metres per unit, sigma_log
        # re-placed keyframes before the first prior that backs their segment's alignment
        # (kept by the ``Relocalizer``)
        self.unsupported: set[int] = set()

    # ------------------------------------------------------------------ keyframes

    def add_keyframe(
        self,
        kf_id: int,
        t_sec: float,
        vo_segment_id: int,
        T_vo_cam: np.ndarray | None,
        T_prev_cur: np.ndarray | None,
        default_cov: Callable[[np.ndarray], np.ndarray],
        cov_prev_cur: np.ndarray | None = None,
    ) -> tuple[KeyframeRecord, KeyframeRecord | None]:
        """Record a keyframe (pose ``T_vo_cam`` or motion ``T_prev_cur`` from its VO segment's
        previous keyframe); returns it and the previous keyframe of its back-end segment."""
        if kf_id in self.keyframes:
            raise ValueError(f"keyframe {kf_id} added twice")
        if vo_segment_id not in self._current_segment:
            self.new_segment(vo_segment_id)
        segment_id = self._current_segment[vo_segment_id]
        segment = self.segments[segment_id]
        last = self._last_kf_of_vo_segment.get(vo_segment_id)
        if T_vo_cam is None and T_prev_cur is None and last is not None:
            raise ValueError("give T_vo_cam or T_prev_cur")
        if last is None:
            T_vo_cam, T_prev_cur = (np.eye(4) if T_vo_cam is None else T_vo_cam), None
        elif T_vo_cam is None:
            T_vo_cam = last.T_vo_cam @ T_prev_cur
        else:
            T_prev_cur = invert_pose(last.T_vo_cam) @ T_vo_cam
        if T_prev_cur is not None and cov_prev_cur is None:
            cov_prev_cur = default_cov(T_prev_cur)
        kf = KeyframeRecord(
            kf_id, t_sec, segment_id, np.asarray(T_vo_cam, float), T_prev_cur, cov_prev_cur
        )
        self._last_kf_of_vo_segment[vo_segment_id] = kf
        prev = self.keyframes[segment.kf_ids[-1]] if segment.kf_ids else None
        self.keyframes[kf_id] = kf
        self.order.append(kf_id)
        i = bisect.bisect_right(self._t_sec_sorted, t_sec)  # O(1) when added in time order
        self._t_sec_sorted.insert(i, t_sec)
        self._ids_by_t.insert(i, kf_id)
        segment.kf_ids.append(kf_id)
        return kf, prev

    def new_segment(self, vo_segment_id: int) -> int:
        """Open a back-end segment for VO segment ``vo_segment_id``; later keyframes join it."""
        segment_id = len(self.segments)
        self.segments[segment_id] = SegmentRecord(vo_segment_id)
        self._current_segment[vo_segment_id] = segment_id
        return segment_id

    def segment_of(self, kf_id: int) -> SegmentRecord:
        return self.segments[self.keyframes[kf_id].segment_id]

    def latest_at(self, t_sec: float) -> int | None:
        """Id of the latest keyframe at or before ``t_sec`` (None before the first)."""
        i = bisect.bisect_right(self._t_sec_sorted, t_sec)
        return None if i == 0 else self._ids_by_t[i - 1]

    # ------------------------------------------------------------------ alignment

    def buffer_prior(self, prior: Prior) -> bool:
        """Buffer a prior of an unaligned segment (False); True: the segment is aligned and
        the prior is for the graph's gate."""
        segment = self.segment_of(prior[0])
        if segment.aligned:
            return True
        segment.buffered.append(prior)
        segment.dirty = True
        if len(segment.buffered) > self.config.alignment_window:
            segment.buffered.pop(0)
            self.stats.n_priors_unused += 1
        return False

    def alignments_due(self) -> list[tuple[SegmentRecord, AlignmentDecision]]:
        """Segments that gained priors since their last attempt and now align, with how."""
        due = []
        for segment_id, segment in self.segments.items():
            enough = len(segment.buffered) >= self.config.min_priors_for_alignment
            if segment.dirty and (enough or self._single_shot_ready(segment, segment.buffered)):
                decision = self._try_align(segment_id, segment)
                if decision is not None:
                    due.append((segment, decision))
            segment.dirty = False
        return due

    def _try_align(self, segment_id: int, segment: SegmentRecord) -> AlignmentDecision | None:
        alignment = None
        if len(segment.buffered) >= self.config.min_priors_for_alignment:
            alignment = self.align(segment.buffered)
        if alignment is None and self._single_shot_ready(segment, segment.buffered):
            alignment = self.align_single_shot(segment.buffered, segment)
            cfg = self.config
            needed = max(
                cfg.single_shot_min_priors, cfg.single_shot_min_fraction * len(segment.buffered)
            )
            if alignment is not None and alignment.n_inliers < needed:
                alignment = None
        if alignment is None:
            return None
        logger.info(
            "segment %d aligned: scale %.3f m/unit, %d/%d priors agree",
            segment_id,
            alignment.scale,
            alignment.n_inliers,
            len(segment.buffered),
        )
        position_in_segment = {k: i for i, k in enumerate(segment.kf_ids)}
        inliers = [p for p, ok in zip(segment.buffered, alignment.inlier_mask) if ok]
        start = min(position_in_segment[kf_id] for kf_id, _, _ in inliers)
        priors, segment.buffered = segment.buffered, []
        return AlignmentDecision(alignment, start, priors)

    def align(self, priors: list[Prior], min_inliers: int | None = None) -> Sim3Alignment | None:
        """RANSAC alignment of the VO positions of the priors' keyframes to the priors; when
        that finds none and the segment's scale is known, the single-shot hypothesis that at
        least ``min_inliers`` (default ``min_inliers_for_alignment``) of them agree with (a
        relocalization's test)."""
        min_inliers = self.config.min_inliers_for_alignment if min_inliers is None else min_inliers
        alignment = self._ransac_align(priors, min_inliers)
        segment = self.segment_of(priors[0][0]) if priors else None
        if alignment is not None and segment is not None:
            alignment = alignment if self._scale_agrees(segment, alignment.scale) else None
        if alignment is None and segment is not None and self._single_shot_ready(segment, priors):
            alignment = self.align_single_shot(priors, segment)
            if alignment is not None and alignment.n_inliers < min_inliers:
                return None
        return alignment

    def _ransac_align(self, priors: list[Prior], min_inliers: int) -> Sim3Alignment | None:
        cfg = self.config
        kf_ids = [p[0] for p in priors]
        p_vo = np.stack([self.keyframes[k].T_vo_cam[:3, 3] for k in kf_ids])
        p_world = np.stack([p[1] for p in priors])
        sigma_m = np.array([p[2] for p in priors])
        up_vo = None
        if self.up_axis_cam is not None:  # mean up axis of the cameras, in the VO frame
            up_vo = sum(self.keyframes[k].T_vo_cam[:3, :3] @ self.up_axis_cam for k in kf_ids)
        return ransac_umeyama(
            p_vo,
            p_world,
            sigma_m,
            threshold_m=cfg.ransac_inlier_threshold_m,
            iterations=cfg.ransac_iterations,
            min_inliers=min_inliers,
            min_spread_ratio=cfg.min_spread_ratio,
            with_scale=not self.metric_scale,
            up_vo=up_vo,
            max_rel_std=cfg.max_alignment_rel_std,
        )

    def scale_of(self, segment: SegmentRecord) -> float | None:
        """Metres per VO unit of a segment known without priors: 1 for metric odometry, else
        the median measured scale of its keyframes (camera height, map ranges; None before
        any)."""
        if self.metric_scale:
            return 1.0
        measured = self._measured_scales(segment)
        return float(np.median(measured[:, 0])) if len(measured) else None

    def _measured_scales(self, segment: SegmentRecord) -> np.ndarray:
        """``[n, 2]`` metres per unit and log-sigma of the segment's measured keyframes."""
        return np.array([self.scales[k] for k in segment.kf_ids if k in self.scales]).reshape(-1, 2)

    def _scale_agrees(self, segment: SegmentRecord, scale: float) -> bool:
        """Whether a priors' alignment ``scale`` is within ``scale_gate_k_sigma`` log-sigmas
        of the segment's measured scale (True without one): a few priors over a short path
        fit a wrong scale that one far prior pulls."""
        measured = self._measured_scales(segment)
        if self.metric_scale or not len(measured):
            return True
        known, sigma_log = np.median(measured, axis=0)
        agrees = abs(np.log(scale / known)) <= self.config.scale_gate_k_sigma * sigma_log
        if not agrees:
            logger.debug("alignment scale %.3f against the measured %.3f: refused", scale, known)
        return bool(agrees)

    def _single_shot_ready(self, segment: SegmentRecord, priors: list[Prior]) -> bool:
        """Whether ``priors`` of ``segment`` include one with a yaw and its scale is known."""
        if not self.config.single_shot_alignment or self.up_axis_cam is None:
            return False
        if not any(p[0] in self.yaw_priors for p in priors):
            return False
        return self.scale_of(segment) is not None

    def align_single_shot(
        self, priors: list[Prior], segment: SegmentRecord
    ) -> Sim3Alignment | None:
        """The levelled yaw + translation alignment at the segment's known scale that one
        prior with a yaw fixes alone; of the hypotheses of all such priors, the one most of
        ``priors`` agree with -- in position, and in yaw where they have one (within
        ``sqrt(yaw_gate_chi2)`` of both sigmas and the gate inflation) -- ties: the latest."""
        cfg = self.config
        scale = self.scale_of(segment)
        up_vo = sum(self.keyframes[k].T_vo_cam[:3, :3] @ self.up_axis_cam for k in segment.kf_ids)
        R_level = leveling_rotation(up_vo)
        p_vo = np.stack([self.keyframes[p[0]].T_vo_cam[:3, 3] for p in priors])
        p_world = np.stack([p[1] for p in priors])
        limit_m = cfg.ransac_inlier_threshold_m + np.array([p[2] for p in priors])
        yaw, sigma_yaw = (
            np.array([self.yaw_priors.get(p[0], (np.nan, np.nan))[j] for p in priors])
            for j in (0, 1)
        )
        R_level_cam = np.stack([R_level @ self.keyframes[p[0]].T_vo_cam[:3, :3] for p in priors])
        yaw_level = np.array([yaw_of_R_world_cam(R) for R in R_level_cam])  # [N]
        inflation2 = np.radians(cfg.yaw_gate_inflation_deg) ** 2
        best, best_count = None, 0
        for kf_id, position_world_m, _ in priors:
            if kf_id not in self.yaw_priors:
                continue
            T_vo_cam = self.keyframes[kf_id].T_vo_cam
            yaw_0, sigma_0 = self.yaw_priors[kf_id]
            turn = float(wrap_angle_rad(yaw_0 - yaw_of_R_world_cam(R_level @ T_vo_cam[:3, :3])))
            R_world_vo = rotation_about_z(turn) @ R_level
            t_world_vo = position_world_m - scale * R_world_vo @ T_vo_cam[:3, 3]
            alignment = Sim3Alignment(R_world_vo, t_world_vo, scale, np.zeros(len(priors), bool))
            mask = np.linalg.norm(alignment.apply(p_vo) - p_world, axis=1) < limit_m
            r_yaw = wrap_angle_rad(yaw_level + turn - yaw)  # NaN without a yaw: no say
            var = sigma_yaw**2 + sigma_0**2 + inflation2
            mask &= ~(r_yaw**2 > cfg.yaw_gate_chi2 * var)
            if mask.sum() >= best_count:
                best, best_count = Sim3Alignment(R_world_vo, t_world_vo, scale, mask), mask.sum()
        return best
