"""Timestamp association, once for the whole project: evo's nearest-time matching.

Everything that pairs poses or priors by time (evaluation against ground truth, priors
against odometry, benchmark subsampling) calls ``nearest_in_time``, a thin wrapper around
``evo.core.sync.matching_time_indices`` (the matching ``evo_ape`` / ``evo_rpe`` and
``associate_trajectories`` use), so that a pose is paired the same way everywhere: the
nearest reference time within ``max_diff_sec``, the earlier one on a tie.
"""

from __future__ import annotations

import numpy as np

MAX_DIFF_SEC = 0.01  # association tolerance: evo's default for TUM files


def nearest_in_time(
    t_ref_sec: np.ndarray, t_sec: np.ndarray, max_diff_sec: float = MAX_DIFF_SEC
) -> np.ndarray:
    """Index ``[N]`` into ``t_ref_sec`` ``[M]`` of the nearest reference time for each of
    ``t_sec`` ``[N]``; -1 where none is within ``max_diff_sec``.

    ``t_ref_sec`` should be increasing (evo then uses binary search; otherwise it logs a
    warning and searches linearly). Several of ``t_sec`` may map to the same reference.
    """
    from evo.core.sync import matching_time_indices

    t_ref_sec = np.asarray(t_ref_sec, dtype=np.float64).reshape(-1)
    t_sec = np.asarray(t_sec, dtype=np.float64).reshape(-1)
    idx = np.full(len(t_sec), -1, dtype=np.int64)
    if not len(t_ref_sec) or not len(t_sec):
        return idx
    matched, ref = matching_time_indices(t_sec, t_ref_sec, max_diff=max_diff_sec)
    idx[np.asarray(matched, dtype=np.int64)] = np.asarray(ref, dtype=np.int64)
    return idx
