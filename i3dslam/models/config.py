"""Typed configuration of the descriptor models and of their losses.

``ModelConfig`` chooses the model (``name``) and holds one sub-model per component; each
component's constructor takes plain arguments, ``get_model`` (``factory.py``) wires them.
``LossConfig`` holds the margins (lambda_1..lambda_5 of i3dLoc), the loss weights and the
ablation switch of the cross-domain transfer.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from ..config import StrictModel

# Ranges enter every model as range / range_scale_m, clipped to [0, 1] (0 = no return);
# checkpoints saved before the scale was part of the config were trained with this one.
DEFAULT_RANGE_SCALE_M = 30.0

ModelName = Literal["i3dloc", "i3dnet", "netvlad", "twobranch"]
TransferTerms = Literal["recon", "recon_gan", "recon_gan_mi", "full"]


class TransferConfig(StrictModel):
    """Cross-domain transfer: image -> (z_G, z_C) -> range prediction -> image again."""

    channels: tuple[int, int] = Field((16, 32), description="encoder widths (stride 2 each)")
    code_channels: int = Field(16, ge=1, description="channels of z_G and of z_C each")
    decoder_channels: tuple[int, int] = Field((16, 8), description="decoder widths (x2 up each)")
    image_encoder_blocks: int = Field(
        1, ge=1, description="conv blocks of p_theta1 at 1/4 resolution (more: wider context)"
    )
    disc_channels: tuple[int, int] = Field((16, 32), description="discriminator widths")
    n_conditions: int = Field(4, ge=1, description="classes of the condition classifier on z_C")
    recon_uses_condition: bool = Field(
        True, description="q_phi2 sees z_C besides the features of the range prediction"
    )
    image_scale: Literal[1, 2] = Field(
        1,
        description="camera images enter p_theta1 at this multiple of the range size "
        "(2: 128x128 images for 64x64 ranges, one more stride-2 block)",
    )
    input_norm: Literal["none", "local_contrast"] = Field(
        "none",
        description="fixed normalization of p_theta1's input (local_contrast: "
        "luminance over its local std, removing brightness, gain and colour casts)",
    )


class SphericalConfig(StrictModel):
    """Harmonic-domain spherical CNN: one (channels, lmax, output grid) per layer."""

    channels: tuple[int, ...] = (8, 16, 32)
    lmax: tuple[int, ...] = Field((24, 16, 8), description="band limit of each layer")
    grids: tuple[tuple[int, int], ...] = Field(
        ((32, 64), (16, 32), (16, 32)), description="(nlat, nlon) each layer resamples to"
    )

    @model_validator(mode="after")
    def _same_length(self) -> SphericalConfig:
        if not (len(self.channels) == len(self.lmax) == len(self.grids) >= 1):
            raise ValueError("channels, lmax and grids need one entry per layer (>= 1 layer)")
        return self


class CNNConfig(StrictModel):
    """2D backbone of the i3d-Net and NetVLAD baselines (equirect padding, stride 2 each)."""

    backbone: Literal["small", "vgg16"] = "small"
    channels: tuple[int, ...] = Field((16, 32, 64), description="widths of the small backbone")


class NetVLADConfig(StrictModel):
    clusters: int = Field(16, ge=1)
    out_dim: int | None = Field(None, ge=1, description="linear projection + L2 (None: K x C)")


class ModelConfig(StrictModel):
    """Which descriptor model to build, and the settings of its components."""

    name: ModelName = "i3dloc"
    height: int = Field(64, ge=16, description="equirect input rows")
    width: int = Field(64, ge=16, description="equirect input columns")
    transfer: TransferConfig = TransferConfig()
    spherical: SphericalConfig = SphericalConfig()
    cnn: CNNConfig = CNNConfig()
    netvlad: NetVLADConfig = NetVLADConfig()
    twobranch_dim: int = Field(256, ge=1, description="descriptor size of 'twobranch'")
    range_scale_m: float = Field(
        DEFAULT_RANGE_SCALE_M,
        gt=0,
        description="range input normalizer: range / this, clipped to [0, 1]; training "
        "samples, map databases and re-ranking projections all use it",
    )

    @property
    def image_size(self) -> tuple[int, int]:
        """(rows, columns) of the camera images the model takes (``_sizes`` allows an image
        scale only for the models with a transfer)."""
        return self.height * self.transfer.image_scale, self.width * self.transfer.image_scale

    @model_validator(mode="after")
    def _sizes(self) -> ModelConfig:
        stride = 16 if self.cnn.backbone == "vgg16" else 2 ** len(self.cnn.channels)
        if self.name != "i3dloc" and (self.height % stride or self.width % stride):
            raise ValueError(f"height and width must be multiples of {stride} for the 2D CNN")
        if self.transfer.image_scale != 1 and self.name not in ("i3dloc", "i3dnet"):
            raise ValueError(f"transfer.image_scale: model '{self.name}' has no transfer")
        if self.height % 4 or self.width % 4:
            raise ValueError("height and width must be multiples of 4 (transfer encoder)")
        grid_in = (self.height, self.width)
        for lmax, grid_out in zip(self.spherical.lmax, self.spherical.grids, strict=True):
            # mmax = lmax (triangular truncation); keeping m < nlon / 2 on both grids avoids
            # the Nyquist mode, which a real inverse FFT cannot represent.
            if lmax < 1 or lmax > min(grid_in[1], grid_out[1]) // 2:
                raise ValueError(
                    f"spherical lmax {lmax} must be in [1, nlon / 2] of grids {grid_in}, {grid_out}"
                )
            grid_in = grid_out
        return self


class LossConfig(StrictModel):
    """Margins, weights and ablation switch of L_Joint = L_Transfer + L_Domain + L_View."""

    transfer_terms: TransferTerms = Field(
        "full",
        description="ablation: recon | recon_gan (+L_GAN) | recon_gan_mi (+L_M) | full (+cond CE)",
    )
    gan_kind: Literal["lsgan", "bce"] = "lsgan"
    margin_mi: float = Field(0.5, ge=0, description="lambda_1 of L_M")
    margin_rot: float = Field(0.5, ge=0, description="lambda_2 of L_View (rotated versions)")
    margin_pos: float = Field(1.0, ge=0, description="lambda_3 of L_View (positives)")
    margin_domain_same: float = Field(0.5, ge=0, description="lambda_4 of L_Domain (same place)")
    margin_domain_pos: float = Field(1.0, ge=0, description="lambda_5 of L_Domain (positives)")
    weight_recon_image: float = Field(1.0, ge=0)
    weight_recon_range: float = Field(1.0, ge=0, description="supervised |y_hat - y| (paired)")
    weight_gan: float = Field(1.0, ge=0)
    weight_mi: float = Field(1.0, ge=0)
    weight_condition: float = Field(1.0, ge=0)
    weight_transfer: float = Field(1.0, ge=0)
    weight_domain: float = Field(1.0, ge=0)
    weight_view: float = Field(1.0, ge=0)

    @property
    def uses_gan(self) -> bool:
        return self.transfer_terms != "recon"

    @property
    def uses_mi(self) -> bool:
        return self.transfer_terms in ("recon_gan_mi", "full")

    @property
    def uses_condition(self) -> bool:
        return self.transfer_terms == "full"


def tiny_model_config(name: ModelName = "i3dloc") -> ModelConfig:
    """A very small model of each kind, for tests and smoke runs (not for results)."""
    return ModelConfig(
        name=name,
        transfer=TransferConfig(
            channels=(4, 8),
            code_channels=4,
            decoder_channels=(4, 4),
            disc_channels=(4, 4),
            n_conditions=3,
        ),
        spherical=SphericalConfig(channels=(4, 8), lmax=(12, 8), grids=((32, 64), (16, 32))),
        cnn=CNNConfig(channels=(4, 8)),
        netvlad=NetVLADConfig(clusters=4),
        twobranch_dim=16,
    )
