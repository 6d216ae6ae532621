"""Records kept by the back end (``SegmentAligner``): keyframes, segments, counters, outputs."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import I3dslamError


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
    """A VO segment as the back end holds it: one alignment to the map, chained by odometry
    (``vo_segment_id`` is the VO segment; the record's key is the back end's). ``history``:
    every prior that reached the graph's decision once the segment was aligned, accepted or
    not -- the evidence a re-alignment weighs."""

    vo_segment_id: int
    kf_ids: list[int] = field(default_factory=list, init=False)
    aligned: bool = field(default=False, init=False)
    buffered: list[tuple[int, np.ndarray, float]] = field(default_factory=list, init=False)
    alignment_scale: float | None = field(default=None, init=False)
    dirty: bool = field(default=False, init=False)  # priors buffered since the last attempt
    history: list[tuple[int, np.ndarray, float]] = field(default_factory=list, init=False)
    n_agreeing: int = field(default=0, init=False)  # of the history: taken into the graph
    last_accepted_kf: int | None = field(default=None, init=False)  # its latest graph prior
    # the priors refused since the segment's last accepted one (at most the drift window)
    refused_run: list[tuple[int, np.ndarray, float]] = field(default_factory=list, init=False)


@dataclass
class BackendStats:
    n_priors_accepted: int = 0
    n_priors_gated_out: int = 0
    n_priors_ransac_out: int = 0
    n_priors_unused: int = 0
    n_recoveries: int = 0
    n_relocalizations: int = 0
    n_priors_held: int = 0  # passed the gate, but demand a shift refused before
    n_yaw_priors_accepted: int = 0
    n_yaw_priors_gated_out: int = 0
