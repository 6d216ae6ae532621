"""Fakes for the evaluation tests: a ground-truth walk and monocular VO segments of it."""

from __future__ import annotations

import numpy as np

from i3dslam.geometry import R_world_cam_from_yaw_pitch_roll, Trajectory, make_pose


def walk(n: int = 120, seed: int = 0) -> Trajectory:
    """A curvy walk, 1 m per pose, 0.5 s apart."""
    rng = np.random.default_rng(seed)
    yaw = np.cumsum(np.convolve(rng.normal(0.0, 0.1, n), np.ones(9) / 9, mode="same"))
    xy = np.cumsum(np.stack([np.cos(yaw), np.sin(yaw)], axis=1), axis=0)
    T = [
        make_pose(R_world_cam_from_yaw_pitch_roll(y, 0.0, 0.0), [p[0], p[1], 1.6])
        for y, p in zip(yaw, xy)
    ]
    return Trajectory(0.5 * np.arange(n), np.stack(T))


def as_vo_segment(gt: Trajectory, first: int, last: int, scale: float) -> Trajectory:
    """Poses ``first..last-1`` of ``gt`` in their own frame and scale (a monocular segment)."""
    T = np.linalg.inv(gt.T_world_cam[first]) @ gt.T_world_cam[first:last]
    T[:, :3, 3] *= scale
    return Trajectory(gt.t_sec[first:last], T)
