"""From a keyframe image to a map-frame position prior: ``Retriever(db, model, config)``.

One place for the retrieval -> prior decision, used by online localization (``query``) and
by recall (``search_batch``):

* **Search radius**: with a position prediction from the back end the query is *local* --
  only map keyframes within ``clip(search_radius_k_sigma * sqrt(largest eigenvalue of the
  predicted covariance), search_radius_min_m, search_radius_max_m)`` -- unless ``search`` is
  "global"; without one it is *global* (if ``global_when_unlocalized``). A local answer is
  drawn towards the estimate, right or wrong: after a wrong fix the local answers near it
  keep agreeing with it, and outvote the right places the relocalization would move to.
* **Re-ranking**: the first ``rerank.top_k`` of the ``top_k`` candidates are re-ordered by
  range-image NCC (``rerank.py``) when the model predicts range images of the database's size.
* **Global fallback**: nothing confident within the radius -> the whole map is asked (the
  estimate may be what is wrong; the back end's gate and relocalization sort it out).
* **Prior**: the best candidate, if its descriptor distance is at most
  ``max_descriptor_distance``, with a sigma from that distance and the ranking margin to the
  best candidate of a different place (``prior_sigma_m``), and a map-frame yaw when the
  range match holds (``prior_yaw``): the keyframe's yaw plus the match's sub-column shift.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch

from ..backend import PositionPrediction
from ..errors import DataError
from ..geometry import rotation_about_z, wrap_angle_rad, yaw_of_R_world_cam
from ..models.base import DescriptorModel
from .config import PriorSigmaConfig, RetrievalConfig, YawConfig
from .database import MapDatabase, Retrieval
from .inputs import image_input, to_batch
from .map_scale import MapScale, scale_from_range_image
from .rerank import refine_yaw, rerank

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class Prior:
    """A map-frame prior: ``position_world_m`` ``[3]``, isotropic ``sigma_m``, and the
    camera's yaw ``yaw_world_rad`` (``geometry.yaw_of_R_world_cam``) with ``sigma_yaw_rad``
    (both None without a yaw); ``key_index``: the map keyframe it came from;
    ``yaw_candidates``: where the range match had two yaws about as good (no yaw given),
    their ``(yaw_world_rad, sigma_yaw_rad)``, best first, for the localizer to choose by
    the VO's points (``Localizer``: the one they fit in the map, if only one does)."""

    position_world_m: np.ndarray
    sigma_m: float
    yaw_world_rad: float | None = None
    sigma_yaw_rad: float | None = None
    key_index: int | None = None
    yaw_candidates: tuple[tuple[float, float], ...] = ()


@dataclass(frozen=True)
class RetrievalInfo:
    """One map query: ``mode`` global/local (``radius_m`` of the local search), the
    candidates' ``candidates_xyz`` ``[k, 3]`` (world, m) and descriptor ``distances`` ``[k]``
    best first (after re-ranking), the ranking ``margin`` to the best different place, and
    the ``prior`` made of it (None when the best candidate is not confident)."""

    mode: Literal["global", "local"]
    radius_m: float | None
    candidates_xyz: np.ndarray
    distances: np.ndarray
    margin: float
    prior: Prior | None = None


class Retriever:
    """Describes keyframe images with ``model`` and turns ``db``'s answers into priors."""

    def __init__(
        self, db: MapDatabase, model: DescriptorModel | None, config: RetrievalConfig
    ) -> None:
        if model is not None and db.desc_db.shape[1] != model.descriptor_dim:
            raise DataError(
                f"map database descriptors are {db.desc_db.shape[1]}-D, the model's "
                f"{model.descriptor_dim}-D (database built with another model?)"
            )
        self.db, self.model, self.config = db, model, config
        self.reranks = config.rerank.enabled and model is not None and _can_rerank(model, db)

    def describe(self, image_rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Descriptor ``[D]`` (float32, unit length) of one ``[H, W, 3]`` RGB frame and, if
        the model predicts one, its range image ``[h, w]``."""
        model = self.model
        batch = to_batch([image_input(image_rgb, model.image_height)], model.device)
        with torch.inference_mode():
            desc, range_pred = model.describe_images_and_ranges(batch.to(model.dtype))
        desc = desc[0].float().cpu().numpy()
        return desc, None if range_pred is None else range_pred[0, 0].float().cpu().numpy()

    def map_camera_height_m(self) -> float | None:
        """The carrying height above the ground (m) of the map keyframes, hence of the query
        camera (``map build`` renders them at its height): ``camera_height_from_ranges`` of
        the database's range images; None without them."""
        if self.db.range_db is None or self.model is None:
            return None
        return camera_height_from_ranges(self.db.range_db, self._max_range_m)

    def will_query(self, prediction: PositionPrediction | None) -> bool:
        """Whether a keyframe with this back-end ``prediction`` is looked up at all."""
        return prediction is not None or self.config.global_when_unlocalized

    def search_batch(
        self,
        desc: np.ndarray,
        range_pred: np.ndarray | None = None,
        center_xyz: np.ndarray | None = None,
        radius_m: float | None = None,
        k: int | None = None,
    ) -> list[Retrieval]:
        """Top ``k`` (default ``top_k``) candidates of each descriptor ``desc`` ``[Q, D]``
        (within ``radius_m`` of ``center_xyz`` when given), the first ``rerank.top_k``
        re-ranked by NCC with ``range_pred`` ``[Q, h, w]`` when the retriever re-ranks."""
        k = self.config.top_k if k is None else k
        found = self.db.query_batch(desc, k, center_xyz, radius_m)
        if not self.reranks or range_pred is None:
            return found
        weight, top_k = self.config.rerank.weight, self.config.rerank.top_k
        return [rerank(f, yq, self.db.range_db, weight, top_k) for f, yq in zip(found, range_pred)]

    def search(self, desc, range_pred=None, center_xyz=None, radius_m=None) -> Retrieval:
        """``search_batch`` for one descriptor ``[D]`` (and range image ``[h, w]``)."""
        ranges = None if range_pred is None else range_pred[None]
        return self.search_batch(desc[None], ranges, center_xyz, radius_m)[0]

    def query(
        self,
        desc: np.ndarray,
        range_pred: np.ndarray | None,
        prediction: PositionPrediction | None,
    ) -> RetrievalInfo:
        """The map's answer for a keyframe described by ``desc`` ``[D]`` / ``range_pred``
        ``[h, w]`` at the back end's ``prediction`` (None: global), and the prior made of it."""
        cfg = self.config
        if prediction is None or cfg.search == "global":
            mode, radius_m = "global", None
            found = self.search(desc, range_pred)
        else:
            sigma_max_m = float(np.sqrt(max(np.linalg.eigvalsh(prediction.cov_world_m2)[-1], 0.0)))
            radius_m = float(
                np.clip(
                    cfg.search_radius_k_sigma * sigma_max_m,
                    cfg.search_radius_min_m,
                    cfg.search_radius_max_m,
                )
            )
            mode = "local"
            found = self.search(desc, range_pred, prediction.position_world_m, radius_m)
            if cfg.global_fallback and not self._confident(found):
                # nothing near the estimate looks right: the estimate may be what is wrong,
                # so the whole map's answer goes to the back end (its gate and relocalization)
                mode, radius_m = "global", None
                found = self.search(desc, range_pred)
        margin = distinct_margin(found, cfg.distinct_place_m)
        prior = None
        if self._confident(found):
            sigma_m = prior_sigma_m(found.distances[0], margin, cfg.prior_sigma)
            yaws = self._yaws(found, range_pred)
            yaw_world_rad, sigma_yaw_rad = yaws[0] if len(yaws) == 1 else (None, None)
            candidates = yaws if len(yaws) > 1 else ()
            key_index = int(found.indices[0])
            prior = Prior(
                found.positions_xyz[0], sigma_m, yaw_world_rad, sigma_yaw_rad, key_index, candidates
            )
        return RetrievalInfo(mode, radius_m, found.positions_xyz, found.distances, margin, prior)

    def map_scale(
        self, prior: Prior, bearings_cam: np.ndarray, depths_vo: np.ndarray
    ) -> MapScale | None:
        """The VO's metres per unit at a keyframe whose prior (with a yaw) is ``prior``, from
        its points (unit ``bearings_cam`` ``[N, 3]``, ``depths_vo`` ``[N]``) against the
        range image of the prior's map keyframe turned by the prior's yaw
        (``map_scale.scale_from_range_image``: its ``spread_log`` says how well they fit);
        None when off, without a yaw or range images, or with too few points."""
        cfg = self.config.map_scale
        if not cfg.enabled or prior.yaw_world_rad is None or prior.key_index is None:
            return None
        if self.db.range_db is None:
            return None
        R_world_key = self.db.T_world_key[prior.key_index][:3, :3]
        turn_rad = prior.yaw_world_rad - yaw_of_R_world_cam(R_world_key)
        R_key_cam = R_world_key.T @ rotation_about_z(turn_rad) @ R_world_key
        range_key_m = self.db.range_db[prior.key_index].astype(np.float64) * self._max_range_m
        return scale_from_range_image(
            bearings_cam,
            depths_vo,
            range_key_m,
            R_key_cam,
            cfg.min_points,
            cfg.sigma_min_log,
            cfg.window_px,
        )

    @property
    def _max_range_m(self) -> float:
        """Metres of a normalized range of 1 in the database's range images."""
        return float(self.db.meta.get("max_range_m") or self.model.range_scale_m)

    def _yaws(
        self, found: Retrieval, range_pred: np.ndarray | None
    ) -> tuple[tuple[float, float], ...]:
        """Map-frame yaw hypotheses ``(yaw, sigma)`` (rad) of the query from its best re-ranked
        candidate (``prior_yaws``)."""
        if not self.config.yaw.enabled or found.shift_cols is None or range_pred is None:
            return ()
        if found.shift_cols[0] < 0:  # not re-ranked
            return ()
        key = int(found.indices[0])
        return prior_yaws(
            range_pred, self.db.range_db[key], self.db.T_world_key[key], self.config.yaw
        )

    def _confident(self, found: Retrieval) -> bool:
        max_distance = self.config.max_descriptor_distance
        return bool(len(found.distances)) and found.distances[0] <= max_distance


def prior_sigma_m(distance: float, margin: float, config: PriorSigmaConfig | None = None) -> float:
    """Position sigma (m) of a retrieval from its descriptor ``distance`` to the best candidate
    and ``margin`` (ranking gap to the best other place).

    Confidence ``c = clip(1 - distance / distance_ref) * clip(margin / margin_ref)`` in
    ``[0, 1]``; sigma interpolates geometrically from ``sigma_max_m`` (c = 0) to
    ``sigma_min_m`` (c = 1), so an ambiguous match is a weak prior, never a hard one.
    """
    cfg = config or PriorSigmaConfig()
    c_distance = np.clip(1.0 - distance / cfg.distance_ref, 0.0, 1.0)
    c_margin = np.clip(margin / cfg.margin_ref, 0.0, 1.0)
    confidence = float(c_distance * c_margin)
    return float(cfg.sigma_min_m * (cfg.sigma_max_m / cfg.sigma_min_m) ** (1.0 - confidence))


def prior_yaw(
    range_query: np.ndarray, range_key: np.ndarray, T_world_key: np.ndarray, config: YawConfig
) -> tuple[float, float] | None:
    """The yaw and sigma (rad) of ``prior_yaws`` where the match gives exactly one, else None."""
    yaws = prior_yaws(range_query, range_key, T_world_key, config)
    return yaws[0] if len(yaws) == 1 else None


def prior_yaws(
    range_query: np.ndarray, range_key: np.ndarray, T_world_key: np.ndarray, config: YawConfig
) -> tuple[tuple[float, float], ...]:
    """Map-frame yaw hypotheses ``(yaw_rad, sigma_rad)`` (``geometry.yaw_of_R_world_cam``) of a
    camera whose range image ``range_query`` ``[H, W]`` matches the map keyframe's
    ``range_key`` ``[H, W]`` taken at ``T_world_key`` ``[4, 4]``: one where the match is clear;
    none where it is weaker than ``min_ncc`` or its sigma above ``sigma_max_deg``; where
    another peak ``separation_deg`` or more away stands less than ``min_peak_gap`` below the
    best (an ambiguous yaw), the two peaks best first if ``resolve_ambiguous`` (else none).
    A column shift ``s`` (``np.roll(range_key, s, axis=1)`` ~ query) puts every direction
    ``2 pi s / W`` further right in the query (longitude grows to the right): the query is
    turned ``2 pi s / W`` counter-clockwise about map ``+z`` from the keyframe."""
    rad_per_col = 2.0 * np.pi / np.shape(range_query)[1]
    separation_cols = np.radians(config.separation_deg) / rad_per_col
    fit = refine_yaw(range_query, range_key, config.upsample, separation_cols)
    yaw_key_rad = yaw_of_R_world_cam(T_world_key[:3, :3])

    def hypothesis(peak) -> tuple[float, float]:
        sigma_rad = max(
            config.sigma_scale * peak.sigma_cols * rad_per_col, np.radians(config.sigma_min_deg)
        )
        return float(wrap_angle_rad(yaw_key_rad + peak.shift_cols * rad_per_col)), float(sigma_rad)

    best = hypothesis(fit)
    if fit.ncc < config.min_ncc or best[1] > np.radians(config.sigma_max_deg):
        return ()
    if fit.peak_gap >= config.min_peak_gap:
        return (best,)
    logger.debug("ambiguous yaw: NCC %.3f only %.3f above another peak", fit.ncc, fit.peak_gap)
    if not config.resolve_ambiguous or fit.runner_up is None:
        return ()
    other = hypothesis(fit.runner_up)
    return (best, (other[0], min(other[1], np.radians(config.sigma_max_deg))))


def camera_height_from_ranges(
    range_db: np.ndarray, max_range_m: float, min_depression_deg: float = 40.0
) -> float | None:
    """Height (m) of equirect range images' viewpoints above the ground below them: per
    image the median of ``range * sin(depression)`` over the returns at least
    ``min_depression_deg`` below the horizon, then the median over images. ``range_db``
    ``[N, H, W]`` normalized ranges (metres / ``max_range_m``, 0 = no return); None when
    no image sees the ground."""
    ranges = np.asarray(range_db, dtype=np.float64) * max_range_m
    height = ranges.shape[1]
    lat_rad = (0.5 - (np.arange(height) + 0.5) / height) * np.pi  # geometry's convention
    rows = lat_rad < -np.radians(min_depression_deg)
    h = ranges[:, rows] * np.sin(-lat_rad[rows])[None, :, None]  # [N, rows, W]
    per_image = [np.median(hi[ri > 0]) for hi, ri in zip(h, ranges[:, rows]) if (ri > 0).any()]
    return float(np.median(per_image)) if per_image else None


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
        logger.info(
            "no range re-ranking: database range images are %s, the model's %s",
            db.range_db.shape[1:],
            (model.height, model.width),
        )
        return False
    return True
