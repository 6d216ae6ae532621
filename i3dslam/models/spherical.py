"""Spherical convolutions in the harmonic domain and the spherical descriptor network.

A ``SphericalConv`` takes the real SHT of each input channel (``torch_harmonics.RealSHT``,
equiangular grid), multiplies the coefficients by learned zonal filters ``w[o, i, l]``
(one weight per degree l, the same for every order m, mixing channels) and synthesizes
the result on a possibly coarser output grid (``InverseRealSHT``), followed by instance
normalization (affine) and a LeakyReLU.

Why this is yaw-equivariant: a yaw rotation is a circular shift of the equirect columns,
which multiplies coefficient (l, m) by exp(-i m phi). A filter that depends on l only
commutes with that phase, so the output is the input's output shifted by the same angle;
for shifts that are whole columns on every grid (e.g. multiples of 4 columns of a 64-wide
input resampled to 32 columns) it holds to float precision. Full SO(3) equivariance would
need a band-limited nonlinearity; the pointwise one here keeps the yaw part exact.

Grid convention: torch-harmonics' equiangular grid has nodes at the poles (theta_k =
pi k / (nlat - 1)), while equirect pixel centres sit at (k + 0.5) pi / nlat. We treat image
rows as the grid nodes: a latitude stretch of at most half a pixel, irrelevant to yaw.

Each layer's linear part runs with torch-harmonics' own quadrature weights and Legendre
tables but fewer, larger calls: one rFFT, three batched matmuls over the orders m (forward
Legendre, zonal filter, inverse Legendre; real and imaginary parts and the batch as matrix
columns) and one inverse rFFT -- the same numbers as the transforms themselves
(``filter_transforms``) to float rounding, with less of the per-call overhead. In training
the filter matrix is rebuilt from ``weight`` at every call so that gradients flow into it
(fwd + bwd of the three layers at batch 40: ~1.3x faster than through the transforms).

Cost: see ``eval/bench_descriptor.py`` and the README.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn
from torch_harmonics import InverseRealSHT, RealSHT
from torch_harmonics.quadrature import precompute_latitudes

from .netvlad import NetVLAD


class SphericalConv(nn.Module):
    """Harmonic-domain spherical convolution with zonal filters, resampling between grids."""

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        grid_in: tuple[int, int],
        grid_out: tuple[int, int],
        lmax: int,
    ):
        super().__init__()
        self.grid_in, self.grid_out, self.lmax = tuple(grid_in), tuple(grid_out), lmax
        self.sht = RealSHT(*grid_in, lmax=lmax, mmax=lmax, grid="equiangular")
        self.isht = InverseRealSHT(*grid_out, lmax=lmax, mmax=lmax, grid="equiangular")
        # Variance-preserving init: each output coefficient sums in_channels products.
        self.weight = nn.Parameter(
            torch.randn(out_channels, in_channels, lmax) / math.sqrt(in_channels)
        )
        # Instance norm (per channel over the sphere; exactly shift-equivariant): without it
        # the mean (l = 0) of non-negative inputs dominates and all positions look alike.
        self.norm = nn.InstanceNorm2d(out_channels, affine=True)
        self._operator_cache: tuple | None = None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``[B x C_in x nlat_in x nlon_in]`` -> ``[B x C_out x nlat_out x nlon_out]``."""
        h = self.filter_operator(x)
        # instance norm as a group norm of one channel per group: the same statistics and
        # affine, one fused kernel instead of InstanceNorm2d's reshape-repeat-batch-norm
        norm = self.norm
        h = F.group_norm(h, h.shape[1], norm.weight, norm.bias, norm.eps)
        return F.leaky_relu(h, 0.1)

    def filter_transforms(self, x: torch.Tensor) -> torch.Tensor:
        """The linear part by SHT -> zonal filter -> inverse SHT (differentiable)."""
        coeffs = torch.view_as_real(self.sht(x))  # [B, C_in, L, M, 2]
        coeffs = torch.einsum("bilmr,oil->bolmr", coeffs, self.weight).contiguous()
        return self.isht(torch.view_as_complex(coeffs))

    def filter_operator(self, x: torch.Tensor) -> torch.Tensor:
        """The same linear part with real and imaginary parts (and the batch) as matrix
        columns: three batched matmuls over the orders m (module docstring)."""
        B, C_in, nlat_in, _ = x.shape
        P_in, W, P_out = self._operators(x.dtype, x.device)
        if torch.is_grad_enabled() and self.weight.requires_grad:
            W = self._filter_matrix(self.weight.to(x.dtype), P_in.shape[0])  # differentiable
        M, L = P_in.shape[:2]
        X = torch.fft.rfft(x, dim=-1, norm="forward")
        if X.shape[-1] < M:
            X = F.pad(X, (0, M - X.shape[-1]))
        X = torch.view_as_real(X[..., :M])  # [B, C_in, nlat_in, M, 2]
        X = X.permute(3, 2, 1, 0, 4).reshape(M, nlat_in, -1)  # columns (i, b, re/im)
        coeffs = torch.bmm(P_in, X).reshape(M * L, C_in, -1)  # [M L, C_in, B 2]
        coeffs = torch.bmm(W, coeffs).reshape(M, L, -1)  # [M, L, C_out B 2]
        Y = torch.bmm(P_out, coeffs).reshape(M, self.grid_out[0], -1, B, 2)  # [M, k, o, b, 2]
        Y = torch.view_as_complex(Y.permute(3, 2, 1, 0, 4).contiguous())  # [B, O, k, M]
        return torch.fft.irfft(Y, n=self.grid_out[1], dim=-1, norm="forward")

    def _operators(self, dtype: torch.dtype, device: torch.device):
        """``P_in`` ``[M, L, nlat_in]``, the filter ``W`` ``[M L, C_out, C_in]`` (repeated per
        m) and ``P_out`` ``[M, nlat_out, L]``, cached until ``weight`` changes."""
        w = self.weight
        key = (w._version, w.data_ptr(), dtype, device, torch.is_inference_mode_enabled())
        if self._operator_cache is None or self._operator_cache[0] != key:
            with torch.no_grad():
                P_in = self.sht.weights.to(dtype=dtype, device=device).contiguous()
                P_out = self.isht.pct.to(dtype=dtype, device=device).contiguous()
                W = self._filter_matrix(w.detach().to(dtype=dtype, device=device), P_in.shape[0])
            self._operator_cache = (key, (P_in, W, P_out))
        return self._operator_cache[1]

    @staticmethod
    def _filter_matrix(w: torch.Tensor, M: int) -> torch.Tensor:
        """Zonal filter ``w [O, I, L]`` -> ``[M L, O, I]``: the same ``[O, I]`` per (m, l)."""
        W = w.permute(2, 0, 1)  # [L, O, I]
        return W.unsqueeze(0).expand(M, -1, -1, -1).reshape(-1, *W.shape[1:]).contiguous()


def latitude_weights(nlat: int) -> torch.Tensor:
    """``[nlat]`` quadrature weights of the equiangular rows (area per row), mean 1."""
    _, weights = precompute_latitudes(nlat, grid="equiangular")
    weights = torch.as_tensor(weights, dtype=torch.float32).clamp_min(0)
    return weights / weights.mean()


class SphericalNetVLAD(nn.Module):
    """Spherical CNN + latitude-weighted NetVLAD: yaw-invariant global descriptor.

    ``layers`` lists ``(channels, lmax, (nlat_out, nlon_out))`` per layer.
    """

    def __init__(
        self,
        in_channels: int,
        grid_in: tuple[int, int],
        layers: list[tuple[int, int, tuple[int, int]]],
        clusters: int = 16,
        out_dim: int | None = None,
    ):
        super().__init__()
        convs, c, grid = [], in_channels, tuple(grid_in)
        for c_out, lmax, grid_out in layers:
            convs.append(SphericalConv(c, c_out, grid, grid_out, lmax))
            c, grid = c_out, tuple(grid_out)
        self.convs = nn.Sequential(*convs)
        self.register_buffer("row_weights", latitude_weights(grid[0]), persistent=False)
        self.netvlad = NetVLAD(c, clusters, out_dim)
        self.out_dim = self.netvlad.out_dim

    def features(self, y: torch.Tensor) -> torch.Tensor:
        """``[B x C_in x H x W]`` -> yaw-equivariant ``[B x C x nlat x nlon]`` (last grid)."""
        return self.convs(y)

    def forward(self, y: torch.Tensor) -> torch.Tensor:
        """``[B x C_in x H x W]`` -> ``[B x D]`` L2-normalized, yaw-invariant descriptor."""
        f = self.features(y)
        return self.netvlad(f, self.row_weights.to(f.dtype))
