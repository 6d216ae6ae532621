"""Small building blocks shared by the 2D networks: convolutions that respect the equirect seam.

Columns of an equirect image wrap around (longitude), rows do not (latitude). Padding the
columns circularly makes every convolution here commute with a circular column shift, i.e.
a yaw rotation of the camera, for shifts that are a multiple of the network's total stride.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class EquirectConv2d(nn.Module):
    """3x3 (or k x k) convolution, circular padding across the seam, zeros at the poles."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int = 3, stride: int = 1):
        super().__init__()
        self.pad = kernel_size // 2
        # zero padding of the rows inside the conv, circular padding of the columns by hand
        self.conv = nn.Conv2d(
            in_channels, out_channels, kernel_size, stride=stride, padding=(self.pad, 0)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``[B x C_in x H x W]`` -> ``[B x C_out x H / stride x W / stride]``."""
        if self.pad:
            x = F.pad(x, (self.pad, self.pad, 0, 0), mode="circular")
        if torch.is_grad_enabled() and x.shape[0] > 1:
            # oneDNN's backward is 1.2-2x faster on channels-last inputs (eval/bench_train.py)
            x = x.contiguous(memory_format=torch.channels_last)
        return self.conv(x)


class LocalContrastNorm(nn.Module):
    """Luminance, minus its local mean, over its local standard deviation (Gaussian windows
    of ``sigma_px``, circular across the seam, replicated at the poles).

    A fixed (not learned) input normalization that removes what conditions change most:
    global brightness and gain (night, exposure), colour casts (dusk, autumn) and slow
    illumination gradients, keeping edges and texture. ``[B x 3 x H x W]`` RGB in [0, 1]
    -> ``[B x 1 x H x W]``, roughly in [-3, 3]; ``eps`` limits the gain in flat regions.
    """

    LUMA = (0.299, 0.587, 0.114)

    def __init__(self, sigma_px: float = 4.0, eps: float = 0.01):
        super().__init__()
        radius = max(1, int(round(3.0 * sigma_px)))
        taps = torch.exp(-0.5 * (torch.arange(-radius, radius + 1.0) / sigma_px) ** 2)
        self.radius, self.eps = radius, eps
        self.register_buffer("taps", (taps / taps.sum()).reshape(1, 1, 1, -1), persistent=False)
        self.register_buffer("luma", torch.tensor(self.LUMA).reshape(1, 3, 1, 1), persistent=False)
        self._blur_cache: tuple | None = None  # (H, W, dtype, device), B_rows, B_cols

    def blur(self, g: torch.Tensor) -> torch.Tensor:
        """Separable Gaussian blur of ``[B x 1 x H x W]``: ``B_rows @ g @ B_cols^T`` with the
        padding folded into the two matrices (two small matmuls instead of pads and convs)."""
        B_rows, B_cols = self._blur_matrices(g.shape[2], g.shape[3], g.dtype, g.device)
        return B_rows @ g @ B_cols.T

    def _blur_matrices(self, H: int, W: int, dtype: torch.dtype, device: torch.device):
        key = (H, W, dtype, device, torch.is_inference_mode_enabled())  # see NetVLAD
        if self._blur_cache is None or self._blur_cache[0] != key:
            taps = self.taps.reshape(-1).double().cpu()
            offsets = torch.arange(-self.radius, self.radius + 1)

            def matrix(n: int, circular: bool) -> torch.Tensor:
                src = torch.arange(n)[:, None] + offsets[None, :]  # [n, taps]
                src = src % n if circular else src.clamp(0, n - 1)  # seam wraps, poles repeat
                M = torch.zeros(n, n, dtype=torch.float64)
                M.scatter_add_(1, src, taps.expand(n, -1).contiguous())
                return M.to(dtype=dtype, device=device)

            self._blur_cache = (key, matrix(H, circular=False), matrix(W, circular=True))
        return self._blur_cache[1], self._blur_cache[2]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        g = (x * self.luma.to(x.dtype)).sum(dim=1, keepdim=True)
        d = g - self.blur(g)
        return d / (torch.sqrt(self.blur(d * d)) + self.eps)


def conv_block(
    in_channels: int, out_channels: int, stride: int = 1, norm: bool = True
) -> nn.Module:
    """EquirectConv2d -> GroupNorm (batch-size independent) -> LeakyReLU."""
    layers: list[nn.Module] = [EquirectConv2d(in_channels, out_channels, 3, stride)]
    if norm:
        layers.append(nn.GroupNorm(min(8, out_channels), out_channels))
    layers.append(nn.LeakyReLU(0.1))
    return nn.Sequential(*layers)


def up_block(in_channels: int, out_channels: int) -> nn.Module:
    """x2 upsampling: conv block to 4x the channels at low resolution, then pixel shuffle.

    Computing at the low resolution is ~4x cheaper than upsample-then-conv; a shift by 2k
    columns of the output is a shift by k columns of the input, so yaw equivariance holds.
    """
    return nn.Sequential(conv_block(in_channels, 4 * out_channels), nn.PixelShuffle(2))


class SmallCNN(nn.Module):
    """Plain 2D backbone: one stride-2 conv block per entry of ``channels``."""

    def __init__(self, in_channels: int, channels: tuple[int, ...]):
        super().__init__()
        blocks, c = [], in_channels
        for c_out in channels:
            blocks.append(conv_block(c, c_out, stride=2))
            c = c_out
        self.blocks = nn.Sequential(*blocks)
        self.out_channels = c

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``[B x C_in x H x W]`` -> ``[B x C x H / 2^n x W / 2^n]``."""
        return self.blocks(x)


# VGG16 up to conv5_3 (ReLU), "M" = 2x2 max pool; the pool after conv5 is left out, as in NetVLAD.
_VGG16_CONV5 = (64, 64, "M", 128, 128, "M", 256, 256, 256, "M", 512, 512, 512, "M", 512, 512, 512)


class VGG16Conv5(nn.Module):
    """VGG16 convolutional layers up to conv5_3, built from scratch (random init, no download)."""

    def __init__(self, in_channels: int = 3):
        super().__init__()
        layers: list[nn.Module] = []
        c = in_channels
        for v in _VGG16_CONV5:
            if v == "M":
                layers.append(nn.MaxPool2d(2))
            else:
                layers += [nn.Conv2d(c, v, 3, padding=1), nn.ReLU(inplace=True)]
                c = v
        self.features = nn.Sequential(*layers)
        self.out_channels = c

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``[B x C_in x H x W]`` -> ``[B x 512 x H / 16 x W / 16]``."""
        return self.features(x)
