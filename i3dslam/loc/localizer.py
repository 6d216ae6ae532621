"""Online localization of a 360-degree camera in a prior map: ``Localizer.step(image, t_sec)``.

One frame's path, short and forward::

    image -> VO -> (keyframe?) descriptor -> retrieval -> factors -> iSAM2 update -> pose

* **VO** tracks every frame (``VisualOdometry.track``); only keyframes reach the back end.
* **Descriptor** (i3dLoc, batch 1) of every ``every_n_keyframes``-th keyframe image.
* **Retrieval** against the ``MapDatabase``: *gated* around the back end's predicted position
  when the keyframe's segment is aligned to the map, *global* otherwise, and global again
  when nothing in the gate is confident (a wrong alignment is then noticed by the back end,
  which relocalizes the segment). The candidates are re-ranked by comparing the model's
  range prediction with their range images (``rerank.py``, when the model and database
  have them). The best candidate's position becomes a map-frame position prior; its sigma
  comes from its descriptor distance and the ranking margin to the best candidate of a
  different place (``sigma_from_retrieval``).
* **Back end** (``FusionBackend``): the keyframe's VO motion and the prior enter the Sim(3)
  graph; one iSAM2 update; the keyframe's pose ``T_world_cam`` (metric, map frame) is read.

A non-keyframe is localized from its reference keyframe (the segment's latest keyframe, when
localized): ``T_world_cam = T_world_kf * T_kf_cam`` with VO's relative motion ``T_kf_cam``
scaled to metres by the segment's local scale. Frames of a segment that is not aligned yet,
and LOST or initializing frames, get no pose: none is invented.

Two trajectories come out: the **online** one (each frame's pose when it was processed, what a
robot acting on it had) and the **smoothed** one (``smoothed_trajectory``: every frame
re-anchored at the end to its reference keyframe's final estimate, with that keyframe's
estimated scale), as a SLAM system reports after its last optimization.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import torch

from ..backend import FusionBackend, RetrievalSigmaConfig, get_backend, sigma_from_retrieval
from ..errors import DataError
from ..geometry import Trajectory, invert_pose
from ..models.base import DescriptorModel
from ..vo import FrameResult, Keyframe, TrackingStatus, VisualOdometry, get_visual_odometry
from .config import LocalizeConfig, RetrievalConfig
from .database import MapDatabase, Retrieval
from .inputs import image_input, to_batch
from .rerank import rerank

logger = logging.getLogger(__name__)

STAGES = ("vo", "descriptor", "retrieval", "backend")
_SCALE_WINDOW = 6  # localized keyframes of a segment used for its local metric scale


@dataclass
class RetrievalInfo:
    """One map query: ``mode`` global/gated (``radius_m`` of the gate), the candidates'
    ``candidates_xyz`` ``[k, 3]`` (world, m) and descriptor ``distances`` ``[k]`` best first
    (after re-ranking), the ranking ``margin`` to the best different place, and the prior made
    of it (``prior_xyz`` ``[3]``, ``sigma_m``; both None when no prior was added)."""

    mode: Literal["global", "gated"]
    radius_m: float | None
    candidates_xyz: np.ndarray
    distances: np.ndarray
    margin: float
    prior_xyz: np.ndarray | None = None
    sigma_m: float | None = None


@dataclass
class StepResult:
    """Outcome of ``Localizer.step`` for one frame.

    ``vo``: VO's report (status, segment, ``T_vo_cam``, the keyframe when the frame became
    one, why tracking was lost). ``retrieval`` is set when the map was queried.
    ``T_world_cam`` ``[4, 4]`` (metric, map frame) is None when the frame is not localized.
    ``timing_ms``: milliseconds per stage (``STAGES``: vo, descriptor, retrieval, backend).
    ``ref_kf_id`` / ``T_ref_cam`` ``[4, 4]`` (VO units): the tracked frame's reference keyframe
    and its motion from it (identity for a keyframe), for ``smoothed_trajectory``.
    """

    frame_index: int
    t_sec: float
    vo: FrameResult
    retrieval: RetrievalInfo | None = None
    T_world_cam: np.ndarray | None = None
    timing_ms: dict[str, float] = field(default_factory=lambda: dict.fromkeys(STAGES, 0.0))
    ref_kf_id: int | None = None
    T_ref_cam: np.ndarray | None = None

    @property
    def vo_status(self) -> TrackingStatus:
        return self.vo.status

    @property
    def keyframe(self) -> Keyframe | None:
        return self.vo.keyframe

    @property
    def localized(self) -> bool:
        return self.T_world_cam is not None

    @property
    def total_ms(self) -> float:
        return float(sum(self.timing_ms.values()))


class Localizer:
    """Localizes the frames of one camera, one ``step`` per frame, in time order."""

    def __init__(
        self,
        vo: VisualOdometry,
        model: DescriptorModel,
        db: MapDatabase,
        backend: FusionBackend,
        retrieval: RetrievalConfig,
        retrieval_sigma: RetrievalSigmaConfig,
    ) -> None:
        if model.height != model.width:  # image_input squeezes the equirect to a square
            raise DataError(f"image inputs are square, model wants {model.height}x{model.width}")
        if db.desc_db.shape[1] != model.descriptor_dim:
            raise DataError(
                f"map database descriptors are {db.desc_db.shape[1]}-D, the model's "
                f"{model.descriptor_dim}-D (database built with another model?)"
            )
        self.vo, self.model, self.db, self.backend = vo, model.eval(), db, backend
        self.retrieval, self.retrieval_sigma = retrieval, retrieval_sigma
        self._rerank = retrieval.rerank.enabled and _can_rerank(model, db)
        self._frame_index = -1
        self._n_keyframes_added = 0  # VO keyframes handed to the back end so far
        self._keyframes_since_query = retrieval.every_n_keyframes - 1  # query the first one
        self._ref: Keyframe | None = None  # latest keyframe of the current segment
        self._T_world_ref: np.ndarray | None = None  # its pose when it was localized
        self._scale_ref = 1.0  # metres per VO unit around it

    def step(self, image_rgb: np.ndarray, t_sec: float) -> StepResult:
        """Localize one ``[H, W, 3]`` uint8 RGB frame taken at ``t_sec``."""
        self._frame_index += 1
        t0 = time.perf_counter()
        frame = self.vo.track(image_rgb, t_sec)  # track
        result = StepResult(self._frame_index, t_sec, frame)
        result.timing_ms["vo"] = _ms_since(t0)
        if frame.status is not TrackingStatus.TRACKING:
            self._ref, self._T_world_ref = None, None
            return result
        kf = frame.keyframe
        if kf is not None:
            self._add_keyframes_up_to(kf, image_rgb, result)  # retrieval, factors, iSAM2
        if self._ref is None or self._ref.segment_id != frame.segment_id:
            return result
        result.ref_kf_id = self._ref.kf_id
        if kf is not None:
            result.T_ref_cam = np.eye(4)
            result.T_world_cam = self._T_world_ref
            return result
        result.T_ref_cam = invert_pose(self._ref.T_vo_cam) @ frame.T_vo_cam
        if self._T_world_ref is not None:  # compose with VO's motion since the keyframe
            T_ref_cam = result.T_ref_cam.copy()
            T_ref_cam[:3, 3] *= self._scale_ref
            result.T_world_cam = self._T_world_ref @ T_ref_cam
        return result

    def smoothed_trajectory(self, steps: list[StepResult]) -> Trajectory:
        """Every frame of ``steps`` whose reference keyframe the back end has localized, at
        that keyframe's *final* estimate composed with the frame's VO motion from it (scaled
        by the keyframe's estimated metres per VO unit); map frame, time order."""
        final = self.backend.estimate_with_scale()
        t_sec, poses = [], []
        for s in steps:
            if s.ref_kf_id is None or s.ref_kf_id not in final:
                continue
            T_world_kf, scale = final[s.ref_kf_id]
            T_ref_cam = s.T_ref_cam.copy()
            T_ref_cam[:3, 3] *= scale
            t_sec.append(s.t_sec)
            poses.append(T_world_kf @ T_ref_cam)
        return Trajectory(np.array(t_sec), np.array(poses).reshape(-1, 4, 4))

    # ------------------------------------------------------------------ keyframes

    def _add_keyframes_up_to(self, kf: Keyframe, image_rgb: np.ndarray, result: StepResult):
        """Hand VO's keyframes up to ``kf`` to the back end (an initialization reports only
        its second keyframe: the first joins here without a prior), query the map for
        ``kf``, update the graph and read ``kf``'s pose."""
        t0 = time.perf_counter()
        for k in range(self._n_keyframes_added, kf.kf_id + 1):
            self._add_to_backend(self.vo.keyframes[k])
        self._n_keyframes_added = kf.kf_id + 1
        backend_ms = _ms_since(t0)
        self._keyframes_since_query += 1
        if self._keyframes_since_query >= self.retrieval.every_n_keyframes:
            self._keyframes_since_query = 0
            result.retrieval = self._query(kf.kf_id, image_rgb, result.timing_ms)
        t0 = time.perf_counter()
        query = result.retrieval
        if query is not None and query.prior_xyz is not None:
            self.backend.add_prior(kf.kf_id, query.prior_xyz, query.sigma_m)
        self.backend.update()  # iSAM2
        self._ref = kf
        self._T_world_ref = self.backend.pose(kf.kf_id)
        if self._T_world_ref is not None:
            self._scale_ref = self._local_scale(kf)
        result.timing_ms["backend"] = backend_ms + _ms_since(t0)

    def _add_to_backend(self, kf: Keyframe) -> None:
        if kf.new_segment or kf.T_prev_cur is None:
            self.backend.add_keyframe(kf.kf_id, kf.t_sec, kf.segment_id, T_vo_cam=kf.T_vo_cam)
        else:
            self.backend.add_keyframe(kf.kf_id, kf.t_sec, kf.segment_id,
                                      T_prev_cur=kf.T_prev_cur,
                                      cov_prev_cur=kf.cov_prev_cur)  # fmt: skip

    def _local_scale(self, kf: Keyframe) -> float:
        """Metres per VO unit over the segment's last localized keyframes: path length in
        the map over path length in VO (falls back to the segment's alignment scale)."""
        same = [k for k in self.vo.keyframes[max(0, kf.kf_id - _SCALE_WINDOW + 1) : kf.kf_id + 1]
                if self.backend.same_alignment(k.kf_id, kf.kf_id)]  # fmt: skip
        poses = [(k, self.backend.pose(k.kf_id)) for k in same]
        poses = [(k, T) for k, T in poses if T is not None]
        if len(poses) >= 2:
            p_vo = np.stack([k.T_vo_cam[:3, 3] for k, _ in poses])
            p_world = np.stack([T[:3, 3] for _, T in poses])
            vo_len = np.linalg.norm(np.diff(p_vo, axis=0), axis=1).sum()
            if vo_len > 1e-9:
                return float(np.linalg.norm(np.diff(p_world, axis=0), axis=1).sum() / vo_len)
        scale = self.backend.alignment_scale_of(kf.kf_id)
        return self._scale_ref if scale is None else float(scale)

    # ------------------------------------------------------------------ retrieval

    def _query(self, kf_id: int, image_rgb: np.ndarray, timing_ms: dict) -> RetrievalInfo | None:
        """Describe the keyframe image and query the map, gated when the back end predicts
        where the keyframe is; the best candidate is the prior (None: no query made)."""
        cfg = self.retrieval
        t0 = time.perf_counter()
        prediction = self.backend.predicted_position(kf_id)
        if prediction is None and not cfg.global_when_unlocalized:
            timing_ms["retrieval"] = _ms_since(t0)
            return None
        predict_ms = _ms_since(t0)
        t0 = time.perf_counter()
        desc, range_pred = self._describe_with_range(image_rgb)  # descriptor
        timing_ms["descriptor"] = _ms_since(t0)
        t0 = time.perf_counter()
        if prediction is None:
            mode, radius_m = "global", None
            found = self._search(desc, range_pred)
        else:
            sigma_max_m = float(np.sqrt(max(np.linalg.eigvalsh(prediction.cov_world_m2)[-1], 0.0)))
            radius_m = float(np.clip(cfg.gate_k_sigma * sigma_max_m, cfg.gate_min_radius_m,
                                     cfg.gate_max_radius_m))  # fmt: skip
            mode = "gated"
            found = self._search(desc, range_pred, prediction.position_world_m, radius_m)
            if cfg.global_fallback and not _confident(found, cfg.max_descriptor_distance):
                # nothing near the estimate looks right: the estimate may be what is wrong,
                # so the whole map's answer goes to the back end (its gate and relocalization)
                mode, radius_m = "global", None
                found = self._search(desc, range_pred)
        info = RetrievalInfo(mode, radius_m, found.positions_xyz, found.distances,
                             distinct_margin(found, cfg.distinct_place_m))  # fmt: skip
        if _confident(found, cfg.max_descriptor_distance):
            info.prior_xyz = found.positions_xyz[0]
            info.sigma_m = sigma_from_retrieval(found.distances[0], info.margin,
                                                self.retrieval_sigma)  # fmt: skip
        timing_ms["retrieval"] = predict_ms + _ms_since(t0)
        return info

    def _search(
        self,
        desc: np.ndarray,
        range_pred: np.ndarray | None,
        center_xyz: np.ndarray | None = None,
        radius_m: float | None = None,
    ) -> Retrieval:
        """Top candidates of the map (gated when ``center_xyz``/``radius_m`` are given),
        re-ranked by range NCC when the model, database and config allow it."""
        cfg = self.retrieval
        if not self._rerank or range_pred is None:
            return self.db.query(desc, cfg.top_k, center_xyz, radius_m)
        found = self.db.query(desc, cfg.rerank.top_k, center_xyz, radius_m)
        return rerank(found, range_pred, self.db.range_db, cfg.rerank.weight)

    def describe(self, image_rgb: np.ndarray) -> np.ndarray:
        """The model's descriptor ``[D]`` (float32, unit length) of one RGB frame."""
        return self._describe_with_range(image_rgb)[0]

    def _describe_with_range(self, image_rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Descriptor ``[D]`` and, if the model predicts one, range image ``[H, W]``."""
        batch = to_batch([image_input(image_rgb, self.model.height)], self.model.device)
        with torch.inference_mode():
            desc, range_pred = self.model.describe_images_and_ranges(batch.to(self.model.dtype))
        desc = desc[0].float().cpu().numpy()
        return desc, None if range_pred is None else range_pred[0, 0].float().cpu().numpy()


def distinct_margin(found: Retrieval, distinct_place_m: float) -> float:
    """Ranking gap (descriptor distance, or re-ranking score) between the best candidate and
    the best one more than ``distinct_place_m`` away from it (inf when every candidate is the
    same place): neighbouring map keyframes look alike, so the plain top-2 gap says nothing."""
    ranking = found.ranking
    if len(ranking) < 2:
        return float("inf")
    far = np.linalg.norm(found.positions_xyz[1:] - found.positions_xyz[0], axis=1)
    other = np.flatnonzero(far > distinct_place_m)
    if not len(other):
        return float("inf")
    return float(ranking[1 + other[0]] - ranking[0])


def _can_rerank(model: DescriptorModel, db: MapDatabase) -> bool:
    """Whether range re-ranking is possible; says why not when it is not."""
    if not model.has_transfer:
        logger.info("no range re-ranking: %s predicts no range image", type(model).__name__)
        return False
    if db.range_db is None:
        logger.info("no range re-ranking: the map database has no range images (rebuild it)")
        return False
    if db.range_db.shape[1:] != (model.height, model.width):
        logger.info("no range re-ranking: database range images are %s, the model's %s",
                    db.range_db.shape[1:], (model.height, model.width))  # fmt: skip
        return False
    return True


def _confident(found: Retrieval, max_descriptor_distance: float) -> bool:
    return bool(len(found.distances)) and found.distances[0] <= max_descriptor_distance


def _ms_since(t0: float) -> float:
    return 1000.0 * (time.perf_counter() - t0)


def get_localizer(
    config: LocalizeConfig, model: DescriptorModel, db: MapDatabase, width: int, height: int
) -> Localizer:
    """A ``Localizer`` for ``width x height`` equirect frames built from ``config``."""
    return Localizer(
        get_visual_odometry(config.vo, width, height),
        model,
        db,
        get_backend(config.backend, metric_scale=False),
        config.retrieval,
        config.backend.retrieval_sigma,
    )
