"""i3dLoc: cross-domain transfer + spherical CNN + NetVLAD (and i3d-Net, its 2D variant).

Images are first transferred to the LiDAR domain (``y_hat = q_phi1(z_G)``); then one shared
descriptor head describes both ``y_hat`` and real range projections ``y``, so that the two
domains meet in one descriptor space. The head is the yaw-invariant ``SphericalNetVLAD``
for i3dLoc, or a 2D CNN + NetVLAD for the i3d-Net ablation (no spherical convolution).
"""

from __future__ import annotations

import torch
from torch import nn

from .base import DescriptorModel
from .transfer import CrossDomainTransfer


class I3dLoc(DescriptorModel):
    """Transfer + shared range-descriptor head; ``head`` maps ``[B x 1 x H x W] -> [B x D]``."""

    has_transfer = True
    trace_batch1 = True  # pure torch: batch 1 through a frozen trace (traced.py)

    def __init__(self, height: int, width: int, transfer: CrossDomainTransfer, head: nn.Module):
        super().__init__(height, width, head.out_dim, transfer.image_scale)
        self.transfer = transfer
        self.head = head

    def _describe_images(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.transfer.image_to_range(x))

    def _describe_ranges(self, y: torch.Tensor) -> torch.Tensor:
        return self.head(y)

    def describe_images_and_ranges(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Descriptors ``[B x D]`` and range predictions y_hat ``[B x 1 x H x W]`` (in the
        normalized units of the map's projections) of images ``[B x 3 x H x W]``."""
        self.check_input(x, self.image_shape, "images")
        return self._batch1_call("images_and_ranges", self._describe_images_and_ranges, x)

    def _describe_images_and_ranges(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        range_pred = self.transfer.image_to_range(x)
        return self.head(range_pred), range_pred

    def transfer_forward(
        self, x: torch.Tensor, y: torch.Tensor | None = None
    ) -> dict[str, torch.Tensor]:
        """Training pass of the transfer; see ``CrossDomainTransfer.forward`` for the keys.

        Args:
            x: ``[B x 3 x H x W]`` images; y: ``[B x 1 x H x W]`` paired projections or None.
        """
        self.check_input(x, self.image_shape, "images")
        if y is not None:
            self.check_input(y, self.range_shape, "ranges")
        return self.transfer(x, y)

    def discriminate(self, y: torch.Tensor) -> torch.Tensor:
        """D_beta logits ``[B x 1 x H/4 x W/4]`` of ranges ``[B x 1 x H x W]`` (real or y_hat)."""
        return self.transfer.discriminator(y)

    def discriminator_parameters(self) -> list[nn.Parameter]:
        return list(self.transfer.discriminator.parameters())

    def generator_parameters(self) -> list[nn.Parameter]:
        """Everything but D_beta: transfer encoders/decoders, classifier and the head."""
        disc = {id(p) for p in self.discriminator_parameters()}
        return [p for p in self.parameters() if id(p) not in disc]


class I3dNet(I3dLoc):
    """i3d-Net: the same transfer with a 2D CNN + NetVLAD head instead of the spherical CNN."""
