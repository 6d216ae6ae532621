"""iSAM2 mechanics of the back end: the Sim(3) graph, its updates, recovery and fixed lag.

* **Variables**: one ``Similarity3`` ``S_world_cam`` per keyframe (``factors``): rotation,
  metric centre and a per-keyframe scale (metres per VO unit).
* **Factors**: VO steps as ``BetweenFactorSimilarity3`` (VO covariance plus a log-scale random
  walk), a weak Sim(3) anchor per aligned segment (the gauge), robust position and yaw
  priors, log-scale priors (metric scale from the camera height), and a weak tilt factor
  every ``TILT_EVERY``-th keyframe holding ``up_axis_cam`` near map ``+z``.
* **Robustness**: QR factorization by default; if iSAM2 still throws (indeterminate system),
  the graph is rebuilt from its factors at the current estimate.
* **Bounded cost**: keyframes older than ``smoother_lag_keyframes`` are marginalized
  (``marginalizeLeaves``) and their estimates frozen; ``refine`` runs one batch
  Levenberg-Marquardt over every factor for offline use.
"""

from __future__ import annotations

import logging

import gtsam
import numpy as np
from gtsam.symbol_shorthand import X

from . import factors as F
from .config import BackendConfig
from .state import BackendError, BackendStats

logger = logging.getLogger(__name__)

TILT_EVERY = 10  # keyframes per tilt factor


class Sim3Smoother:
    """Fixed-lag iSAM2 over ``S_world_cam`` per keyframe; factors are buffered until ``solve``."""

    def __init__(self, config: BackendConfig, metric_scale: bool, stats: BackendStats) -> None:
        self.config, self.metric_scale, self.stats = config, metric_scale, stats
        self.log_scale_sigma = (
            config.metric_scale_sigma if metric_scale else config.scale_drift_sigma
        )
        self.up_axis_cam = (
            None if config.up_axis_cam is None else np.asarray(config.up_axis_cam, float)
        )
        self._tilt_noise = None
        if self.up_axis_cam is not None and config.tilt_sigma_deg is not None:
            sigma = np.sin(np.radians(config.tilt_sigma_deg))
            self._tilt_noise = gtsam.noiseModel.Isotropic.Sigma(2, sigma)
        self._factorization = config.factorization
        self._isam = self._new_isam()
        self._graph = gtsam.NonlinearFactorGraph()  # every factor, for recovery and refinement
        self._tags: list[tuple[str, int] | None] = []  # per factor of _graph: map-frame ones
        self._restart: gtsam.Values | None = None  # reseated: the next solve restarts here
        self._new_factors = gtsam.NonlinearFactorGraph()
        self._new_values = gtsam.Values()
        self._order: list[int] = []  # every keyframe the back end knows, in its order
        self._estimate: gtsam.Values | None = None
        self._active: list[int] = []  # keyframes in the smoother, insertion order
        self._frozen: dict[int, gtsam.Similarity3] = {}  # marginalized out: final estimates

    # ------------------------------------------------------------------ factors

    def track(self, kf_id: int) -> None:
        """Note keyframe ``kf_id`` (in the back end's order: a rebuild keeps it)."""
        self._order.append(kf_id)

    def add_odometry(
        self, prev_id: int, kf_id: int, T_prev_cur: np.ndarray, cov_prev_cur: np.ndarray
    ) -> None:
        """Insert keyframe ``kf_id`` chained to ``prev_id`` by the VO step (VO units)."""
        measured = F.sim3_from_vo_step(T_prev_cur)
        self._new_values.insert(X(kf_id), self.guess(prev_id).compose(measured))
        noise = F.between_noise(cov_prev_cur, self.log_scale_sigma)
        self._push(gtsam.BetweenFactorSimilarity3(X(prev_id), X(kf_id), measured, noise))
        self._activate(kf_id)

    def add_anchor(self, kf_id: int, T_world_cam: np.ndarray, scale: float) -> None:
        """Insert keyframe ``kf_id`` at ``T_world_cam`` ``[4, 4]`` with metres per VO unit
        ``scale``, held there by a weak Sim(3) prior (a segment's gauge)."""
        S0 = F.sim3_from_pose(T_world_cam, scale)
        self._new_values.insert(X(kf_id), S0)
        self._push_anchor(kf_id, S0)
        self._activate(kf_id)

    def _push_anchor(self, kf_id: int, S0: gtsam.Similarity3) -> None:
        factor = gtsam.PriorFactorSimilarity3(X(kf_id), S0, self._anchor_noise(S0))
        self._push(factor, ("anchor", kf_id))

    def add_position_prior(self, kf_id: int, p_world: np.ndarray, sigma_m: float) -> None:
        """A robust map-frame position prior ``p_world`` ``[3]`` (m) on keyframe ``kf_id``."""
        noise = self._robust(3, sigma_m)
        self._push(F.position_prior_factor(X(kf_id), p_world, noise), ("prior", kf_id))
        self.stats.n_priors_accepted += 1

    def add_yaw_prior(self, kf_id: int, yaw_world_rad: float, sigma_yaw_rad: float) -> None:
        """A robust map-frame yaw prior (rad, ``geometry.yaw_of_R_world_cam``) on ``kf_id``."""
        noise = self._robust(1, sigma_yaw_rad)  # dropped with the position priors by a reseat
        self._push(F.yaw_prior_factor(X(kf_id), yaw_world_rad, noise), ("yaw", kf_id))
        self.stats.n_yaw_priors_accepted += 1

    def add_scale_prior(self, kf_id: int, metres_per_unit: float, sigma_log: float) -> None:
        """A robust prior on keyframe ``kf_id``'s metres per VO unit (log-scale sigma)."""
        noise = self._robust(1, sigma_log)
        self._push(F.log_scale_prior_factor(X(kf_id), metres_per_unit, noise))

    def _robust(self, dim: int, sigma: float) -> gtsam.noiseModel.Base:
        """Isotropic ``dim``-d noise of ``sigma`` in the configured robust kernel."""
        base = gtsam.noiseModel.Isotropic.Sigma(dim, sigma)
        return F.robust_noise(base, self.config.robust_kernel, self.config.kernel_param)

    def yaw_sigma_rad(self, kf_id: int) -> float:
        """Marginal standard deviation (rad) of a solved keyframe's map-frame yaw."""
        key = X(kf_id)
        H = F.yaw_jacobian(self._isam.calculateEstimateSimilarity3(key))
        return float(np.sqrt(max((H @ self._isam.marginalCovariance(key) @ H.T)[0, 0], 0.0)))

    def _activate(self, kf_id: int) -> None:
        # Gravity is a weak, global constraint: one tilt factor every TILT_EVERY keyframes
        # holds the chain level at a fraction of the cost of a Python factor per keyframe.
        if self._tilt_noise is not None and len(self._active) % TILT_EVERY == 0:
            self._push(F.up_direction_factor(X(kf_id), self.up_axis_cam, self._tilt_noise))
        self._active.append(kf_id)

    def _anchor_noise(self, S0: gtsam.Similarity3) -> gtsam.noiseModel.Base:
        cfg = self.config
        log_scale = self.log_scale_sigma if self.metric_scale else cfg.anchor_sigma_log_scale
        return gtsam.noiseModel.Diagonal.Sigmas(
            np.array(
                [cfg.anchor_sigma_rot_rad] * 3
                + [cfg.anchor_sigma_trans_m / S0.scale()] * 3
                + [log_scale]
            )
        )

    def _push(self, factor: gtsam.NonlinearFactor, tag: tuple[str, int] | None = None) -> None:
        self._new_factors.push_back(factor)
        self._graph.push_back(factor)
        self._tags.append(tag)

    def reseat(self, values: dict[int, gtsam.Similarity3], anchor_kf_id: int) -> int:
        """Move keyframes to ``values`` (a segment re-aligned to the map): their anchors and
        position priors are dropped, a new anchor holds ``anchor_kf_id`` at its new value, and
        the next ``solve`` restarts iSAM2 over the remaining graph there (O(N), rare).
        Returns how many position priors were dropped (the caller adds those that agree)."""
        if self.has_new:
            raise ValueError("reseat after solve: factors or values are pending")
        current = self.values()
        graph, tags, n_dropped = gtsam.NonlinearFactorGraph(), [], 0
        for i, tag in enumerate(self._tags):
            if tag is not None and tag[1] in values:
                n_dropped += tag[0] == "prior"
                continue
            graph.push_back(self._graph.at(i))
            tags.append(tag)
        self._graph, self._tags = graph, tags
        current.update(values)
        self._restart = gtsam.Values()
        for kf_id, S in current.items():
            self._restart.insert(X(kf_id), S)
        self._push_anchor(anchor_kf_id, values[anchor_kf_id])
        self.stats.n_priors_accepted -= n_dropped
        return n_dropped

    # ------------------------------------------------------------------ solve

    @property
    def has_new(self) -> bool:
        return bool(self._new_values.size() or self._new_factors.size())

    @property
    def has_new_factors(self) -> bool:
        return bool(self._new_factors.size())

    def solve(self) -> None:
        """One iSAM2 update with the buffered factors and values (rebuilds on failure)."""
        if self._restart is not None:  # reseated: a fresh iSAM2 over the whole graph
            self._restart.insert(self._new_values)
            self._new_values, self._restart, self._frozen = self._restart, None, {}
            self._active = [k for k in self._order if self._new_values.exists(X(k))]
            self._isam, self._new_factors = self._new_isam(), self._graph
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
        params.setRelinearizeThreshold(self.config.relinearize_threshold)
        params.relinearizeSkip = self.config.relinearize_skip
        params.enablePartialRelinearizationCheck = self.config.partial_relinearization_check
        params.findUnusedFactorSlots = True
        return gtsam.ISAM2(params)

    def marginalize_old(self, keep: set[int]) -> None:
        """Fixed lag: freeze and marginalize keyframes older than the last
        ``smoother_lag_keyframes`` (except ``keep``: each segment's newest) once there are
        enough of them, which keeps the Bayes tree, hence the update cost, bounded."""
        lag = self.config.smoother_lag_keyframes
        if not lag or len(self._active) <= lag + max(50, lag // 4):
            return
        old = [k for k in self._active[:-lag] if k not in keep]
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

    def refine(self, max_iterations: int) -> None:
        """Batch Levenberg-Marquardt over every factor from the current estimate, then
        restart iSAM2 there (nothing marginalized): O(N)."""
        initial = gtsam.Values()
        for k, S in self.values().items():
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

    # ------------------------------------------------------------------ queries

    def is_solved(self, kf_id: int) -> bool:
        """True once the graph has been solved with keyframe ``kf_id``."""
        return kf_id in self._frozen or self._isam.valueExists(X(kf_id))

    def is_frozen(self, kf_id: int) -> bool:
        return kf_id in self._frozen

    def guess(self, kf_id: int) -> gtsam.Similarity3:
        """The current value of ``S_world_cam``: pending, frozen or solved."""
        key = X(kf_id)
        if self._new_values.exists(key):
            return self._new_values.atSimilarity3(key)
        if kf_id in self._frozen:
            return self._frozen[kf_id]
        return self._isam.calculateEstimateSimilarity3(key)

    def position_cov_m2(self, kf_id: int) -> np.ndarray:
        """Marginal covariance ``[3, 3]`` (m^2, map frame) of a solved keyframe's centre."""
        key = X(kf_id)
        cov_tangent = self._isam.marginalCovariance(key)
        return F.position_cov_m2(self._isam.calculateEstimateSimilarity3(key), cov_tangent)

    def values(self) -> dict[int, gtsam.Similarity3]:
        """``kf_id -> S_world_cam`` of every solved keyframe (costs O(N))."""
        if self._estimate is None:
            self._estimate = self._isam.calculateEstimate()
        out = {k: S for k, S in self._frozen.items()}
        for k in self._active:
            if self._estimate.exists(X(k)):
                out[k] = self._estimate.atSimilarity3(X(k))
        return out
