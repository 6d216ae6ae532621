"""Typed settings of online localization (``i3dslam localize``): VO, back end, retrieval.

One tree, loaded from ``configs/localize/<preset>.yaml``; the resolved tree is written to
every run folder as ``localize_config.yaml``. ``vo`` and ``backend`` are the stages' own
configs (``VOConfig``, ``BackendConfig``): omitted keys take their defaults.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from ..backend.config import BackendConfig
from ..config import StrictModel, reject_renamed_keys
from ..vo.config import VOConfig


class RerankConfig(StrictModel):
    """Re-ranking of the descriptor's top candidates by range-image NCC (``rerank.py``).

    Needs a model with the cross-domain transfer (i3dLoc, i3d-Net) and a map database with
    range images (``map build`` writes them); otherwise the descriptor order stands.
    """

    top_k: int = Field(10, ge=0, description="candidates re-ranked (0: off)")
    weight: float = Field(
        2.0, ge=0, description="score = descriptor distance - weight * best yaw NCC"
    )

    @property
    def enabled(self) -> bool:
        return self.top_k > 0 and self.weight > 0


class PriorSigmaConfig(StrictModel):
    """Mapping of a retrieval's confidence to a position sigma (``retriever.prior_sigma_m``).

    Descriptor distances are in the descriptor's own metric (L2 of unit vectors: ``[0, 2]``).
    """

    sigma_min_m: float = Field(1.0, gt=0, description="sigma of a perfectly confident match")
    sigma_max_m: float = Field(25.0, gt=0, description="sigma of a barely distinctive match")
    distance_ref: float = Field(1.2, gt=0, description="distance at which confidence is zero")
    margin_ref: float = Field(0.2, gt=0, description="margin to 2nd candidate for full trust")


class YawConfig(StrictModel):
    """The map-frame yaw of a prior from the re-ranking's range match (``rerank.refine_yaw``):
    the matched map keyframe's yaw plus the sub-column shift of the best NCC, with a sigma of
    ``sigma_scale`` x the shift at which the NCC falls by its shortfall (at least
    ``sigma_min_deg``); a match less sharp than ``sigma_max_deg``, or one whose best NCC
    stands less than ``min_peak_gap`` above another peak ``separation_deg`` or more away (an
    ambiguous yaw), gives no yaw; with ``resolve_ambiguous`` the two peaks go on as
    candidates, and the localizer keeps the one whose VO points fit the map keyframe's range
    image (``map_scale``) when the other's do not. Optionally, before a segment is aligned,
    a yaw must also agree with a recent one of the segment carried by the VO's turn
    (``confirm_deg``, ``yaw_confirm.py``; off: it delayed snow's first fix 1.5 -> 3.6 s).
    The defaults' measurements: docs/experiments.md, 2026-12-17."""

    enabled: bool = Field(True, description="give priors a yaw (needs range re-ranking)")
    min_ncc: float = Field(0.3, ge=-1, le=1, description="a weaker range match gives no yaw")
    upsample: int = Field(16, ge=1, description="finer shift grid before the parabola")
    sigma_scale: float = Field(1.0, gt=0, description="sigma = scale x NCC-shortfall width")
    sigma_min_deg: float = Field(1.0, gt=0, description="floor of the yaw sigma")
    sigma_max_deg: float = Field(40.0, gt=0, description="a less certain yaw is not given")
    min_peak_gap: float = Field(
        0.08, ge=0, le=2, description="best NCC minus the best other peak below this: no yaw"
    )
    separation_deg: float = Field(
        30.0, gt=0, lt=180, description="... counting peaks at least this far from the best"
    )
    resolve_ambiguous: bool = Field(
        True,
        description="an ambiguous match's two yaws go to the localizer, which keeps the one "
        "the keyframe's VO points fit in the map (map_scale) if the other does not fit",
    )
    confirm_deg: float | None = Field(
        None,
        gt=0,
        description="unaligned segment: a yaw goes on only if a recent one of the "
        "segment, carried by the VO's turn, agrees within this (yaw_confirm.py; null: off)",
    )
    confirm_keyframes: int = Field(3, ge=1, description="... among its last this many yaws")


class MapScaleConfig(StrictModel):
    """The VO's metric scale from the map (``map_scale.py``): the VO points a keyframe sees
    against the range image of the map keyframe its prior came from, turned by the prior's
    yaw. Measured on keyframes of segments not aligned yet, with priors that carry a yaw:
    what lets one such prior align its segment when the camera height is not known yet.
    Points that do not fit the range image (``max_spread_log``) say the match is another
    place: that prior is dropped (on aligned segments too, where a prior without a yaw is
    checked at the keyframe's estimated yaw). The defaults' measurements:
    docs/experiments.md, 2026-12-17."""

    enabled: bool = Field(True, description="measure the scale from the map (needs yaw priors)")
    min_keyframes: int = Field(
        3,
        ge=1,
        description="from the segment's this-many-th keyframe on (a young map's scale still moves)",
    )
    min_observations: int = Field(
        3, ge=2, description="VO points seen by fewer keyframes are left out (unsettled depth)"
    )
    min_points: int = Field(20, ge=1, description="fewer VO points with a map return: none")
    window_px: int = Field(
        1, ge=0, description="each point takes the best-fitting range this many pixels around"
    )
    max_spread_log: float = Field(
        0.15,
        gt=0,
        description="robust spread of log(range / depth) above this: another "
        "place (no scale, and the prior loses its yaw)",
    )
    drop_unfit: bool = Field(
        True,
        description="a prior whose points do not fit is dropped (false: it loses its yaw only); "
        "checked on aligned segments too",
    )
    check_position_priors: bool = Field(
        True,
        description="on an aligned segment a prior without a yaw is checked too, at the "
        "yaw the segment's pose gives the keyframe (and dropped like one with a yaw)",
    )
    sigma_min_log: float = Field(0.1, gt=0, description="floor of its log-scale sigma")


_RENAMED = {
    "gate_k_sigma": "search_radius_k_sigma",
    "gate_min_radius_m": "search_radius_min_m",
    "gate_max_radius_m": "search_radius_max_m",
}


class RetrievalConfig(StrictModel):
    """When and where the map database is queried, and which answers become priors.

    With a position prediction of the keyframe (its segment is aligned to the map) the query
    is *local*: only map keyframes within ``radius = clip(search_radius_k_sigma * sqrt(max
    eigenvalue of the predicted covariance), search_radius_min_m, search_radius_max_m)`` are
    candidates. Without one it is *global*. The prior's sigma comes from the best distance
    and its margin to the best candidate of a *different place* (more than
    ``distinct_place_m`` away), as ``prior_sigma`` maps them (``retriever.prior_sigma_m``).
    The back end's Mahalanobis *gate* of a prior (``backend.gate_chi2``) is another thing.
    """

    top_k: int = Field(10, ge=1, description="candidates retrieved per query")
    rerank: RerankConfig = RerankConfig()
    every_n_keyframes: int = Field(1, ge=1, description="query at every Nth keyframe")
    search: Literal["local", "global"] = Field(
        "global",
        description="with a prediction: 'local' asks only the map near it (search_radius_*, "
        "global_fallback); 'global' the whole map, so that answers are not drawn to a wrong "
        "estimate and the relocalization vote hears the map's own view",
    )
    search_radius_k_sigma: float = Field(
        3.0, gt=0, description="local search radius in predicted sigmas"
    )
    search_radius_min_m: float = Field(5.0, gt=0, description="smallest search radius")
    search_radius_max_m: float = Field(40.0, gt=0, description="largest search radius")
    global_when_unlocalized: bool = Field(
        True, description="query the whole map when there is no prediction (else: no prior)"
    )
    global_fallback: bool = Field(
        True,
        description="when no local candidate is within max_descriptor_distance, query the "
        "whole map (the back end then notices a wrong alignment and relocalizes)",
    )
    distinct_place_m: float = Field(
        5.0, ge=0, description="candidates nearer than this to the best are the same place"
    )
    max_descriptor_distance: float = Field(
        2.0, gt=0, le=2, description="a best distance above this gives no prior (2 = keep all)"
    )
    prior_sigma: PriorSigmaConfig = PriorSigmaConfig()
    yaw: YawConfig = YawConfig()
    map_scale: MapScaleConfig = MapScaleConfig()
    bridge_max_sec: float = Field(
        30.0,
        ge=0,
        description="after a loss the last poses guide the new segment for this long: "
        "its speed scale, and with search local its search area (0: off)",
    )
    bridge_sigma_m: float = Field(5.0, gt=0, description="... with this sigma at the loss")
    bridge_sigma_growth_mps: float = Field(
        1.0, ge=0, description="... growing this much per second since the last pose"
    )
    bridge_speed_scale: bool = Field(
        True, description="... and take the new segment's scale from the speed before the loss"
    )
    repeated_match: Literal["independent", "yaw", "yaw_and_position"] = Field(
        "yaw",
        description="the n-th prior in a row from one map keyframe: its sigmas as they are, "
        "or those named x sqrt(n) (one keyframe's errors repeat, they do not average out)",
    )

    @model_validator(mode="before")
    @classmethod
    def _renamed(cls, data: object) -> object:
        return reject_renamed_keys(data, _RENAMED)

    @model_validator(mode="after")
    def _consistent(self) -> RetrievalConfig:
        if self.search_radius_min_m > self.search_radius_max_m:
            raise ValueError(
                f"search_radius_min_m ({self.search_radius_min_m}) exceeds "
                f"search_radius_max_m ({self.search_radius_max_m})"
            )
        if self.rerank.enabled and self.rerank.top_k > self.top_k:
            raise ValueError(
                f"rerank.top_k ({self.rerank.top_k}) exceeds top_k ({self.top_k}): only "
                "retrieved candidates can be re-ranked"
            )
        return self


class LocalizeConfig(StrictModel):
    """Everything ``localize`` needs besides the sequence, map database and model."""

    vo: VOConfig = VOConfig()
    backend: BackendConfig = BackendConfig()
    retrieval: RetrievalConfig = RetrievalConfig()
    camera_height_m: float | None = Field(
        None,
        gt=0,
        description="carrying height of the camera above the ground: the VO's metric scale "
        "(null: measured from the map database's range images)",
    )
    device: str = Field("cpu", description="torch device of the descriptor model")
    threads: int = Field(1, ge=1, description="torch CPU threads (batch-1 inference)")
