"""``get_model(config)``: build any descriptor model from a ``ModelConfig``."""

from __future__ import annotations

import torch

from .base import DescriptorModel
from .baselines import CNNNetVLAD, GlobalPoolBranch, NetVLADBaseline, TwoBranchNet, make_backbone
from .config import ModelConfig
from .errors import ModelError
from .i3dloc import I3dLoc, I3dNet
from .spherical import SphericalNetVLAD
from .transfer import CrossDomainTransfer


def resolve_device(device: str | torch.device) -> torch.device:
    """``torch.device`` of ``device``; ``ModelError`` if it names CUDA and none is available."""
    try:
        device = torch.device(device)
    except (RuntimeError, TypeError) as exc:
        raise ModelError(f"unknown device {device!r} ({exc})") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ModelError(f"device {device} asked for, but CUDA is not available here")
    return device


def get_model(
    config: ModelConfig, device: str | torch.device = "cpu", dtype: torch.dtype = torch.float32
) -> DescriptorModel:
    """Build the model ``config.name`` (i3dloc, i3dnet, netvlad, twobranch) on ``device``."""
    H, W = config.height, config.width
    cnn, vlad = config.cnn, config.netvlad
    if config.name in ("i3dloc", "i3dnet"):
        t = config.transfer
        transfer = CrossDomainTransfer(
            t.channels,
            t.code_channels,
            t.decoder_channels,
            t.disc_channels,
            t.n_conditions,
            t.recon_uses_condition,
            t.input_norm,
            t.image_encoder_blocks,
            t.image_scale,
        )
        if config.name == "i3dloc":
            s = config.spherical
            layers = list(zip(s.channels, s.lmax, s.grids, strict=True))
            head = SphericalNetVLAD(1, (H, W), layers, vlad.clusters, vlad.out_dim)
            model: DescriptorModel = I3dLoc(H, W, transfer, head)
        else:
            head = CNNNetVLAD(
                make_backbone(cnn.backbone, 1, cnn.channels), vlad.clusters, vlad.out_dim
            )
            model = I3dNet(H, W, transfer, head)
    elif config.name == "netvlad":
        model = NetVLADBaseline(
            H,
            W,
            CNNNetVLAD(make_backbone(cnn.backbone, 3, cnn.channels), vlad.clusters, vlad.out_dim),
            CNNNetVLAD(make_backbone(cnn.backbone, 1, cnn.channels), vlad.clusters, vlad.out_dim),
        )
    elif config.name == "twobranch":
        model = TwoBranchNet(
            H,
            W,
            GlobalPoolBranch(make_backbone(cnn.backbone, 3, cnn.channels), config.twobranch_dim),
            GlobalPoolBranch(make_backbone(cnn.backbone, 1, cnn.channels), config.twobranch_dim),
        )
    else:  # unreachable: ModelConfig validates the name
        raise ModelError(f"unknown model {config.name!r}")
    model.range_scale_m = config.range_scale_m
    return model.to(device=resolve_device(device), dtype=dtype)


def count_parameters(model: torch.nn.Module, trainable_only: bool = True) -> int:
    return sum(p.numel() for p in model.parameters() if p.requires_grad or not trainable_only)
