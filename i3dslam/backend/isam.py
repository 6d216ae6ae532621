"""Online fusion of monocular VO keyframes and map-frame position priors with iSAM2.

``FusionBackend(config, metric_scale)`` puts two parts together:

* ``SegmentAligner`` (``aligner.py``, numpy): keyframes in their VO frames, segments, when a
  segment is aligned to the map (RANSAC-Umeyama over its buffered priors, gravity-aware with
  ``up_axis_cam``) and when a wrong alignment is left (relocalization: the whole VO segment
  is re-aligned, ``Sim3Smoother.reseat``, when the priors it rejects outnumber those that
  agree with it: ``Relocalizer``, ``relocalization.py``).
* ``Sim3Smoother`` (``smoother.py``, gtsam): the Sim(3) graph of ``S_world_cam`` per keyframe
  -- VO steps with a log-scale random walk (``scale_drift_sigma``; ``metric_scale_sigma`` for
  metric odometry), a weak anchor per aligned segment, robust position priors, tilt factors
  -- its iSAM2 updates, recovery and fixed lag.

The back end's own policy sits here: a segment enters the graph from its first inlier prior
on (earlier keyframes, and all keyframes of unaligned segments, are not localized); each
prior on an aligned segment is gated by its Mahalanobis distance to the current estimate
(``gate_chi2``, the marginal covariance of that one variable plus the prior's sigma and
``gate_inflation_m``, and ``drift_growth_per_m`` times the distance since the segment's last
prior near the estimate: VO drift its covariances miss); a prior within the gate that
demands the shift the segment has been refusing (``Relocalizer.demands_refused_shift``: the
gate opened only because no prior was accepted for a while) is refused too; accepted or
refused, each joins its segment's history, the evidence a relocalization weighs. After a
re-alignment, keyframes before the first prior that backs it are no longer localized. A
prior's yaw (4-DoF priors) enters only with its accepted position, through a gate of its own
(``yaw_gate_chi2``); a keyframe's measured scale (``add_scale``: camera height, map ranges)
becomes a log-scale prior.

Keyframes enter with their VO motion as first reported; refinements that arrive later are
not used.
"""

from __future__ import annotations

import numpy as np

from ..geometry import Trajectory, wrap_angle_rad, yaw_of_R_world_cam
from . import factors as F
from .aligner import AlignmentDecision, SegmentAligner
from .alignment import aligned_pose
from .config import BackendConfig
from .relocalization import Relocalizer
from .smoother import Sim3Smoother
from .state import BackendStats, KeyframeRecord, PositionPrediction, SegmentRecord


class FusionBackend:
    """iSAM2 Sim(3) pose graph; ``add_keyframe`` / ``add_prior`` buffer, ``update`` solves."""

    def __init__(self, config: BackendConfig, metric_scale: bool = False) -> None:
        self.config, self.metric_scale = config, metric_scale
        self.stats = BackendStats()
        self._aligner = SegmentAligner(config, metric_scale, self.stats)
        self._relocalizer = Relocalizer(self._aligner)
        self._smoother = Sim3Smoother(config, metric_scale, self.stats)
        self._pending_priors: list[tuple[int, np.ndarray, float]] = []
        self._scaled_segments: set[int] = set()  # back-end segments with a scale prior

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
        metres_per_unit: float | None = None,
    ) -> None:
        """Add a keyframe: its pose ``T_vo_cam`` ``[4, 4]`` in its segment's VO frame, or its
        motion ``T_prev_cur`` from the segment's previous keyframe (VO units), with optional
        covariance ``[6, 6]`` (Pose3 tangent: rotation rad, translation VO units).
        ``metres_per_unit``: the VO scale measured at this keyframe (the carrying height over
        the VO's camera height), a log-scale prior of sigma ``height_scale_sigma`` in the
        graph and what lets one prior with a yaw align its segment."""
        cfg = self.config
        if metres_per_unit is not None and not metres_per_unit > 0:
            raise ValueError(f"metres_per_unit must be positive, got {metres_per_unit}")
        kf, prev = self._aligner.add_keyframe(
            kf_id,
            t_sec,
            segment_id,
            T_vo_cam,
            T_prev_cur,
            lambda T: F.default_vo_cov(
                T, cfg.odom_sigma_rot_rad, cfg.odom_sigma_trans_rel, cfg.odom_sigma_trans_floor
            ),
            cov_prev_cur,
        )
        self._smoother.track(kf_id)
        segment = self._aligner.segments[kf.segment_id]
        if metres_per_unit is not None:
            self.add_scale(kf_id, metres_per_unit, cfg.height_scale_sigma)
        if segment.aligned:
            self._add_odometry(prev, kf)

    def add_scale(self, kf_id: int, metres_per_unit: float, sigma_log: float) -> None:
        """The VO scale measured at keyframe ``kf_id`` (metres per VO unit: the camera height,
        or the map's ranges against the VO's points) with its log-scale sigma: what lets one
        prior with a yaw align an unaligned segment, and its first such measurement becomes
        a log-scale prior when the segment enters the graph."""
        if not metres_per_unit > 0 or not sigma_log > 0:
            raise ValueError(f"scale {metres_per_unit} and sigma {sigma_log} must be positive")
        if kf_id not in self._aligner.keyframes:
            raise ValueError(f"scale on unknown keyframe {kf_id}")
        self._aligner.scales[kf_id] = (float(metres_per_unit), float(sigma_log))
        segment = self._aligner.segments[self._aligner.keyframes[kf_id].segment_id]
        segment.dirty = not segment.aligned  # buffered priors may align now

    def keyframe_time(self, kf_id: int) -> float:
        """Time (s) of keyframe ``kf_id``."""
        return self._aligner.keyframes[kf_id].t_sec

    def add_prior(
        self,
        kf_id: int,
        position_world_m: np.ndarray,
        sigma_m: float,
        yaw_world_rad: float | None = None,
        sigma_yaw_rad: float | None = None,
    ) -> None:
        """A map-frame position prior (m) on keyframe ``kf_id``, optionally with the camera's
        yaw (rad, ``geometry.yaw_of_R_world_cam``): a 4-DoF prior; gated (position, then yaw)
        and used at ``update``."""
        if kf_id not in self._aligner.keyframes:
            raise ValueError(f"prior on unknown keyframe {kf_id}")
        if not sigma_m > 0:
            raise ValueError(f"prior sigma must be positive, got {sigma_m}")
        if yaw_world_rad is not None:
            if sigma_yaw_rad is None or not sigma_yaw_rad > 0:
                raise ValueError(f"yaw prior sigma must be positive, got {sigma_yaw_rad}")
            self._aligner.yaw_priors[kf_id] = (float(yaw_world_rad), float(sigma_yaw_rad))
        prior = (kf_id, np.asarray(position_world_m, dtype=np.float64).reshape(3), float(sigma_m))
        if self._aligner.buffer_prior(prior):
            self._pending_priors.append(prior)

    # ------------------------------------------------------------------ solve

    def update(self) -> None:
        """Align segments that can be, insert new keyframes, gate and insert new priors."""
        for segment, decision in self._aligner.alignments_due():
            self._enter_graph(segment, decision)
        if self._smoother.has_new:
            self._smoother.solve()
        if self._pending_priors:
            challenged = set()
            for prior in self._pending_priors:
                kf_id, p_world, sigma_m = prior
                kf = self._aligner.keyframes[kf_id]
                if (
                    not kf.in_graph
                    or self._smoother.is_frozen(kf_id)
                    or kf_id in self._aligner.unsupported
                ):
                    self.stats.n_priors_unused += 1  # before the segment's start, or marginalized
                    continue
                segment = self._aligner.segments[kf.segment_id]
                segment.history.append(prior)
                if self._passes_gate(kf_id, p_world, sigma_m):
                    held = self._relocalizer.demands_refused_shift(
                        segment, prior, self._centers_now_m
                    )
                    if not held:
                        self._relocalizer.accept(segment, prior, self._centers_now_m)
                        self._add_prior(segment, prior)
                        continue
                    self.stats.n_priors_held += 1
                self.stats.n_priors_gated_out += 1
                self._relocalizer.refuse(segment, prior)
                challenged.add(kf.segment_id)
            self._pending_priors = []
            if self._smoother.has_new_factors:
                self._smoother.solve()
            if self.config.relocalize:
                for segment_id in challenged:
                    alignment = self._relocalizer.try_relocalize(segment_id, self._centers_now_m)
                    if alignment is not None:
                        self._realign(segment_id, alignment)
        newest = {s.kf_ids[-1] for s in self._aligner.segments.values() if s.kf_ids}
        self._smoother.marginalize_old(keep=newest)

    def _enter_graph(self, segment: SegmentRecord, decision: AlignmentDecision) -> None:
        """Insert an aligned segment and its buffered priors (the inliers become factors)."""
        self._insert_aligned(segment, decision.alignment, decision.start)
        for prior, inlier in zip(decision.priors, decision.inlier_mask):
            if not self._aligner.keyframes[prior[0]].in_graph:
                self.stats.n_priors_unused += 1
                continue
            segment.history.append(prior)
            if inlier:
                self._add_prior(segment, prior)
            else:
                self.stats.n_priors_ransac_out += 1

    def _realign(self, segment_id: int, alignment) -> None:
        """Re-place the whole segment by ``alignment``, with the priors that agree with it."""
        poses, priors = self._relocalizer.realignment(segment_id, alignment)
        first = next(iter(poses))
        self._smoother.reseat(
            {k: F.sim3_from_pose(T, alignment.scale) for k, T in poses.items()}, first
        )
        for prior in priors:
            self._smoother.add_position_prior(*prior)
        segment = self._aligner.segments[segment_id]
        segment.last_accepted_kf = max(p[0] for p in priors) if priors else None
        segment.alignment_scale, segment.n_agreeing = alignment.scale, len(priors)
        segment.refused_run.clear()
        self._smoother.solve()

    def _insert_aligned(self, segment: SegmentRecord, alignment, start: int) -> None:
        """Put the segment's keyframes from its ``start``-th on into the graph: the first at
        ``alignment`` with a weak Sim(3) anchor (the gauge), the rest chained by VO."""
        segment.aligned, segment.alignment_scale = True, alignment.scale
        keyframes = self._aligner.keyframes
        for i, kf_id in enumerate(segment.kf_ids[start:]):
            kf = keyframes[kf_id]
            if i == 0:
                T_world_cam = aligned_pose(alignment, kf.T_vo_cam)
                self._smoother.add_anchor(kf_id, T_world_cam, alignment.scale)
                kf.in_graph = True
                self._add_scale_prior(kf_id)
            else:
                self._add_odometry(keyframes[segment.kf_ids[start + i - 1]], kf)

    def _add_odometry(self, prev: KeyframeRecord, kf: KeyframeRecord) -> None:
        self._smoother.add_odometry(prev.kf_id, kf.kf_id, kf.T_prev_cur, kf.cov_prev_cur)
        kf.in_graph = True
        self._add_scale_prior(kf.kf_id)

    def _add_prior(self, segment: SegmentRecord, prior) -> None:
        """An accepted prior into the graph: its position, then its yaw if it has one. One
        near the estimate (closer than ``relocalize_min_offset_m``) confirms it: the drift
        growth of the predictions restarts there."""
        residual_m = prior[1] - self._centers_now_m([prior[0]])[0]
        if np.linalg.norm(residual_m) < self.config.relocalize_min_offset_m:
            segment.last_accepted_kf = prior[0]
        self._smoother.add_position_prior(*prior)
        segment.n_agreeing += 1
        self._add_yaw_prior(prior[0])

    def _add_scale_prior(self, kf_id: int) -> None:
        """On the first keyframe of a back-end segment that has a measured scale
        (``add_scale``), the segment's median measured scale (the one its single-shot
        alignment used) as a log-scale prior of that keyframe's sigma: it sets the scale at
        the first fix, and the position priors that follow (more, and unbiased) refine it."""
        scale = self._aligner.scales.get(kf_id)
        segment_id = self._aligner.keyframes[kf_id].segment_id
        if scale is None or self.metric_scale or segment_id in self._scaled_segments:
            return
        self._scaled_segments.add(segment_id)
        median = self._aligner.scale_of(self._aligner.segments[segment_id])
        self._smoother.add_scale_prior(kf_id, median, scale[1])

    def _add_yaw_prior(self, kf_id: int) -> None:
        """The yaw that came with the keyframe's accepted position prior, if it passes its
        own gate: ``wrap(yaw - estimate)^2 / (sigma^2 + marginal^2 + inflation^2)``."""
        yaw = self._aligner.yaw_priors.get(kf_id)
        if yaw is None:
            return
        yaw_world_rad, sigma_yaw_rad = yaw
        smoother = self._smoother
        S = smoother.guess(kf_id)
        r = float(wrap_angle_rad(yaw_of_R_world_cam(S.rotation().matrix()) - yaw_world_rad))
        marginal = smoother.yaw_sigma_rad(kf_id) if smoother.is_solved(kf_id) else 0.0
        inflation = np.radians(self.config.yaw_gate_inflation_deg)
        if r**2 > self.config.yaw_gate_chi2 * (sigma_yaw_rad**2 + marginal**2 + inflation**2):
            self.stats.n_yaw_priors_gated_out += 1
            return
        smoother.add_yaw_prior(kf_id, yaw_world_rad, sigma_yaw_rad)

    def _passes_gate(self, kf_id: int, p_world: np.ndarray, sigma_m: float) -> bool:
        prediction = self.predicted_position(kf_id)
        r = p_world - prediction.position_world_m
        S = prediction.cov_world_m2 + (sigma_m**2 + self.config.gate_inflation_m**2) * np.eye(3)
        return float(r @ np.linalg.solve(S, r)) <= self.config.gate_chi2

    def _centers_now_m(self, kf_ids: list[int]) -> np.ndarray:
        return np.stack([F.center_of(self._smoother.guess(k)) for k in kf_ids])

    def refine(self, max_iterations: int = 20) -> None:
        """Batch Levenberg-Marquardt over the whole graph (all factors, none marginalized)
        from the current estimate, then restart iSAM2 there: O(N), for offline use."""
        self.update()
        self._smoother.refine(max_iterations)

    # ------------------------------------------------------------------ output

    def is_localized(self, kf_id: int) -> bool:
        """True once the keyframe is in the graph and the graph has been solved with it, and
        unless a re-alignment left it before its segment's first supporting prior."""
        return self._smoother.is_solved(kf_id) and kf_id not in self._aligner.unsupported

    def pose(self, kf_id: int) -> np.ndarray | None:
        """Current ``T_world_cam`` ``[4, 4]`` (metric, map frame) or None if not localized."""
        if not self.is_localized(kf_id):
            return None
        return F.pose_from_sim3(self._smoother.guess(kf_id))

    def metres_per_unit(self, kf_id: int) -> float | None:
        """Metres per VO unit at keyframe ``kf_id``: the scale of its current Sim(3)
        estimate (None if not localized)."""
        if not self.is_localized(kf_id):
            return None
        return float(self._smoother.guess(kf_id).scale())

    def predicted_position(
        self, kf_id: int | None = None, *, t_sec: float | None = None
    ) -> PositionPrediction | None:
        """Where keyframe ``kf_id`` (or the latest keyframe at or before ``t_sec``) is, for
        retrieval's search radius and the gate; None when it is not localized.

        Keyframes added since the last ``update`` are predicted by chaining VO from their
        predecessor, adding each step's translation variance (approximate); marginalized
        keyframes borrow the covariance of their segment's oldest keyframe still solved.
        """
        if kf_id is None:
            kf_id = self._aligner.latest_at(t_sec)
            if kf_id is None:
                return None
        keyframes, smoother = self._aligner.keyframes, self._smoother
        kf = keyframes[kf_id]
        if not kf.in_graph or kf_id in self._aligner.unsupported:
            return None
        segment = self._aligner.segments[kf.segment_id]
        extra_m2, solved = 0.0, kf
        while not smoother.is_solved(solved.kf_id):  # inserted, not yet solved: chain back
            position = segment.kf_ids.index(solved.kf_id)
            S = smoother.guess(solved.kf_id)
            extra_m2 += S.scale() ** 2 * float(np.trace(solved.cov_prev_cur[3:, 3:])) / 3.0
            solved = keyframes[segment.kf_ids[position - 1]]
        if smoother.is_frozen(solved.kf_id):
            solved = keyframes[next(k for k in segment.kf_ids if not smoother.is_frozen(k))]
        cov_m2 = smoother.position_cov_m2(solved.kf_id)
        center_m = F.center_of(smoother.guess(kf_id))
        last = segment.last_accepted_kf
        if self.config.drift_growth_per_m > 0 and last is not None and last in keyframes:
            travelled_m = float(np.linalg.norm(center_m - F.center_of(smoother.guess(last))))
            extra_m2 += (self.config.drift_growth_per_m * travelled_m) ** 2
        return PositionPrediction(center_m, cov_m2 + extra_m2 * np.eye(3))

    def estimate(self) -> dict[int, np.ndarray]:
        """``kf_id -> T_world_cam`` ``[4, 4]`` of every localized keyframe (costs O(N))."""
        return {k: T for k, (T, _) in self.estimate_with_scale().items()}

    def estimate_with_scale(self) -> dict[int, tuple[np.ndarray, float]]:
        """``kf_id -> (T_world_cam [4, 4], metres per VO unit)`` of every localized keyframe."""
        unsupported = self._aligner.unsupported
        return {
            k: (F.pose_from_sim3(S), S.scale())
            for k, S in self._smoother.values().items()
            if k not in unsupported
        }

    def trajectory(self) -> tuple[Trajectory, np.ndarray]:
        """Localized keyframes as a map-frame ``Trajectory`` (time order) and the bool mask
        ``[N]`` over all keyframes in the order they were added."""
        poses = self.estimate()
        keyframes = self._aligner.keyframes
        mask = np.array([k in poses for k in self._aligner.order], dtype=bool)
        ids = sorted(poses, key=lambda k: keyframes[k].t_sec)
        T = np.stack([poses[k] for k in ids]) if ids else np.zeros((0, 4, 4))
        return Trajectory(np.array([keyframes[k].t_sec for k in ids]), T), mask

    def scales(self) -> dict[int, float]:
        """Median estimated metres per VO unit of each aligned VO segment."""
        values = self._smoother.values()
        out = {}
        for segment in self._aligner.segments.values():  # in creation order: later parts win
            s = [values[k].scale() for k in segment.kf_ids if k in values]
            if s:
                out[segment.vo_segment_id] = float(np.median(s))
        return out

    def alignment_scales(self) -> dict[int, float]:
        """Metres per VO unit found by each VO segment's latest (re-)alignment."""
        segments = self._aligner.segments.values()
        return {s.vo_segment_id: s.alignment_scale for s in segments if s.aligned}

    def alignment_scale_of(self, kf_id: int) -> float | None:
        """Metres per VO unit of the alignment of keyframe ``kf_id``'s back-end segment."""
        return self._aligner.segment_of(kf_id).alignment_scale

    def same_alignment(self, kf_a: int, kf_b: int) -> bool:
        """True when two keyframes lie in one back-end segment (one alignment to the map,
        chained by odometry): not across a loss of tracking."""
        keyframes = self._aligner.keyframes
        return keyframes[kf_a].segment_id == keyframes[kf_b].segment_id
