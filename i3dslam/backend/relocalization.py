"""The relocalization policy of the back end (pure numpy, no gtsam): when a segment leaves
its alignment to the map for another one, and how it is then re-placed.

* **Relocalization** (``try_relocalize``): within one VO segment the odometry is continuous,
  so the alignment belongs to the whole segment. Its ``history`` -- every prior since it was
  aligned, at most ``relocalize_max_priors`` of them evenly subsampled -- splits into priors
  that agree with the current estimate (within the RANSAC threshold) and those it rejects.
  RANSAC over the rejected ones (once there are ``relocalize_min_priors``) proposes a
  challenger; it wins only when it moves its keyframes at least ``relocalize_min_offset_m``
  and the priors of the history that back it outnumber the agreeing ones
  ``relocalize_support_ratio`` : 1. A consistent burst of wrong
  priors thus loses against the longer history that agrees with the odometry, wherever it
  sits, and a first alignment made from a burst is undone once the consistent majority
  outnumbers it.
  Both consensuses follow the VO's drift: the current one is the smoother's estimate, the
  challenger's grows from its RANSAC core along the segment (``consensus.py``).
  The gate's radius grows with the VO's predicted uncertainty while no prior is accepted,
  so a long burst would pass it one prior at a time; ``demands_refused_shift`` keeps such
  priors for this test instead.
* **Re-alignment** (``realignment``): the winner re-places every keyframe of the segment
  (not a cut: the segment stays one) and the priors of its consensus become the segment's
  prior factors. A new segment starts only where the VO lost tracking. Keyframes before
  the consensus's first prior become ``unsupported`` (not localized): only the VO,
  extrapolated backwards, would place them.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import numpy as np

from .aligner import Prior, SegmentAligner
from .alignment import Sim3Alignment, aligned_pose
from .consensus import grow_consensus, local_offsets
from .state import SegmentRecord

logger = logging.getLogger(__name__)

# A challenger is weighed only once the rejected priors of the history are at least this
# share of what they must outnumber (the graph's priors, some of which the RANSAC threshold,
# tighter than the gate, may count as disagreeing): keeps the cost of healthy updates low.
REJECTED_SHARE_TO_TEST = 0.5


class Relocalizer:
    """Refused runs, challengers and re-alignments of the segments of a ``SegmentAligner``."""

    def __init__(self, aligner: SegmentAligner) -> None:
        self._aligner = aligner
        self.config, self.stats = aligner.config, aligner.stats

    def demands_refused_shift(
        self, segment: SegmentRecord, prior: Prior, centers_now_m: Callable[[list[int]], np.ndarray]
    ) -> bool:
        """Whether ``prior``, though within the gate, moves its keyframe at least
        ``relocalize_min_offset_m`` the way the segment's refused run does: at least
        ``min_inliers_for_alignment`` priors refused since the last one accepted near the
        estimate, whose median residual lies within half of this prior's residual of it
        (the same shift, give or take the VO's drift since). Such a shift was refused while
        the estimate was sure of itself; the gate opens only because the VO's predicted
        uncertainty grows without accepted priors. It is then a relocalization's to decide,
        against the segment's history, not the gate's."""
        cfg = self.config
        run = segment.refused_run
        if len(run) < cfg.min_inliers_for_alignment:
            return False
        residual_m = prior[1] - centers_now_m([prior[0]])[0]
        shift_m = float(np.linalg.norm(residual_m))
        if shift_m < cfg.relocalize_min_offset_m:
            return False
        run_residual_m = np.stack([p[1] for p in run]) - centers_now_m([p[0] for p in run])
        return float(np.linalg.norm(np.median(run_residual_m, axis=0) - residual_m)) < shift_m / 2

    def refuse(self, segment: SegmentRecord, prior: Prior) -> None:
        """Note a prior the gate (or ``demands_refused_shift``) kept out of the graph."""
        segment.refused_run.append(prior)
        del segment.refused_run[: -self.config.relocalize_drift_window]

    def accept(
        self, segment: SegmentRecord, prior: Prior, centers_now_m: Callable[[list[int]], np.ndarray]
    ) -> None:
        """Note a prior taken into the graph: one near the estimate (closer than
        ``relocalize_min_offset_m``) confirms it and ends the refused run."""
        residual_m = prior[1] - centers_now_m([prior[0]])[0]
        if np.linalg.norm(residual_m) < self.config.relocalize_min_offset_m:
            segment.refused_run.clear()

    def try_relocalize(
        self, segment_id: int, centers_now_m: Callable[[list[int]], np.ndarray]
    ) -> Sim3Alignment | None:
        """The alignment that should replace the segment's, or None (see the module
        docstring); ``centers_now_m(kf_ids)`` ``[K, 3]``: the current estimates (m)."""
        cfg = self.config
        segment = self._aligner.segments[segment_id]
        n_rejected = len(segment.history) - segment.n_agreeing
        if n_rejected < REJECTED_SHARE_TO_TEST * cfg.relocalize_support_ratio * segment.n_agreeing:
            return None  # cheap bound: the rejected priors cannot outnumber the agreeing ones
        history = _evenly(segment.history, cfg.relocalize_max_priors)
        kf_ids = [p[0] for p in history]
        p_world = np.stack([p[1] for p in history])
        limit_m = cfg.ransac_inlier_threshold_m + np.array([p[2] for p in history])
        agrees = np.linalg.norm(p_world - centers_now_m(kf_ids), axis=1) < limit_m
        rejected = [p for p, ok in zip(history, agrees) if not ok]
        if len(rejected) < cfg.relocalize_min_priors:
            return None
        min_inliers = min(cfg.min_inliers_for_alignment, cfg.relocalize_min_priors)
        alignment = self._aligner.align(rejected, min_inliers)
        if alignment is None:
            return None
        inliers = [k for (k, _, _), ok in zip(rejected, alignment.inlier_mask) if ok]
        p_vo = np.stack([self._aligner.keyframes[k].T_vo_cam[:3, 3] for k in inliers])
        offset_m = float(
            np.median(np.linalg.norm(alignment.apply(p_vo) - centers_now_m(inliers), axis=1))
        )
        if offset_m < cfg.relocalize_min_offset_m:
            return None
        support, support_new = int(agrees.sum()), int(self._consensus(alignment, history)[0].sum())
        if support_new < cfg.relocalize_support_ratio * support:
            return None
        logger.warning(
            "re-aligning VO segment %d: %d priors agree on a pose %.1f m from the estimate, "
            "against %d that agree with it",
            segment.vo_segment_id,
            support_new,
            offset_m,
            support,
        )
        self.stats.n_relocalizations += 1
        return alignment

    def realignment(
        self, segment_id: int, alignment: Sim3Alignment
    ) -> tuple[dict[int, np.ndarray], list[Prior]]:
        """The segment re-placed by ``alignment``: ``T_world_cam`` ``[4, 4]`` of each of its
        keyframes in the graph (the rigid alignment plus the local drift correction of
        ``consensus.local_offsets``), and the priors of its history that agree with it.

        Keyframes before the first of those priors are ``unsupported`` from now on: no prior
        places them, only the VO extrapolated backwards (as before a first alignment, they
        are not localized); a later re-alignment whose consensus reaches them takes them back.
        """
        segment = self._aligner.segments[segment_id]
        kf_ids = [k for k in segment.kf_ids if self._aligner.keyframes[k].in_graph]
        agrees, residual_m = self._consensus(alignment, segment.history)
        member_kf_ids = np.array([p[0] for p in segment.history])[agrees]
        self._withdraw_before(segment, set(member_kf_ids.tolist()))
        order = np.argsort(member_kf_ids, kind="stable")
        offsets_m = local_offsets(
            np.array(kf_ids),
            member_kf_ids[order],
            residual_m[agrees][order],
            self.config.relocalize_drift_window,
        )
        poses = {}
        for kf_id, offset_m in zip(kf_ids, offsets_m):
            poses[kf_id] = aligned_pose(alignment, self._aligner.keyframes[kf_id].T_vo_cam)
            poses[kf_id][:3, 3] += offset_m
        return poses, [p for p, ok in zip(segment.history, agrees) if ok]

    def _withdraw_before(self, segment: SegmentRecord, supported_kf_ids: set[int]) -> None:
        """Mark the segment's keyframes before the first of ``supported_kf_ids`` unsupported."""
        self._aligner.unsupported.difference_update(segment.kf_ids)
        first = next(i for i, k in enumerate(segment.kf_ids) if k in supported_kf_ids)
        before = [k for k in segment.kf_ids[:first] if self._aligner.keyframes[k].in_graph]
        self._aligner.unsupported.update(before)
        if before:
            logger.warning(
                "VO segment %d: its first %d keyframes lie before any prior that backs the "
                "new alignment and are no longer localized",
                segment.vo_segment_id,
                len(before),
            )

    def _consensus(
        self, alignment: Sim3Alignment, priors: list[Prior]
    ) -> tuple[np.ndarray, np.ndarray]:
        """``[len(priors)]`` bool: the priors that back ``alignment`` along the drifting VO
        (``consensus.grow_consensus``), and their residuals ``[len(priors), 3]`` (m)."""
        cfg = self.config
        kf_ids = np.array([p[0] for p in priors])
        p_vo = np.stack([self._aligner.keyframes[k].T_vo_cam[:3, 3] for k in kf_ids])
        residual_m = np.stack([p[1] for p in priors]) - alignment.apply(p_vo)
        limit_m = cfg.ransac_inlier_threshold_m + np.array([p[2] for p in priors])
        order = np.argsort(kf_ids, kind="stable")  # keyframe ids follow the VO
        agrees = np.zeros(len(priors), dtype=bool)
        agrees[order] = grow_consensus(
            kf_ids[order],
            residual_m[order],
            limit_m[order],
            np.linalg.norm(residual_m[order], axis=1) < limit_m[order],
            cfg.relocalize_drift_window,
        )
        return agrees, residual_m


def _evenly(items: list, at_most: int) -> list:
    """At most ``at_most`` of ``items``, evenly spread, first and last included."""
    if len(items) <= at_most:
        return items
    return [items[i] for i in np.linspace(0, len(items) - 1, at_most).round().astype(int)]
