"""Online fusion of monocular VO keyframes and map-frame position priors with iSAM2.

Design
------
* **Variables**: one ``Similarity3`` ``S_world_cam`` per keyframe (see ``factors``): rotation,
  metric centre and a per-keyframe scale (metres per VO unit). Monocular scale is thereby
  estimated *in the graph* and may drift slowly along a segment, as monocular VO does.
* **Odometry**: ``BetweenFactorSimilarity3`` with the VO step (VO units, scale ratio 1) and
  the VO covariance plus a log-scale random walk (``scale_drift_sigma``; for metric odometry
  ``metric_scale_sigma``, i.e. scale pinned to 1 by the segment anchor).
* **Alignment**: a segment enters the graph only once RANSAC-Umeyama over its buffered
  priors vs its VO positions finds a non-degenerate consensus; that Sim(3) initializes all
  its keyframes from the first inlier prior on, and a weak Sim(3) prior on that keyframe
  fixes the gauge. A camera carried roughly level (``up_axis_cam``: its up axis in the camera
  frame) makes the alignment gravity-aware (yaw + translation + scale: a straight path
  suffices and the path cannot come out upside down), and every ``TILT_EVERY``-th keyframe
  gets a weak tilt factor (``tilt_sigma_deg``) keeping that axis near map ``+z``.
  Keyframes before it, and all keyframes of unaligned segments, are reported as not
  localized. Segments after tracking loss join the map through their priors.
* **Relocalization**: a wrong alignment that priors confirm would never be left, because
  the gate then rejects the right priors. So priors an aligned segment gates out are kept as
  *challengers*; when RANSAC finds a consensus among them that puts their keyframes at least
  ``relocalize_min_offset_m`` from the current estimate and has ``relocalize_support_ratio``
  times more distinct support than the priors accepted over the same keyframes, the segment
  is cut: its later keyframes form a new back-end segment (same VO frame, no odometry link to
  the old part) that starts at the challengers' alignment.
* **Priors**: unary centre factors (a GPSFactor for Sim(3), ``CustomFactor``) with a Cauchy or
  Huber kernel. Each prior on an aligned segment is gated by its Mahalanobis distance to the
  current estimate, with the marginal covariance of that one variable (computed only when a
  prior arrives, so per-update cost stays bounded).
* **Robustness**: QR factorization by default; if iSAM2 still throws (indeterminate system),
  the graph is rebuilt from its factors at the current estimate.
* **Bounded cost**: iSAM2's per-update cost grows with the number of variables even on a
  plain chain, so keyframes older than ``smoother_lag_keyframes`` are marginalized
  (``marginalizeLeaves``) and their estimates frozen (fixed-lag smoothing). ``refine`` runs
  one batch optimization over every factor for offline use (``fuse``).

VO pose refinements that arrive after a keyframe was added are not used (the first
``T_prev_cur`` is kept).
"""

from __future__ import annotations

import bisect
import logging

import gtsam
import numpy as np
from gtsam.symbol_shorthand import X

from ..geometry import Trajectory, invert_pose
from . import factors as F
from .alignment import ransac_umeyama
from .state import BackendError, BackendStats, KeyframeRecord, PositionPrediction, SegmentRecord

logger = logging.getLogger(__name__)

TILT_EVERY = 10  # keyframes per tilt factor


class FusionBackend:
    """iSAM2 Sim(3) pose graph; ``add_keyframe`` / ``add_prior`` buffer, ``update`` solves."""

    def __init__(
        self,
        *,
        robust_kernel: str = "cauchy",
        kernel_param: float = 2.0,
        gate_chi2: float = 16.27,
        gate_inflation_m: float = 2.0,
        metric_scale: bool = False,
        min_priors_for_alignment: int = 6,
        min_inliers_for_alignment: int = 5,
        ransac_inlier_threshold_m: float = 3.0,
        ransac_iterations: int = 200,
        min_spread_ratio: float = 0.03,
        alignment_window: int = 100,
        factorization: str = "QR",
        relinearize_threshold: float = 0.05,
        relinearize_skip: int = 10,
        partial_relinearization_check: bool = True,
        odom_sigma_rot_rad: float = 0.01,
        odom_sigma_trans_rel: float = 0.05,
        odom_sigma_trans_floor: float = 0.01,
        scale_drift_sigma: float = 0.01,
        metric_scale_sigma: float = 1e-4,
        anchor_sigmas: tuple[float, float, float] = (0.5, 10.0, 0.5),
        smoother_lag_keyframes: int = 300,
        up_axis_cam: tuple[float, float, float] | None = (0.0, -1.0, 0.0),
        tilt_sigma_deg: float | None = 10.0,
        max_alignment_rel_std: float = 0.1,
        relocalize: bool = True,
        relocalize_min_offset_m: float = 10.0,
        relocalize_support_ratio: float = 2.0,
    ) -> None:
        self.robust_kernel, self.kernel_param = robust_kernel, kernel_param
        self.gate_chi2, self.gate_inflation_m = gate_chi2, gate_inflation_m
        self.metric_scale = metric_scale
        self.min_priors, self.min_inliers = min_priors_for_alignment, min_inliers_for_alignment
        self.ransac_threshold_m, self.ransac_iterations = (
            ransac_inlier_threshold_m,
            ransac_iterations,
        )
        self.min_spread_ratio, self.alignment_window = min_spread_ratio, alignment_window
        self.odom_sigmas = (odom_sigma_rot_rad, odom_sigma_trans_rel, odom_sigma_trans_floor)
        self.log_scale_sigma = metric_scale_sigma if metric_scale else scale_drift_sigma
        self.anchor_sigmas = anchor_sigmas
        self.lag = smoother_lag_keyframes
        self.up_axis_cam = None if up_axis_cam is None else np.asarray(up_axis_cam, float)
        self._tilt_noise = None
        if self.up_axis_cam is not None and tilt_sigma_deg is not None:
            sigma = np.sin(np.radians(tilt_sigma_deg))
            self._tilt_noise = gtsam.noiseModel.Isotropic.Sigma(2, sigma)
        self.max_alignment_rel_std = max_alignment_rel_std
        self.relocalize = relocalize
        self.relocalize_min_offset_m = relocalize_min_offset_m
        self.relocalize_support_ratio = relocalize_support_ratio
        self._isam_settings = (
            relinearize_threshold,
            relinearize_skip,
            partial_relinearization_check,
        )
        self._factorization = factorization
        self._isam = self._new_isam()
        self._graph = gtsam.NonlinearFactorGraph()  # every factor, for recovery and refinement
        self._keyframes: dict[int, KeyframeRecord] = {}
        self._order: list[int] = []
        self._t_sec_sorted: list[float] = []  # keyframe times, sorted, and their ids
        self._ids_by_t: list[int] = []
        self._segments: dict[int, SegmentRecord] = {}  # back-end segments by their own id
        self._current_segment: dict[int, int] = {}  # VO segment id -> its back-end segment
        self._last_kf_of_vo_segment: dict[int, KeyframeRecord] = {}  # the VO chain
        self._new_factors = gtsam.NonlinearFactorGraph()
        self._new_values = gtsam.Values()
        self._pending_priors: list[tuple[int, np.ndarray, float]] = []
        self._estimate: gtsam.Values | None = None
        self._active: list[int] = []  # keyframes in the smoother, insertion order
        self._frozen: dict[int, gtsam.Similarity3] = {}  # marginalized out: final estimates
        self.stats = BackendStats()

    # ------------------------------------------------------------------ input

    def add_keyframe(
        self,
        kf_id: int,
        t_sec: float,
        segment_id: int,
        *,
        T_vo_cam: np.ndarray | None = None,
        T_prev_cur: np.ndarray | None = None,
        cov_prev_cur: np.ndarray | None = None,
    ) -> None:
        """Add a keyframe: its pose ``T_vo_cam`` ``[4, 4]`` in its segment's VO frame, or its
        motion ``T_prev_cur`` from the segment's previous keyframe (VO units), with optional
        covariance ``[6, 6]`` (Pose3 tangent: rotation rad, translation VO units)."""
        if kf_id in self._keyframes:
            raise ValueError(f"keyframe {kf_id} added twice")
        if segment_id not in self._current_segment:
            self._new_segment(segment_id)
        internal_id = self._current_segment[segment_id]
        segment = self._segments[internal_id]
        last = self._last_kf_of_vo_segment.get(segment_id)
        if T_vo_cam is None and T_prev_cur is None and last is not None:
            raise ValueError("give T_vo_cam or T_prev_cur")
        if last is None:
            T_vo_cam, T_prev_cur = (np.eye(4) if T_vo_cam is None else T_vo_cam), None
        elif T_vo_cam is None:
            T_vo_cam = last.T_vo_cam @ T_prev_cur
        else:
            T_prev_cur = invert_pose(last.T_vo_cam) @ T_vo_cam
        if T_prev_cur is not None and cov_prev_cur is None:
            cov_prev_cur = F.default_vo_cov(T_prev_cur, *self.odom_sigmas)
        kf = KeyframeRecord(
            kf_id, t_sec, internal_id, np.asarray(T_vo_cam, float), T_prev_cur, cov_prev_cur
        )
        self._last_kf_of_vo_segment[segment_id] = kf
        prev = self._keyframes[segment.kf_ids[-1]] if segment.kf_ids else None
        self._keyframes[kf_id] = kf
        self._order.append(kf_id)
        i = bisect.bisect_right(self._t_sec_sorted, t_sec)  # O(1) when added in time order
        self._t_sec_sorted.insert(i, t_sec)
        self._ids_by_t.insert(i, kf_id)
        segment.kf_ids.append(kf_id)
        if segment.aligned:
            self._add_odometry(prev, kf)
        elif segment.pending_alignment is not None:  # the first keyframe after a relocalization
            self._insert_aligned(segment, segment.pending_alignment, start=0)
            segment.pending_alignment = None

    def _new_segment(self, vo_segment_id: int) -> int:
        """Open a back-end segment for VO segment ``vo_segment_id``; later keyframes join it."""
        internal_id = len(self._segments)
        self._segments[internal_id] = SegmentRecord(vo_segment_id)
        self._current_segment[vo_segment_id] = internal_id
        return internal_id

    def add_prior(self, kf_id: int, position_world_m: np.ndarray, sigma_m: float) -> None:
        """A map-frame position prior (m) on keyframe ``kf_id``; gated and used at ``update``."""
        if kf_id not in self._keyframes:
            raise ValueError(f"prior on unknown keyframe {kf_id}")
        if not sigma_m > 0:
            raise ValueError(f"prior sigma must be positive, got {sigma_m}")
        prior = (kf_id, np.asarray(position_world_m, dtype=np.float64).reshape(3), float(sigma_m))
        segment = self._segments[self._keyframes[kf_id].segment_id]
        if segment.aligned:
            self._pending_priors.append(prior)
        else:
            segment.buffered.append(prior)
            segment.dirty = True
            if len(segment.buffered) > self.alignment_window:
                segment.buffered.pop(0)
                self.stats.n_priors_unused += 1

    # ------------------------------------------------------------------ solve

    def update(self) -> None:
        """Align segments that can be, insert new keyframes, gate and insert new priors."""
        for segment_id, segment in self._segments.items():
            if segment.dirty and len(segment.buffered) >= self.min_priors:
                self._try_align(segment_id, segment)
            segment.dirty = False
        if self._new_values.size() or self._new_factors.size():
            self._solve()
        if self._pending_priors:
            challenged = set()
            for prior in self._pending_priors:
                kf_id, p_world, sigma_m = prior
                segment_id = self._keyframes[kf_id].segment_id
                usable = self._keyframes[kf_id].in_graph and kf_id not in self._frozen
                if usable and self._passes_gate(kf_id, p_world, sigma_m):
                    self._add_prior_factor(kf_id, p_world, sigma_m)
                    self._segments[segment_id].accepted_kf_ids.append(kf_id)
                elif usable:
                    self.stats.n_priors_gated_out += 1
                    self._segments[segment_id].challengers.append(prior)
                    challenged.add(segment_id)
                else:  # before the segment's first inlier prior, or already marginalized
                    self.stats.n_priors_unused += 1
            self._pending_priors = []
            if self._new_factors.size():
                self._solve()
            if self.relocalize:
                for segment_id in challenged:
                    self._try_relocalize(segment_id)
        if self.lag and len(self._active) > self.lag + max(50, self.lag // 4):
            self._marginalize_old()

    def _marginalize_old(self) -> None:
        """Fixed lag: freeze and marginalize keyframes older than the last ``lag`` (keeping
        each segment's newest), which keeps the Bayes tree, hence the update cost, bounded."""
        newest = {s.kf_ids[-1] for s in self._segments.values() if s.kf_ids}
        old = [k for k in self._active[: -self.lag] if k not in newest]
        keys = gtsam.KeyList()
        for k in old:
            keys.push_back(X(k))
        estimates = {k: self._isam.calculateEstimateSimilarity3(X(k)) for k in old}
        try:
            self._isam.marginalizeLeaves(keys)
        except RuntimeError as exc:  # not leaves (unusual ordering): retry at a later update
            logger.debug("marginalization postponed: %s", str(exc).splitlines()[0])
            return
        self._frozen.update(estimates)
        old_set = set(old)
        self._active = [k for k in self._active if k not in old_set]
        self._estimate = None

    def _solve(self) -> None:
        try:
            self._isam.update(self._new_factors, self._new_values)
        except RuntimeError as exc:  # e.g. "Indeterminate linear system detected"
            self.stats.n_recoveries += 1
            logger.warning(
                "iSAM2 update failed (%s); rebuilding the graph", str(exc).splitlines()[0]
            )
            self._rebuild()
        self._new_factors = gtsam.NonlinearFactorGraph()
        self._new_values = gtsam.Values()
        self._estimate = None

    def _rebuild(self) -> None:
        values = (
            gtsam.Values(self._isam.calculateEstimate()) if self._isam.size() else gtsam.Values()
        )
        for key in self._new_values.keys():
            if not values.exists(key):
                values.insert(key, self._new_values.atSimilarity3(key))
        for kf_id, S in self._frozen.items():
            values.insert(X(kf_id), S)
        self._frozen, self._active = {}, [k for k in self._order if values.exists(X(k))]
        self._factorization = "QR"  # the robust choice; keep it from now on
        self._isam = self._new_isam()
        try:
            self._isam.update(self._graph, values)
        except RuntimeError as exc:
            raise BackendError(f"factor graph is degenerate even after a rebuild: {exc}") from exc

    def _new_isam(self) -> gtsam.ISAM2:
        params = gtsam.ISAM2Params()
        params.setFactorization(self._factorization)
        params.setRelinearizeThreshold(self._isam_settings[0])
        params.relinearizeSkip = self._isam_settings[1]
        params.enablePartialRelinearizationCheck = self._isam_settings[2]
        params.findUnusedFactorSlots = True
        return gtsam.ISAM2(params)

    def _push(self, factor: gtsam.NonlinearFactor) -> None:
        self._new_factors.push_back(factor)
        self._graph.push_back(factor)

    def _initial_guess(self, kf_id: int) -> gtsam.Similarity3:
        key = X(kf_id)
        if self._new_values.exists(key):
            return self._new_values.atSimilarity3(key)
        if kf_id in self._frozen:
            return self._frozen[kf_id]
        return self._isam.calculateEstimateSimilarity3(key)

    def _add_odometry(self, prev: KeyframeRecord, kf: KeyframeRecord) -> None:
        measured = F.sim3_from_vo_step(kf.T_prev_cur)
        self._new_values.insert(X(kf.kf_id), self._initial_guess(prev.kf_id).compose(measured))
        noise = F.between_noise(kf.cov_prev_cur, self.log_scale_sigma)
        self._push(gtsam.BetweenFactorSimilarity3(X(prev.kf_id), X(kf.kf_id), measured, noise))
        self._mark_in_graph(kf)

    def _mark_in_graph(self, kf: KeyframeRecord) -> None:
        # Gravity is a weak, global constraint: one tilt factor every TILT_EVERY keyframes
        # holds the chain level at a fraction of the cost of a Python factor per keyframe.
        if self._tilt_noise is not None and len(self._active) % TILT_EVERY == 0:
            self._push(F.up_direction_factor(X(kf.kf_id), self.up_axis_cam, self._tilt_noise))
        kf.in_graph = True
        self._active.append(kf.kf_id)

    def _add_prior_factor(self, kf_id: int, p_world: np.ndarray, sigma_m: float) -> None:
        noise = F.robust_noise(
            gtsam.noiseModel.Isotropic.Sigma(3, sigma_m), self.robust_kernel, self.kernel_param
        )
        self._push(F.position_prior_factor(X(kf_id), p_world, noise))
        self.stats.n_priors_accepted += 1

    def _passes_gate(self, kf_id: int, p_world: np.ndarray, sigma_m: float) -> bool:
        prediction = self.predicted_position(kf_id)
        r = p_world - prediction.position_world_m
        S = prediction.cov_world_m2 + (sigma_m**2 + self.gate_inflation_m**2) * np.eye(3)
        return float(r @ np.linalg.solve(S, r)) <= self.gate_chi2

    def _align(self, priors: list[tuple[int, np.ndarray, float]]):
        """RANSAC alignment (``Sim3Alignment`` or None) of the VO positions of the priors'
        keyframes to the priors."""
        kf_ids = [p[0] for p in priors]
        p_vo = np.stack([self._keyframes[k].T_vo_cam[:3, 3] for k in kf_ids])
        p_world = np.stack([p[1] for p in priors])
        sigma_m = np.array([p[2] for p in priors])
        up_vo = None
        if self.up_axis_cam is not None:  # mean up axis of the cameras, in the VO frame
            up_vo = sum(self._keyframes[k].T_vo_cam[:3, :3] @ self.up_axis_cam for k in kf_ids)
        return ransac_umeyama(
            p_vo, p_world, sigma_m, threshold_m=self.ransac_threshold_m,
            iterations=self.ransac_iterations, min_inliers=self.min_inliers,
            min_spread_ratio=self.min_spread_ratio, with_scale=not self.metric_scale,
            up_vo=up_vo, max_rel_std=self.max_alignment_rel_std,
        )  # fmt: skip

    def _try_align(self, segment_id: int, segment: SegmentRecord) -> None:
        alignment = self._align(segment.buffered)
        if alignment is None:
            return
        logger.info(
            "segment %d aligned: scale %.3f m/unit, %d/%d priors agree",
            segment_id, alignment.scale, alignment.n_inliers, len(segment.buffered),
        )  # fmt: skip
        position_in_segment = {k: i for i, k in enumerate(segment.kf_ids)}
        inliers = [p for p, ok in zip(segment.buffered, alignment.inlier_mask) if ok]
        start = min(position_in_segment[kf_id] for kf_id, _, _ in inliers)
        self._insert_aligned(segment, alignment, start)
        for (kf_id, p_world_i, sigma_i), inlier in zip(segment.buffered, alignment.inlier_mask):
            if inlier and self._keyframes[kf_id].in_graph:
                self._add_prior_factor(kf_id, p_world_i, sigma_i)
                segment.accepted_kf_ids.append(kf_id)
            elif self._keyframes[kf_id].in_graph:
                self.stats.n_priors_ransac_out += 1
            else:
                self.stats.n_priors_unused += 1
        segment.buffered = []

    def _insert_aligned(self, segment: SegmentRecord, alignment, start: int) -> None:
        """Put the segment's keyframes from its ``start``-th on into the graph: the first at
        ``alignment`` with a weak Sim(3) anchor (the gauge), the rest chained by VO."""
        segment.aligned, segment.alignment_scale = True, alignment.scale
        T_world_vo = np.eye(4)
        T_world_vo[:3, :3], T_world_vo[:3, 3] = alignment.R_world_vo, alignment.t_world_vo
        for i, kf_id in enumerate(segment.kf_ids[start:]):
            kf = self._keyframes[kf_id]
            if i == 0:
                T_world_cam = T_world_vo @ kf.T_vo_cam
                T_world_cam[:3, 3] = alignment.apply(kf.T_vo_cam[:3, 3][None])[0]
                S0 = F.sim3_from_pose(T_world_cam, alignment.scale)
                self._new_values.insert(X(kf_id), S0)
                self._push(gtsam.PriorFactorSimilarity3(X(kf_id), S0, self._anchor_noise(S0)))
                self._mark_in_graph(kf)
            else:
                self._add_odometry(self._keyframes[segment.kf_ids[start + i - 1]], kf)

    def _try_relocalize(self, segment_id: int) -> None:
        """Cut the segment when its gated-out priors agree on another alignment (see the
        module docstring); the next keyframe of its VO segment starts at that alignment."""
        segment = self._segments[segment_id]
        segment.challengers = segment.challengers[-self.alignment_window :]
        if len(segment.challengers) < self.min_priors:
            return
        alignment = self._align(segment.challengers)
        if alignment is None:
            return
        inliers = [k for (k, _, _), ok in zip(segment.challengers, alignment.inlier_mask) if ok]
        p_vo = np.stack([self._keyframes[k].T_vo_cam[:3, 3] for k in inliers])
        p_now = np.stack([F.center_of(self._initial_guess(k)) for k in inliers])
        offset_m = float(np.median(np.linalg.norm(alignment.apply(p_vo) - p_now, axis=1)))
        support = sum(1 for k in segment.accepted_kf_ids if k >= min(inliers))
        segment.accepted_kf_ids = [k for k in segment.accepted_kf_ids if k >= min(inliers)]
        if offset_m < self.relocalize_min_offset_m:
            return
        if alignment.n_inliers < self.relocalize_support_ratio * support:
            return
        logger.warning(
            "relocalizing VO segment %d: %d rejected priors agree on a pose %.1f m from the "
            "estimate (%d priors accepted meanwhile)",
            segment.vo_segment_id, alignment.n_inliers, offset_m, support,
        )  # fmt: skip
        self.stats.n_relocalizations += 1
        segment.challengers = []
        new_id = self._new_segment(segment.vo_segment_id)
        self._segments[new_id].pending_alignment = alignment

    def _anchor_noise(self, S0: gtsam.Similarity3) -> gtsam.noiseModel.Base:
        rot, trans_m, log_scale = self.anchor_sigmas
        if self.metric_scale:
            log_scale = self.log_scale_sigma
        return gtsam.noiseModel.Diagonal.Sigmas(
            np.array([rot] * 3 + [trans_m / S0.scale()] * 3 + [log_scale])
        )

    # ------------------------------------------------------------------ output

    def is_localized(self, kf_id: int) -> bool:
        """True once the keyframe is in the graph and the graph has been solved with it."""
        return kf_id in self._frozen or self._isam.valueExists(X(kf_id))

    def pose(self, kf_id: int) -> np.ndarray | None:
        """Current ``T_world_cam`` ``[4, 4]`` (metric, map frame) or None if not localized."""
        if not self.is_localized(kf_id):
            return None
        return F.pose_from_sim3(self._initial_guess(kf_id))

    def predicted_position(
        self, kf_id: int | None = None, *, t_sec: float | None = None
    ) -> PositionPrediction | None:
        """Where keyframe ``kf_id`` (or the latest keyframe at or before ``t_sec``) is, for
        retrieval gating; None when it is not localized (the retrieval should be global).

        Keyframes added since the last ``update`` are predicted by chaining VO from their
        predecessor, adding each step's translation variance (approximate); marginalized
        keyframes borrow the covariance of their segment's oldest keyframe still solved.
        """
        if kf_id is None:
            i = bisect.bisect_right(self._t_sec_sorted, t_sec)
            if i == 0:
                return None
            kf_id = self._ids_by_t[i - 1]
        kf = self._keyframes[kf_id]
        if not kf.in_graph:
            return None
        segment = self._segments[kf.segment_id]
        extra_m2, solved = 0.0, kf
        while not self.is_localized(solved.kf_id):  # inserted, not yet solved: chain back
            position = segment.kf_ids.index(solved.kf_id)
            if position == 0:  # a relocalized segment's anchor, not yet solved
                anchor_m2 = self.anchor_sigmas[1] ** 2 + extra_m2
                return PositionPrediction(F.center_of(self._initial_guess(kf_id)),
                                          anchor_m2 * np.eye(3))  # fmt: skip
            S = self._new_values.atSimilarity3(X(solved.kf_id))
            extra_m2 += S.scale() ** 2 * float(np.trace(solved.cov_prev_cur[3:, 3:])) / 3.0
            solved = self._keyframes[segment.kf_ids[position - 1]]
        if solved.kf_id in self._frozen:
            solved = self._keyframes[next(k for k in segment.kf_ids if k not in self._frozen)]
        key = X(solved.kf_id)
        cov_tangent = self._isam.marginalCovariance(key)
        cov_m2 = F.position_cov_m2(self._isam.calculateEstimateSimilarity3(key), cov_tangent)
        return PositionPrediction(
            F.center_of(self._initial_guess(kf_id)), cov_m2 + extra_m2 * np.eye(3)
        )

    def _all_values(self) -> dict[int, gtsam.Similarity3]:
        if self._estimate is None:
            self._estimate = self._isam.calculateEstimate()
        out = {k: S for k, S in self._frozen.items()}
        for k in self._active:
            if self._estimate.exists(X(k)):
                out[k] = self._estimate.atSimilarity3(X(k))
        return out

    def estimate(self) -> dict[int, np.ndarray]:
        """``kf_id -> T_world_cam`` ``[4, 4]`` of every localized keyframe (costs O(N))."""
        return {k: T for k, (T, _) in self.estimate_with_scale().items()}

    def estimate_with_scale(self) -> dict[int, tuple[np.ndarray, float]]:
        """``kf_id -> (T_world_cam [4, 4], metres per VO unit)`` of every localized keyframe."""
        return {k: (F.pose_from_sim3(S), S.scale()) for k, S in self._all_values().items()}

    def trajectory(self) -> tuple[Trajectory, np.ndarray]:
        """Localized keyframes as a map-frame ``Trajectory`` (time order) and the bool mask
        ``[N]`` over all keyframes in the order they were added."""
        poses = self.estimate()
        mask = np.array([k in poses for k in self._order], dtype=bool)
        ids = sorted(poses, key=lambda k: self._keyframes[k].t_sec)
        T = np.stack([poses[k] for k in ids]) if ids else np.zeros((0, 4, 4))
        return Trajectory(np.array([self._keyframes[k].t_sec for k in ids]), T), mask

    def scales(self) -> dict[int, float]:
        """Median estimated metres per VO unit of each aligned VO segment (its part after
        the last relocalization)."""
        values = self._all_values()
        out = {}
        for segment in self._segments.values():  # in creation order: later parts win
            s = [values[k].scale() for k in segment.kf_ids if k in values]
            if s:
                out[segment.vo_segment_id] = float(np.median(s))
        return out

    def alignment_scales(self) -> dict[int, float]:
        """Metres per VO unit found by each VO segment's (latest) alignment."""
        return {s.vo_segment_id: s.alignment_scale for s in self._segments.values() if s.aligned}

    def alignment_scale_of(self, kf_id: int) -> float | None:
        """Metres per VO unit of the alignment of keyframe ``kf_id``'s back-end segment."""
        return self._segments[self._keyframes[kf_id].segment_id].alignment_scale

    def same_alignment(self, kf_a: int, kf_b: int) -> bool:
        """True when two keyframes lie in one back-end segment (one alignment to the map,
        chained by odometry): not across tracking loss, nor across a relocalization."""
        return self._keyframes[kf_a].segment_id == self._keyframes[kf_b].segment_id

    def refine(self, max_iterations: int = 20) -> None:
        """Batch Levenberg-Marquardt over the whole graph (all factors, none marginalized)
        from the current estimate, then restart iSAM2 there: O(N), for offline use."""
        self.update()
        initial = gtsam.Values()
        for k, S in self._all_values().items():
            initial.insert(X(k), S)
        if not initial.size():
            return
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(max_iterations)
        values = gtsam.LevenbergMarquardtOptimizer(self._graph, initial, params).optimize()
        self._isam = self._new_isam()
        self._isam.update(self._graph, values)
        self._frozen, self._active = {}, [k for k in self._order if values.exists(X(k))]
        self._estimate = None
