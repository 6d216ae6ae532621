"""Cross-domain transfer of i3dLoc: camera image -> LiDAR-like range projection, and back.

    x --p_theta1--> (z_G, z_C)        image encoder: geometry code, condition code
    z_G --q_phi1--> y_hat             range decoder: range prediction in the LiDAR domain
    y --p_theta2--> z_hat_G           LiDAR encoder (also applied to y_hat)
    (p_theta2(y_hat), z_C) --q_phi2--> x_hat   image decoder (cycle x -> y_hat -> x_hat)
    D_beta(y or y_hat)                patch discriminator: real projection vs prediction

z_G, z_C and z_hat_G have the same shape ``[B x C_z x H/4 x W/4]`` so that the triplet
L_M = max(0, lambda_1 + d(z_G, z_hat_G) - d(z_G, z_C)) compares them (flattened, L2).
The image decoder gets z_C besides the geometry of y_hat because appearance (lighting,
season) cannot be recovered from geometry alone; ``recon_uses_condition=False`` drops it.
All convolutions pad the seam circularly (``layers.py``): a yaw shift of x by a multiple
of 4 columns shifts every code and prediction by the same angle.
"""

from __future__ import annotations

import torch
from torch import nn

from .layers import EquirectConv2d, LocalContrastNorm, conv_block, up_block


class Encoder(nn.Module):
    """``stem`` + two stride-2 conv blocks, ``blocks`` conv blocks, a 1x1 head:
    ``[B x C_in x H x W]`` -> ``[B x C_out x H/4s x W/4s]``, ``s = 2 ** stem``."""

    def __init__(
        self,
        in_channels: int,
        channels: tuple[int, int],
        out_channels: int,
        blocks: int = 1,
        stem: int = 0,
    ):
        super().__init__()
        stem_blocks = [
            conv_block(in_channels if i == 0 else channels[0], channels[0], stride=2)
            for i in range(stem)
        ]
        self.body = nn.Sequential(
            *stem_blocks,
            conv_block(channels[0] if stem else in_channels, channels[0], stride=2),
            conv_block(channels[0], channels[1], stride=2),
            *(conv_block(channels[1], channels[1]) for _ in range(blocks)),
        )
        self.head = nn.Conv2d(channels[1], out_channels, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.body(x))


class Decoder(nn.Module):
    """Two x2 up blocks and an output conv: ``[B x C_in x h x w] -> [B x C_out x 4h x 4w]``."""

    def __init__(self, in_channels: int, channels: tuple[int, int], out_channels: int):
        super().__init__()
        self.body = nn.Sequential(
            up_block(in_channels, channels[0]), up_block(channels[0], channels[1])
        )
        self.head = EquirectConv2d(channels[1], out_channels, 3)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.head(self.body(z))


class Discriminator(nn.Module):
    """PatchGAN-like D_beta: ``[B x 1 x H x W]`` ranges -> ``[B x 1 x H/4 x W/4]`` logits."""

    def __init__(self, channels: tuple[int, int]):
        super().__init__()
        self.net = nn.Sequential(
            conv_block(1, channels[0], stride=2, norm=False),
            conv_block(channels[0], channels[1], stride=2, norm=False),
            nn.Conv2d(channels[1], 1, 1),
        )

    def forward(self, y: torch.Tensor) -> torch.Tensor:
        return self.net(y)


class CrossDomainTransfer(nn.Module):
    """p_theta1, q_phi1, p_theta2, q_phi2, D_beta and the condition classifier on z_C."""

    def __init__(
        self,
        channels: tuple[int, int] = (16, 32),
        code_channels: int = 16,
        decoder_channels: tuple[int, int] = (16, 8),
        disc_channels: tuple[int, int] = (16, 32),
        n_conditions: int = 4,
        recon_uses_condition: bool = True,
        input_norm: str = "none",
        image_encoder_blocks: int = 1,
        image_scale: int = 1,
    ):
        super().__init__()
        self.code_channels = code_channels
        self.image_scale = image_scale
        self.recon_uses_condition = recon_uses_condition
        # "local_contrast": p_theta1 sees normalized luminance only (LocalContrastNorm), its
        # window in image pixels: the same angle at any image_scale
        self.input_norm = (
            LocalContrastNorm(sigma_px=4.0 * image_scale)
            if input_norm == "local_contrast"
            else None
        )
        in_channels = 3 if self.input_norm is None else 1
        stem = {1: 0, 2: 1}[image_scale]  # images at 2x the range size: one more stride 2
        self.image_encoder = Encoder(  # p_theta1
            in_channels, channels, 2 * code_channels, image_encoder_blocks, stem
        )
        self.range_decoder = Decoder(code_channels, decoder_channels, 1)  # q_phi1
        self.lidar_encoder = Encoder(1, channels, code_channels)  # p_theta2
        recon_in = code_channels * (2 if recon_uses_condition else 1)
        self.image_decoder = Decoder(recon_in, decoder_channels, 3)  # q_phi2
        self.condition_head = nn.Linear(code_channels, n_conditions)
        self.discriminator = Discriminator(disc_channels)  # D_beta

    def encode_image(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``[B x 3 x sH x sW]`` (``s = image_scale``) -> ``(z_G, z_C)``, each
        ``[B x C_z x H/4 x W/4]``."""
        z = self.image_encoder(x if self.input_norm is None else self.input_norm(x))
        return z[:, : self.code_channels], z[:, self.code_channels :]

    def predict_range(self, z_geometry: torch.Tensor) -> torch.Tensor:
        """``z_G [B x C_z x h x w]`` -> ``y_hat [B x 1 x 4h x 4w]`` >= 0 (softplus)."""
        return nn.functional.softplus(self.range_decoder(z_geometry))

    def image_to_range(self, x: torch.Tensor) -> torch.Tensor:
        """``[B x 3 x sH x sW]`` images -> ``[B x 1 x H x W]`` range predictions."""
        return self.predict_range(self.encode_image(x)[0])

    def forward(self, x: torch.Tensor, y: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """Run the transfer for training.

        Args:
            x: ``[B x 3 x sH x sW]`` images in [0, 1] (``s = image_scale``).
            y: ``[B x 1 x H x W]`` paired LiDAR range projections, or None.
        Returns:
            ``z_geometry``, ``z_condition`` and, when y is given, ``z_geometry_lidar``
            (= p_theta2(y)): ``[B x C_z x H/4 x W/4]``; ``range_pred`` ``[B x 1 x H x W]``;
            ``image_recon`` ``[B x 3 x H x W]`` in (0, 1) (at the range size); ``condition_logits``
            ``[B x n_conditions]``; ``disc_fake`` ``[B x 1 x H/4 x W/4]`` (D_beta(y_hat),
            gradients flow into the generator; the discriminator step detaches y_hat itself).
        """
        z_geometry, z_condition = self.encode_image(x)
        range_pred = self.predict_range(z_geometry)
        recon_in = self.lidar_encoder(range_pred)
        if self.recon_uses_condition:
            recon_in = torch.cat([recon_in, z_condition], dim=1)
        out = {
            "z_geometry": z_geometry,
            "z_condition": z_condition,
            "range_pred": range_pred,
            "image_recon": torch.sigmoid(self.image_decoder(recon_in)),
            "condition_logits": self.condition_head(z_condition.mean(dim=(2, 3))),
            "disc_fake": self.discriminator(range_pred),
        }
        if y is not None:
            out["z_geometry_lidar"] = self.lidar_encoder(y)
        return out

    def image_to_range_parameters(self) -> list[nn.Parameter]:
        """p_theta1 and q_phi1: what ``image_to_range`` computes with."""
        return [*self.image_encoder.parameters(), *self.range_decoder.parameters()]

    def generator_parameters(self) -> list[nn.Parameter]:
        """All parameters except the discriminator's (for the generator optimizer)."""
        disc = {id(p) for p in self.discriminator.parameters()}
        return [p for p in self.parameters() if id(p) not in disc]
