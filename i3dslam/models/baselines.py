"""Baselines built from the same parts: NetVLAD (two 2D branches) and a 2D3D-MatchNet-like net.

Neither has the cross-domain transfer: each domain gets its own branch and only the metric
losses (L_Domain, L_View) train them.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .base import DescriptorModel
from .layers import SmallCNN, VGG16Conv5
from .netvlad import NetVLAD


def make_backbone(backbone: str, in_channels: int, channels: tuple[int, ...]) -> nn.Module:
    """``"small"`` (``SmallCNN``) or ``"vgg16"`` (VGG16 up to conv5_3); has ``out_channels``."""
    if backbone == "vgg16":
        return VGG16Conv5(in_channels)
    if backbone == "small":
        return SmallCNN(in_channels, channels)
    raise ValueError(f"unknown backbone {backbone!r} (small, vgg16)")


class CNNNetVLAD(nn.Module):
    """2D CNN + NetVLAD: ``[B x C_in x H x W] -> [B x D]`` L2-normalized."""

    def __init__(self, backbone: nn.Module, clusters: int = 16, out_dim: int | None = None):
        super().__init__()
        self.backbone = backbone
        self.netvlad = NetVLAD(backbone.out_channels, clusters, out_dim)
        self.out_dim = self.netvlad.out_dim

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.netvlad(self.backbone(x))


class NetVLADBaseline(DescriptorModel):
    """One CNN + NetVLAD branch on images, another on range projections (no weight sharing)."""

    trace_batch1 = True  # pure torch: batch 1 through a frozen trace (traced.py)

    def __init__(self, height: int, width: int, image_branch: CNNNetVLAD, range_branch: CNNNetVLAD):
        if image_branch.out_dim != range_branch.out_dim:
            raise ValueError("image and range branches must give descriptors of one size")
        super().__init__(height, width, image_branch.out_dim)
        self.image_branch, self.range_branch = image_branch, range_branch

    def _describe_images(self, x: torch.Tensor) -> torch.Tensor:
        return self.image_branch(x)

    def _describe_ranges(self, y: torch.Tensor) -> torch.Tensor:
        return self.range_branch(y)


class GlobalPoolBranch(nn.Module):
    """CNN -> global max pool -> MLP -> L2: the 2D branch of a 2D3D-MatchNet-like network."""

    def __init__(self, backbone: nn.Module, out_dim: int):
        super().__init__()
        self.backbone = backbone
        c = backbone.out_channels
        self.mlp = nn.Sequential(nn.Linear(c, 2 * c), nn.LeakyReLU(0.1), nn.Linear(2 * c, out_dim))
        self.out_dim = out_dim

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.normalize(self.mlp(self.backbone(x).amax(dim=(2, 3))), dim=-1)


class TwoBranchNet(DescriptorModel):
    """2D3D-MatchNet-like triplet network: separate image and range branches, pooled + MLP.

    The original describes image patches and point-cloud segments (PointNet); here both
    inputs are equirect maps, so both branches are CNNs with global max pooling.
    """

    trace_batch1 = True  # pure torch: batch 1 through a frozen trace (traced.py)

    def __init__(
        self,
        height: int,
        width: int,
        image_branch: GlobalPoolBranch,
        range_branch: GlobalPoolBranch,
    ):
        super().__init__(height, width, image_branch.out_dim)
        self.image_branch, self.range_branch = image_branch, range_branch

    def _describe_images(self, x: torch.Tensor) -> torch.Tensor:
        return self.image_branch(x)

    def _describe_ranges(self, y: torch.Tensor) -> torch.Tensor:
        return self.range_branch(y)
