"""Robust alignment of VO positions to map-frame position priors: RANSAC over Umeyama.

``umeyama(p_vo, p_world, with_scale)`` solves ``p_world ~= s R p_vo + t`` in closed form;
``ransac_umeyama`` draws minimal 3-point samples, scores inliers by distance in the map
frame (threshold per prior: ``threshold_m + 2 sigma_m``), refits on the largest consensus and
refuses degenerate geometry (collinear VO positions leave a rotation about the line free).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

logger = logging.getLogger(__name__)


@dataclass
class Sim3Alignment:
    """``p_world = scale * R_world_vo @ p_vo + t_world_vo`` and the priors that agree with it."""

    R_world_vo: np.ndarray
    t_world_vo: np.ndarray
    scale: float
    inlier_mask: np.ndarray

    @property
    def n_inliers(self) -> int:
        return int(self.inlier_mask.sum())

    def apply(self, p_vo: np.ndarray) -> np.ndarray:
        """VO points ``[N, 3]`` -> map points ``[N, 3]``."""
        return self.scale * p_vo @ self.R_world_vo.T + self.t_world_vo


def umeyama(
    p_vo: np.ndarray,
    p_world: np.ndarray,
    with_scale: bool = True,
    weights: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares ``(R [3, 3], t [3], s)`` with ``p_world ~= s R p_vo + t`` (``[N, 3]`` each)."""
    w = np.ones(len(p_vo)) if weights is None else np.asarray(weights, dtype=np.float64)
    w = w / w.sum()
    mu_vo, mu_world = w @ p_vo, w @ p_world
    a, b = p_vo - mu_vo, p_world - mu_world
    cov = (b * w[:, None]).T @ a
    U, d, Vt = np.linalg.svd(cov)
    D = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        D[2, 2] = -1.0
    R = U @ D @ Vt
    var_vo = float(w @ np.sum(a * a, axis=1))
    s = float(np.trace(np.diag(d) @ D) / var_vo) if with_scale and var_vo > 0 else 1.0
    return R, mu_world - s * R @ mu_vo, s


def spread_ratio(p: np.ndarray) -> float:
    """Second over first singular value of centred points ``[N, 3]``: 0 for a straight line."""
    if len(p) < 3:
        return 0.0
    sv = np.linalg.svd(p - p.mean(axis=0), compute_uv=False)
    return float(sv[1] / sv[0]) if sv[0] > 0 else 0.0


def _umeyama_batch(a_vo: np.ndarray, b_world: np.ndarray, with_scale: bool):
    """Unweighted ``umeyama`` over ``K`` samples at once: ``[K, m, 3]`` each -> R, t, s."""
    mu_a, mu_b = a_vo.mean(axis=1), b_world.mean(axis=1)
    a, b = a_vo - mu_a[:, None], b_world - mu_b[:, None]
    U, d, Vt = np.linalg.svd(np.einsum("kni,knj->kij", b, a))
    sign = np.sign(np.linalg.det(U) * np.linalg.det(Vt))
    D = np.ones((len(a), 3))
    D[:, 2] = sign
    R = np.einsum("kij,kj,kjl->kil", U, D, Vt)
    var_a = np.sum(a * a, axis=(1, 2))
    s = np.sum(d * D, axis=1) / np.maximum(var_a, 1e-300) if with_scale else np.ones(len(a))
    t = mu_b - s[:, None] * np.einsum("kij,kj->ki", R, mu_a)
    return R, t, s


def ransac_umeyama(
    p_vo: np.ndarray,
    p_world: np.ndarray,
    sigma_m: np.ndarray,
    *,
    threshold_m: float,
    iterations: int,
    min_inliers: int,
    min_spread_ratio: float,
    with_scale: bool = True,
    seed: int = 0,
) -> Sim3Alignment | None:
    """RANSAC Sim(3) (or SE(3)) fit of VO positions ``[N, 3]`` to priors ``[N, 3]``.

    Returns None when no consensus of ``min_inliers`` priors with non-collinear VO positions
    (``spread_ratio >= min_spread_ratio``) exists.
    """
    n = len(p_vo)
    if n < max(3, min_inliers) or spread_ratio(p_vo) < min_spread_ratio:
        return None
    rng = np.random.default_rng(seed)
    limit_m = threshold_m + 2.0 * np.asarray(sigma_m, dtype=np.float64)
    idx = np.stack([rng.choice(n, 3, replace=False) for _ in range(iterations)])
    R, t, s = _umeyama_batch(p_vo[idx], p_world[idx], with_scale)
    p_pred = s[:, None, None] * np.einsum("kij,nj->kni", R, p_vo) + t[:, None]
    counts = (np.linalg.norm(p_pred - p_world, axis=2) < limit_m).sum(axis=1)
    counts[~(s > 0)] = 0
    best = int(np.argmax(counts))
    if counts[best] < min_inliers:
        return None
    R, t, s = R[best], t[best], float(s[best])
    mask = np.linalg.norm(s * p_vo @ R.T + t - p_world, axis=1) < limit_m
    for _ in range(3):  # refit on the consensus, re-score
        weights = 1.0 / np.asarray(sigma_m, dtype=np.float64)[mask] ** 2
        R, t, s = umeyama(p_vo[mask], p_world[mask], with_scale, weights)
        mask = np.linalg.norm(s * p_vo @ R.T + t - p_world, axis=1) < limit_m
        if mask.sum() < min_inliers:
            return None
    if spread_ratio(p_vo[mask]) < min_spread_ratio:
        logger.debug("alignment deferred: inlier VO positions are nearly collinear")
        return None
    return Sim3Alignment(R, t, s, mask)
