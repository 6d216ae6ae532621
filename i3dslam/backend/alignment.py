"""Robust alignment of VO positions to map-frame position priors: RANSAC over Umeyama.

``umeyama(p_vo, p_world, with_scale)`` solves ``p_world ~= s R p_vo + t`` in closed form;
``ransac_umeyama`` draws minimal samples, scores inliers by distance in the map frame
(threshold per prior: ``threshold_m + sigma_m``), refits on the largest consensus and
refuses degenerate geometry: an alignment is accepted only once its predicted relative
scale (and heading) uncertainty, ``sigma / (spread * sqrt(places))`` with the inliers' median
prior sigma and their RMS horizontal spread, is at most ``max_rel_std`` -- a short stretch
of metre-accurate priors would otherwise fix the scale badly and the whole segment with it.
Support is counted in *distinct places*: a retrieval that keeps returning the same map
keyframe while the camera moves (a "hub" descriptor) is one vote, not many.

Two variants:

* **Gravity-aware (4-DoF + scale)**, when the VO frame's up direction ``up_vo`` is known
  (a camera carried roughly level: its mean "up" axis): the VO frame is first levelled
  (``up_vo`` -> map ``+z``), then only a yaw, a translation and a scale are fitted. Two
  points suffice and a straight path is enough.
* **Full Sim(3)**, without ``up_vo``: 3-point samples, and collinear VO positions are refused
  (they leave the rotation about the line free: the fit may flip the path upside down).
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


def aligned_pose(alignment: Sim3Alignment, T_vo_cam: np.ndarray) -> np.ndarray:
    """``T_world_cam`` ``[4, 4]`` (metric) of a VO pose ``[4, 4]`` placed by ``alignment``."""
    T_world_cam = np.eye(4)
    T_world_cam[:3, :3] = alignment.R_world_vo @ T_vo_cam[:3, :3]
    T_world_cam[:3, 3] = alignment.apply(T_vo_cam[:3, 3][None])[0]
    return T_world_cam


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


def umeyama_yaw(
    p_vo: np.ndarray,
    p_world: np.ndarray,
    with_scale: bool = True,
    weights: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, float]:
    """``umeyama`` restricted to rotations about ``z`` (both frames already z-up)."""
    R, t, s = _umeyama_yaw_batch(p_vo[None], p_world[None], with_scale, weights)
    return R[0], t[0], float(s[0])


def leveling_rotation(up_vo: np.ndarray) -> np.ndarray:
    """The smallest rotation ``[3, 3]`` taking the unit vector ``up_vo`` to ``+z``."""
    u = np.asarray(up_vo, dtype=np.float64) / np.linalg.norm(up_vo)
    z = np.array([0.0, 0.0, 1.0])
    axis, c = np.cross(u, z), float(u @ z)
    if np.linalg.norm(axis) < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + K + K @ K / (1.0 + c)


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


def _umeyama_yaw_batch(a_vo, b_world, with_scale: bool, weights=None):
    """Yaw-only Umeyama over ``K`` samples ``[K, m, 3]`` (optional weights ``[m]``)."""
    w = np.ones(a_vo.shape[1]) if weights is None else np.asarray(weights, dtype=np.float64)
    w = w / w.sum()
    mu_a, mu_b = np.einsum("n,kni->ki", w, a_vo), np.einsum("n,kni->ki", w, b_world)
    a, b = a_vo - mu_a[:, None], b_world - mu_b[:, None]
    # maximize sum w b . R_z(theta) a over theta: closed form from the xy cross terms
    sxx = np.einsum("n,kn,kn->k", w, a[..., 0], b[..., 0]) + np.einsum(
        "n,kn,kn->k", w, a[..., 1], b[..., 1]
    )
    sxy = np.einsum("n,kn,kn->k", w, a[..., 0], b[..., 1]) - np.einsum(
        "n,kn,kn->k", w, a[..., 1], b[..., 0]
    )
    theta = np.arctan2(sxy, sxx)
    c, sn = np.cos(theta), np.sin(theta)
    R = np.zeros((len(a), 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -sn, sn, c, 1.0
    var_a = np.einsum("n,kni,kni->k", w, a, a)
    if with_scale:
        s = np.einsum("n,kni,kni->k", w, b, np.einsum("kij,knj->kni", R, a))
        s = s / np.maximum(var_a, 1e-300)
    else:
        s = np.ones(len(a))
    t = mu_b - s[:, None] * np.einsum("kij,kj->ki", R, mu_a)
    return R, t, s


def _place_onehot(p_world: np.ndarray, distinct_m: float) -> np.ndarray:
    """``[N, P]`` int one-hot of each prior's place: priors within ``distinct_m`` of an
    earlier prior share its place (greedy, in order)."""
    near = np.linalg.norm(p_world[:, None] - p_world[None], axis=2) <= distinct_m
    first = np.argmax(near, axis=1)  # earliest prior within reach
    _, place = np.unique(first, return_inverse=True)
    return np.eye(place.max() + 1, dtype=np.int32)[place]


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
    up_vo: np.ndarray | None = None,
    max_rel_std: float = 0.1,
    distinct_place_m: float = 1.0,
    seed: int = 0,
) -> Sim3Alignment | None:
    """RANSAC Sim(3) (or SE(3)) fit of VO positions ``[N, 3]`` to priors ``[N, 3]``.

    With ``up_vo`` ``[3]`` (the VO frame's up direction) the fit is gravity-aware: yaw,
    translation and scale only. Without, a full rotation is fitted and the inlier VO
    positions must not be collinear (``spread_ratio >= min_spread_ratio``). Returns None when
    no consensus of ``min_inliers`` distinct places (priors ``distinct_place_m`` apart)
    exists or when it does not yet pin the scale to ``max_rel_std`` (see module docstring).
    """
    n = len(p_vo)
    if up_vo is not None:
        R_level = leveling_rotation(up_vo)
        p_vo = p_vo @ R_level.T
        fit, fit_batch, sample = umeyama_yaw, _umeyama_yaw_batch, 2
    else:
        fit, fit_batch, sample = umeyama, _umeyama_batch, 3
    if n < max(sample, min_inliers):
        return None
    if up_vo is None and spread_ratio(p_vo) < min_spread_ratio:
        return None
    rng = np.random.default_rng(seed)
    limit_m = threshold_m + np.asarray(sigma_m, dtype=np.float64)
    places = _place_onehot(p_world, distinct_place_m)

    def support(inliers: np.ndarray) -> np.ndarray:  # [..., N] bool -> distinct places
        return ((inliers.astype(np.int32) @ places) > 0).sum(axis=-1)

    idx = np.stack([rng.choice(n, sample, replace=False) for _ in range(iterations)])
    R, t, s = fit_batch(p_vo[idx], p_world[idx], with_scale)
    p_pred = s[:, None, None] * np.einsum("kij,nj->kni", R, p_vo) + t[:, None]
    counts = support(np.linalg.norm(p_pred - p_world, axis=2) < limit_m)
    counts[~(s > 0)] = 0
    best = int(np.argmax(counts))
    if counts[best] < min_inliers:
        return None
    R, t, s = R[best], t[best], float(s[best])
    mask = np.linalg.norm(s * p_vo @ R.T + t - p_world, axis=1) < limit_m
    for _ in range(3):  # refit on the consensus, re-score
        weights = 1.0 / np.asarray(sigma_m, dtype=np.float64)[mask] ** 2
        R, t, s = fit(p_vo[mask], p_world[mask], with_scale, weights)
        mask = np.linalg.norm(s * p_vo @ R.T + t - p_world, axis=1) < limit_m
        if support(mask) < min_inliers:
            return None
    if up_vo is None and spread_ratio(p_vo[mask]) < min_spread_ratio:
        logger.debug("alignment deferred: inlier VO positions are nearly collinear")
        return None
    xy = p_world[mask][:, :2]
    spread_m = float(np.sqrt(np.mean(np.sum((xy - xy.mean(axis=0)) ** 2, axis=1))))
    sigma = float(np.median(np.asarray(sigma_m, dtype=np.float64)[mask]))
    rel_std = sigma / max(spread_m * np.sqrt(support(mask)), 1e-9)
    if rel_std > max_rel_std:
        logger.debug("alignment deferred: scale uncertain to %.0f %%", 100 * rel_std)
        return None
    if up_vo is not None:
        R = R @ R_level
    return Sim3Alignment(R, t, s, mask)
