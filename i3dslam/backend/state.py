"""Records kept by the back end (``SegmentAligner``): keyframes, segments, counters, outputs."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import I3dslamError
from .alignment import Sim3Alignment


class BackendError(I3dslamError):
    """The factor graph cannot be solved (degenerate even after recovery)."""


@dataclass
class PositionPrediction:
    """Predicted camera centre ``position_world_m`` ``[3]`` and its ``cov_world_m2`` ``[3, 3]``."""

    position_world_m: np.ndarray
    cov_world_m2: np.ndarray


@dataclass
class KeyframeRecord:
    """A keyframe as the back end took it: pose ``T_vo_cam`` ``[4, 4]`` in its VO segment's
    frame, motion ``T_prev_cur`` / covariance ``cov_prev_cur`` ``[6, 6]`` from the previous
    keyframe (None for a segment's first), its back-end ``segment_id``, and whether it is in
    the graph yet."""

    kf_id: int
    t_sec: float
    segment_id: int
    T_vo_cam: np.ndarray
    T_prev_cur: np.ndarray | None
    cov_prev_cur: np.ndarray | None
    in_graph: bool = False


@dataclass
class SegmentRecord:
    """A run of keyframes sharing one map alignment: a VO segment, or the part of it after a
    relocalization (``vo_segment_id`` is the VO segment; the record's key is the back end's)."""

    vo_segment_id: int
    kf_ids: list[int] = field(default_factory=list, init=False)
    aligned: bool = field(default=False, init=False)
    buffered: list[tuple[int, np.ndarray, float]] = field(default_factory=list, init=False)
    alignment_scale: float | None = field(default=None, init=False)
    dirty: bool = field(default=False, init=False)  # priors buffered since the last attempt
    # relocalized: the alignment its first keyframe starts at
    pending_alignment: Sim3Alignment | None = field(default=None, init=False)
    # gated-out priors (relocalization's challengers), keyframes with accepted priors
    challengers: list[tuple[int, np.ndarray, float]] = field(default_factory=list, init=False)
    accepted_kf_ids: list[int] = field(default_factory=list, init=False)


@dataclass
class BackendStats:
    n_priors_accepted: int = 0
    n_priors_gated_out: int = 0
    n_priors_ransac_out: int = 0
    n_priors_unused: int = 0
    n_recoveries: int = 0
    n_relocalizations: int = 0
    n_yaw_priors_accepted: int = 0
    n_yaw_priors_gated_out: int = 0
