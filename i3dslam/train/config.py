"""Typed configuration of a training run: model, losses, training data, tuples and stages.

One ``TrainConfig`` tree per run, loaded from ``configs/train/<preset>.yaml`` and saved
resolved next to the checkpoint. Stage 1 trains the cross-domain transfer alone on paired
images and projections (models without a transfer skip it); stage 2 trains everything on
tuples with L_Joint = L_Transfer + L_Domain + L_View; stage 3 (off by default) trains the
image branch alone onto the frozen range head.
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import Field, model_validator

from ..config import StrictModel
from ..models.config import LossConfig, ModelConfig


class DataConfig(StrictModel):
    """Which training samples are made from the train traversals, and how."""

    sample_spacing_m: float = Field(1.0, gt=0, description="one sample per this much walking")
    max_range_m: float = Field(
        30.0,
        gt=0,
        description="range projection cut-off and normalizer (in a TrainConfig: the "
        "model's range_scale_m, which owns it)",
    )
    rotation_step_deg: float = Field(
        30.0, gt=0, le=180, description="yaw rotations 0, step, ..., < 360 cached per sample"
    )
    d_pos_m: float = Field(5.0, gt=0, description="positives: other traversals within this")
    d_neg_m: float = Field(20.0, gt=0, description="negatives: samples farther than this")

    @model_validator(mode="after")
    def _pos_below_neg(self) -> DataConfig:
        if self.d_pos_m >= self.d_neg_m:
            raise ValueError(f"d_pos_m ({self.d_pos_m}) must be below d_neg_m ({self.d_neg_m})")
        if abs(360.0 / self.rotation_step_deg - round(360.0 / self.rotation_step_deg)) > 1e-9:
            raise ValueError(f"rotation_step_deg {self.rotation_step_deg} must divide 360")
        return self

    @property
    def rotations_deg(self) -> list[float]:
        n = round(360.0 / self.rotation_step_deg)
        return [i * self.rotation_step_deg for i in range(n)]


class TupleConfig(StrictModel):
    """Shape of a tuple S = [S_a, {S_rot}, {S_pos}, {S_neg}] and how negatives are mined."""

    n_rot: int = Field(1, ge=0, description="rotated versions of the anchor")
    n_pos: int = Field(1, ge=0, description="positives (other traversals, within d_pos_m)")
    n_neg: int = Field(2, ge=1, description="negatives (beyond d_neg_m)")
    mining: Literal["random", "hard"] = Field(
        "hard", description="hard: half the negatives from the anchor's nearest in descriptor space"
    )
    hard_pool: int = Field(10, ge=1, description="hard negatives are drawn from this many nearest")
    mine_every: int = Field(
        1, ge=1, description="descriptor epochs between hard-negative minings (all samples)"
    )
    negatives: Literal["sampled", "in_batch"] = Field(
        "sampled",
        description="in_batch: no extra negatives are encoded; each anchor's n_neg come from "
        "the batch's other tuples (train/steps.py), hard-mined ones joining as anchors",
    )


class StageConfig(StrictModel):
    epochs: int = Field(1, ge=0)
    samples_per_epoch: int | None = Field(None, ge=1, description="None: every sample once")
    batch_size: int = Field(16, ge=1)
    lr: float = Field(1e-3, gt=0)
    lr_discriminator: float = Field(1e-3, gt=0)
    weight_decay: float = Field(0.0, ge=0)
    lr_schedule: Literal["constant", "cosine"] = Field(
        "cosine", description="cosine: lr decays per epoch from lr to lr_final_fraction * lr"
    )
    lr_final_fraction: float = Field(0.05, gt=0, le=1)

    def lr_at(self, base_lr: float, epoch: int) -> float:
        """Learning rate of ``epoch`` (0-based) under the schedule (stateless: resumable)."""
        if self.lr_schedule == "constant" or self.epochs <= 1:
            return base_lr
        f = self.lr_final_fraction
        return base_lr * (f + (1 - f) * 0.5 * (1 + math.cos(math.pi * epoch / (self.epochs - 1))))


class ImageStageConfig(StageConfig):
    """Stage 3: p_theta1 and q_phi1 alone, distilled onto the frozen range head
    (``train/steps.py DistillStep``)."""

    temperature: float = Field(0.07, gt=0, description="InfoNCE temperature (cosine similarity)")
    weight_range_l1: float = Field(1.0, ge=0, description="weight of L1(y_hat, y) beside InfoNCE")
    negatives: Literal["batch", "all_samples"] = Field(
        "batch",
        description="batch: the batch's other projections (samples of one world closer than "
        "d_neg_m excluded); all_samples: every training sample's projection at rotation 0, "
        "described once by the frozen head (same-world samples closer than d_pos_m excluded): "
        "each image must find its own place among all of its world's, as a retrieval does",
    )


class AugmentConfig(StrictModel):
    """Appearance augmentation of training images (so that unseen conditions, e.g. night,
    are less far from the training ones): random sky, point lights, pools of light and
    shadow, then photometric jitter
    ``x' = clip(b g_c mix(x, c)^gamma + noise)`` (``i3dslam/train/augment.py``)."""

    enabled: bool = False
    probability: float = Field(0.8, ge=0, le=1, description="share of images jittered")
    brightness: tuple[float, float] = Field((0.05, 1.5), description="log-uniform range of b")
    gamma: tuple[float, float] = (0.6, 1.6)
    channel_gain: float = Field(0.25, ge=0, description="g_c uniform in 1 +- this")
    contrast: tuple[float, float] = Field((0.5, 1.2), description="c: mix with the mean")
    noise_sigma: float = Field(0.03, ge=0, description="max std of Gaussian pixel noise")
    sky_probability: float = Field(
        0.0,
        ge=0,
        le=1,
        description="share of images whose sky (no return above the horizon) "
        "gets a random level: see train/augment.py",
    )
    invert_probability: float = Field(
        0.0, ge=0, le=1, description="share whose structure above the horizon is inverted"
    )
    lights_probability: float = Field(0.0, ge=0, le=1, description="share given bright specks")
    max_lights: int = Field(24, ge=1, description="at most this many specks per image")
    relight_probability: float = Field(
        0.0, ge=0, le=1, description="share multiplied by a smooth field of light pools"
    )
    max_pools: int = Field(4, ge=1, description="at most this many pools of light per image")
    fog_probability: float = Field(
        0.0, ge=0, le=1, description="share given distance fog from the paired ranges"
    )
    fog_visibility_m: tuple[float, float] = Field(
        (30.0, 300.0), description="log-uniform range of the visibility (5 % contrast)"
    )


class TrainConfig(StrictModel):
    """Everything ``train`` needs besides the dataset and the output path."""

    model: ModelConfig = ModelConfig()
    loss: LossConfig = LossConfig()
    data: DataConfig = DataConfig()
    tuples: TupleConfig = TupleConfig()
    augment: AugmentConfig = AugmentConfig()
    transfer_stage: StageConfig = StageConfig(epochs=4, batch_size=16)
    descriptor_stage: StageConfig = StageConfig(epochs=8, batch_size=8)
    image_stage: ImageStageConfig = ImageStageConfig(epochs=0, batch_size=64, lr=2e-3)
    init_parts: Literal["all", "head"] = Field(
        "all",
        description="what --init loads: all weights, or the range head only (spherical CNN + "
        "NetVLAD; the transfer starts afresh and may differ in its widths)",
    )
    seed: int = 0
    device: str = Field("cpu", description="cpu or cuda")
    threads: int = Field(1, ge=1, description="torch CPU threads (1 is fastest on a busy host)")
    checkpoint_every: int = Field(1, ge=1, description="epochs between resumable states")

    @model_validator(mode="before")
    @classmethod
    def _range_scale_from_model(cls, values):
        """The model owns the range normalizer: ``data.max_range_m`` follows
        ``model.range_scale_m`` unless given, and must then agree with it."""
        if not isinstance(values, dict):
            return values
        model, data = values.get("model", {}), values.get("data", {})
        scale = model.get("range_scale_m") if isinstance(model, dict) else model.range_scale_m
        given = (
            data.get("max_range_m")
            if isinstance(data, dict)
            else (data.max_range_m if "max_range_m" in data.model_fields_set else None)
        )
        if scale is None or given is None:
            value = scale if scale is not None else given
            if value is not None:
                values = {
                    **values,
                    "data": {
                        **(data if isinstance(data, dict) else data.model_dump()),
                        "max_range_m": value,
                    },
                }
                if scale is None:
                    values["model"] = {
                        **(model if isinstance(model, dict) else model.model_dump()),
                        "range_scale_m": value,
                    }
            return values
        if float(scale) != float(given):
            raise ValueError(
                f"data.max_range_m ({given}) differs from model.range_scale_m "
                f"({scale}): the model owns the range scale, set only that"
            )
        return values
