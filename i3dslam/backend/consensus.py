"""How far an alignment's consensus reaches along a drifting VO segment (pure numpy).

A Sim(3) alignment of a whole VO segment is rigid, the VO is not: its scale and heading drift,
so over a long segment only a stretch of the priors that back an alignment lie within the
RANSAC threshold of it. Along the segment, the residual ``p_world - alignment(p_vo)`` of the
priors that back it changes slowly (the drift), while a prior that backs another alignment
jumps by the offset between the two. ``grow_consensus`` follows that slow residual from the
RANSAC core outwards -- a piecewise-linear correction of the rigid alignment -- and
``local_offsets`` gives each keyframe the mean residual of the consensus priors nearest to
it, the correction a re-placed keyframe starts from.
"""

from __future__ import annotations

from collections import deque

import numpy as np


def grow_consensus(
    position: np.ndarray,
    residual_m: np.ndarray,
    limit_m: np.ndarray,
    core: np.ndarray,
    window: int,
) -> np.ndarray:
    """Priors that back an alignment, in VO order: ``position`` ``[N]`` where along the VO
    (e.g. keyframe ids), ``residual_m`` ``[N, 3]`` to the alignment, ``limit_m`` ``[N]``
    their tolerance, ``core`` ``[N]`` bool those within it.

    The consensus grows from one place, the longest run of consecutive core priors: walking
    forwards from its end and backwards from its start, a prior joins when its residual lies
    within its tolerance of the residual predicted by a straight line through the ``window``
    members met last (their mean while fewer than 3): the drift is followed without lagging
    behind it. Core priors elsewhere must join the same way -- a rigid alignment that crosses
    two incompatible stretches of priors (its residual passing zero in each) does not make
    them one consensus. Returns ``[N]`` bool."""
    member = np.zeros(len(core), dtype=bool)
    if not core.any():
        return member
    start, stop = _longest_run(core)
    member[start:stop] = True
    for order, seed in (
        (range(stop, len(core)), range(start, stop)),
        (range(start - 1, -1, -1), range(stop - 1, start - 1, -1)),
    ):
        recent: deque[int] = deque(seed, maxlen=window)
        for i in order:
            predicted_m = _line_through(position[recent], residual_m[recent], position[i])
            member[i] = np.linalg.norm(residual_m[i] - predicted_m) < limit_m[i]
            if member[i]:
                recent.append(i)
    return member


def _longest_run(mask: np.ndarray) -> tuple[int, int]:
    """``(start, stop)`` of the longest run of True in ``mask`` ``[N]`` (the first of ties)."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    starts, stops = edges[::2], edges[1::2]
    i = int(np.argmax(stops - starts))
    return int(starts[i]), int(stops[i])


def _line_through(x: np.ndarray, y: np.ndarray, at: float) -> np.ndarray:
    """Least-squares line through ``y`` ``[M, 3]`` over ``x`` ``[M]``, evaluated at ``at``,
    but no further from ``x`` than its own span: a slope is not extrapolated across a long
    gap (a drift of 0.4 m per prior over 125 priors would reach a 50 m jump)."""
    x = np.asarray(x, dtype=np.float64)
    if len(x) < 3 or np.ptp(x) == 0:
        return y.mean(axis=0)
    at = float(np.clip(at, x.min() - np.ptp(x), x.max() + np.ptp(x)))
    xc = x - x.mean()
    slope = xc @ (y - y.mean(axis=0)) / (xc @ xc)
    return y.mean(axis=0) + slope * (at - x.mean())


def local_offsets(
    kf_ids: np.ndarray, member_kf_ids: np.ndarray, member_residual_m: np.ndarray, window: int
) -> np.ndarray:
    """``[K, 3]``: for each keyframe of ``kf_ids`` ``[K]`` (ids in VO order), the mean
    residual of the ``window`` consensus priors nearest in that order (ids ``[M]``, sorted,
    residuals ``[M, 3]``)."""
    m = len(member_kf_ids)
    if m == 0:
        return np.zeros((len(kf_ids), 3))
    half = min(window, m) // 2
    lo = np.clip(np.searchsorted(member_kf_ids, kf_ids) - half, 0, m - min(window, m))
    hi = lo + min(window, m)
    cumsum = np.vstack([np.zeros(3), np.cumsum(member_residual_m, axis=0)])
    return (cumsum[hi] - cumsum[lo]) / (hi - lo)[:, None]
