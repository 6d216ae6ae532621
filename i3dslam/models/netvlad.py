"""NetVLAD aggregation (Arandjelovic et al. 2016) with optional per-position weights.

Soft-assign each L2-normalized local feature to K clusters, sum the residuals to the cluster
centres, intra-normalize each cluster's sum, flatten and L2-normalize. The sum runs over all
positions, so the descriptor does not depend on their order: a yaw rotation, which permutes
the columns of an equirect feature map, leaves it unchanged. Per-position weights (the
quadrature weights of the latitude rows) stop the over-sampled polar rows from dominating.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def unit(x: torch.Tensor, dim: int, eps: float = 1e-12) -> torch.Tensor:
    """``F.normalize(x, dim=dim)`` (``x / max(|x|, eps)``) from a sum of squares: forward and
    backward ~1.7x faster than through ``linalg_vector_norm`` over a strided dim."""
    # clamped before the square root: no 0 * inf gradient at a zero vector
    return x / torch.sqrt((x * x).sum(dim=dim, keepdim=True).clamp_min(eps * eps))


class NetVLAD(nn.Module):
    """NetVLAD layer: ``[B x C x H x W]`` feature map -> ``[B x D]`` unit descriptor.

    ``D = clusters * dim``, or ``out_dim`` when a linear projection (then L2) is asked for.
    """

    def __init__(self, dim: int, clusters: int = 16, out_dim: int | None = None):
        super().__init__()
        self.dim, self.clusters = dim, clusters
        self.assign = nn.Linear(dim, clusters)
        self.centroids = nn.Parameter(torch.empty(clusters, dim))
        self.init_clusters(F.normalize(torch.randn(clusters, dim), dim=-1), centroid_norm=0.1)
        self.project = nn.Linear(clusters * dim, out_dim) if out_dim is not None else None
        self.out_dim = out_dim if out_dim is not None else clusters * dim
        self._weights_cache: tuple | None = None  # key, [H W] position weights

    @torch.no_grad()
    def init_clusters(
        self, directions: torch.Tensor, alpha: float = 10.0, centroid_norm: float = 1.0
    ) -> None:
        """Set centroids and soft assignment from cluster centres (NetVLAD's alpha init).

        Args:
            directions: ``[K x C]`` cluster centres of L2-normalized local features (e.g.
                k-means on features of a few training images); normalized here.
            alpha: sharpness of the soft assignment (logits ``2 alpha <c_k, x>``).
            centroid_norm: length of the centroids. The random init uses 0.1: far-off random
                centroids would dominate every residual and make all descriptors alike.
        """
        if directions.shape != self.centroids.shape:
            raise ValueError(
                f"expected directions {list(self.centroids.shape)}, got {list(directions.shape)}"
            )
        directions = F.normalize(directions.to(self.centroids), dim=-1)
        self.centroids.copy_(centroid_norm * directions)
        self.assign.weight.copy_(2 * alpha * directions)
        self.assign.bias.zero_()

    def aggregate(
        self, features: torch.Tensor, weights: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Aggregate a set of local features.

        Args:
            features: ``[B x N x C]`` local features (any order).
            weights: ``[N]`` non-negative weight of each position, or None (all equal).
        Returns:
            ``[B x D]`` L2-normalized descriptor.
        """
        if features.ndim != 3 or features.shape[-1] != self.dim:
            raise ValueError(f"expected features [B x N x {self.dim}], got {list(features.shape)}")
        if weights is not None:
            if weights.shape != features.shape[1:2]:
                raise ValueError(
                    f"expected weights [{features.shape[1]}], got {list(weights.shape)}"
                )
            weights = weights / weights.mean()
        return self._aggregate(features.transpose(1, 2), weights)

    def _aggregate(self, features: torch.Tensor, weights: torch.Tensor | None) -> torch.Tensor:
        """``aggregate`` of channels-first ``features [B x C x N]`` after the checks, with
        ``weights`` ``[N]`` already of mean 1 (a feature map's layout: no transposed copy)."""
        features = unit(features, dim=1)
        logits = torch.matmul(self.assign.weight, features) + self.assign.bias[:, None]
        assign = torch.softmax(logits, dim=1)  # [B, K, N]
        if weights is not None:
            assign = assign * weights
        vlad = torch.bmm(assign, features.transpose(1, 2))  # [B, K, C]
        vlad = vlad - assign.sum(dim=2)[..., None] * self.centroids[None]
        vlad = unit(vlad, dim=-1).flatten(1)  # intra-normalization
        vlad = unit(vlad, dim=-1)
        if self.project is not None:
            vlad = unit(self.project(vlad), dim=-1)
        return vlad

    def forward(self, x: torch.Tensor, row_weights: torch.Tensor | None = None) -> torch.Tensor:
        """Aggregate a feature map.

        Args:
            x: ``[B x C x H x W]`` features.
            row_weights: ``[H]`` weight of each row (e.g. latitude quadrature), or None.
        Returns:
            ``[B x D]`` L2-normalized descriptor.
        """
        B, C, H, W = x.shape
        if C != self.dim:
            raise ValueError(f"expected features [B x {self.dim} x H x W], got {list(x.shape)}")
        if row_weights is not None and row_weights.shape != (H,):
            raise ValueError(f"expected row weights [{H}], got {list(row_weights.shape)}")
        return self._aggregate(x.flatten(2), self._position_weights(row_weights, W))

    def _position_weights(self, row_weights: torch.Tensor | None, W: int) -> torch.Tensor | None:
        """``[H W]`` per-position weights of mean 1, cached while ``row_weights`` is unchanged."""
        if row_weights is None:
            return None
        # inference tensors cannot enter autograd: a cache made under inference_mode is not
        # reused in training
        inference = torch.is_inference_mode_enabled()
        key = (row_weights.data_ptr(), row_weights._version, row_weights.dtype, W, inference)
        if self._weights_cache is None or self._weights_cache[0] != key:
            weights = row_weights.repeat_interleave(W)
            self._weights_cache = (key, weights / weights.mean())
        return self._weights_cache[1]
