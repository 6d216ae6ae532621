"""A retrieval's yaw must agree with the segment's recent ones before it aligns the segment.

One range match can prefer a wrong yaw (a place whose structure repeats around the horizon,
a predicted range image that blurs it), and the back end's single-shot alignment would take
it. Over a few keyframes the VO knows how far the camera turned, so the yaws of the
segment's recent retrievals, each carried forward by that turn, predict the new one.
``YawConfirmer.check`` passes a prior's yaw on while the segment is not aligned only when
one of the last ``confirm_keyframes`` yaws of the segment, so carried, lies within
``confirm_deg`` of it; otherwise the prior goes on with its position alone. Once the
segment is aligned the back end's yaw gate takes over and every yaw goes on.

The VO's turn between keyframes ``a`` and ``b`` about the camera's up axis ``u_cam`` (the
body carried level): ``rotvec(R_vo_a^T R_vo_b) . u_cam`` -- a turn ``theta`` about map
``+z`` is a turn ``theta`` about ``u_cam`` in the camera, counter-clockwise seen from above
as ``geometry.yaw_of_R_world_cam`` counts it.
"""

from __future__ import annotations

import dataclasses
from collections import deque

import numpy as np
from scipy.spatial.transform import Rotation

from ..geometry import wrap_angle_rad
from .retriever import Prior


class YawConfirmer:
    """Keeps the last ``confirm_keyframes`` yaws per VO segment and vets new ones."""

    def __init__(self, confirm_deg: float, confirm_keyframes: int, up_axis_cam) -> None:
        self.confirm_rad = np.radians(confirm_deg)
        self.up_axis_cam = np.asarray(up_axis_cam, dtype=np.float64)
        self.up_axis_cam /= np.linalg.norm(self.up_axis_cam)
        self.confirm_keyframes = confirm_keyframes
        self._seen: dict[int, deque] = {}  # segment -> (R_vo_cam [3, 3], yaw_world_rad)

    def check(self, segment_id: int, R_vo_cam: np.ndarray, prior: Prior, aligned: bool) -> Prior:
        """``prior`` of a keyframe of ``segment_id`` at VO rotation ``R_vo_cam`` ``[3, 3]``,
        its yaw dropped unless ``aligned`` or confirmed (module docstring); the yaw is noted
        either way."""
        if prior.yaw_world_rad is None:
            return prior
        seen = self._seen.setdefault(segment_id, deque(maxlen=self.confirm_keyframes))
        confirmed = aligned or any(
            abs(wrap_angle_rad(prior.yaw_world_rad - self.carried(R_a, yaw_a, R_vo_cam)))
            <= self.confirm_rad
            for R_a, yaw_a in seen
        )
        seen.append((np.array(R_vo_cam, dtype=np.float64), prior.yaw_world_rad))
        if confirmed:
            return prior
        return dataclasses.replace(prior, yaw_world_rad=None, sigma_yaw_rad=None)

    def carried(self, R_vo_a: np.ndarray, yaw_a_rad: float, R_vo_b: np.ndarray) -> float:
        """Yaw (rad) at keyframe ``b`` predicted from ``yaw_a_rad`` at ``a`` and the VO's
        turn from ``a`` to ``b`` (rotations ``[3, 3]`` in the VO frame)."""
        turn = Rotation.from_matrix(np.asarray(R_vo_a).T @ np.asarray(R_vo_b)).as_rotvec()
        return float(wrap_angle_rad(yaw_a_rad + float(turn @ self.up_axis_cam)))
