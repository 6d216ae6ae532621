"""Typed settings of online localization (``i3dslam localize``): VO, back end, retrieval.

One tree, loaded from ``configs/localize/<preset>.yaml``; the resolved tree is written to
every run folder as ``localize_config.yaml``. ``vo`` and ``backend`` are the stages' own
configs (``VOConfig``, ``BackendConfig``): omitted keys take their defaults.
"""

from __future__ import annotations

from pydantic import Field, model_validator

from ..backend.config import BackendConfig
from ..config import StrictModel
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


class RetrievalConfig(StrictModel):
    """When and where the map database is queried, and which answers become priors.

    With a position prediction of the keyframe (its segment is aligned to the map) the query
    is *gated*: only map keyframes within ``radius = clip(gate_k_sigma * sqrt(max eigenvalue
    of the predicted covariance), gate_min_radius_m, gate_max_radius_m)`` are candidates.
    Without one it is *global*. The prior's sigma comes from the best distance and its margin
    to the best candidate of a *different place* (more than ``distinct_place_m`` away), as
    ``backend.sigma_from_retrieval`` maps them.
    """

    top_k: int = Field(10, ge=1, description="candidates retrieved per query")
    rerank: RerankConfig = RerankConfig()
    every_n_keyframes: int = Field(1, ge=1, description="query at every Nth keyframe")
    gate_k_sigma: float = Field(3.0, gt=0, description="gate radius in predicted sigmas")
    gate_min_radius_m: float = Field(5.0, gt=0, description="smallest gate radius")
    gate_max_radius_m: float = Field(40.0, gt=0, description="largest gate radius")
    global_when_unlocalized: bool = Field(
        True, description="query the whole map when there is no prediction (else: no prior)"
    )
    global_fallback: bool = Field(
        True,
        description="when no gated candidate is within max_descriptor_distance, query the "
        "whole map (the back end then notices a wrong alignment and relocalizes)",
    )
    distinct_place_m: float = Field(
        5.0, ge=0, description="candidates nearer than this to the best are the same place"
    )
    max_descriptor_distance: float = Field(
        2.0, gt=0, le=2, description="a best distance above this gives no prior (2 = keep all)"
    )

    @model_validator(mode="after")
    def _radii_ordered(self) -> RetrievalConfig:
        if self.gate_min_radius_m > self.gate_max_radius_m:
            raise ValueError(
                f"gate_min_radius_m ({self.gate_min_radius_m}) exceeds "
                f"gate_max_radius_m ({self.gate_max_radius_m})"
            )
        return self


class LocalizeConfig(StrictModel):
    """Everything ``localize`` needs besides the sequence, map database and model."""

    vo: VOConfig = VOConfig()
    backend: BackendConfig = BackendConfig()
    retrieval: RetrievalConfig = RetrievalConfig()
    device: str = Field("cpu", description="torch device of the descriptor model")
    threads: int = Field(1, ge=1, description="torch CPU threads (batch-1 inference)")
