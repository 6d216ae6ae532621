"""Shared fakes for tests: random poses, toy trajectories, tiny datasets."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from i3dslam.geometry import R_world_cam_from_yaw_pitch_roll, Trajectory, make_pose


def random_poses(n: int, seed: int = 0, scale_m: float = 10.0) -> np.ndarray:
    """``[n, 4, 4]`` random rigid poses."""
    rng = np.random.default_rng(seed)
    R = Rotation.random(n, random_state=seed).as_matrix()
    t = rng.uniform(-scale_m, scale_m, size=(n, 3))
    return np.stack([make_pose(R[i], t[i]) for i in range(n)])


def toy_trajectory(n: int = 20, seed: int = 0, rate_hz: float = 10.0) -> Trajectory:
    return Trajectory(np.arange(n) / rate_hz, random_poses(n, seed))


def curvy_walk(n: int, seed: int = 0, dt_sec: float = 1.0) -> Trajectory:
    """A curvy walk on level ground at 1.6 m, 1 m per pose, ``dt_sec`` apart."""
    rng = np.random.default_rng(seed)
    yaw = np.cumsum(np.convolve(rng.normal(0.0, 0.1, n), np.ones(9) / 9, mode="same"))
    xy = np.cumsum(np.stack([np.cos(yaw), np.sin(yaw)], axis=1), axis=0)
    T = [
        make_pose(R_world_cam_from_yaw_pitch_roll(y, 0.0, 0.0), [p[0], p[1], 1.6])
        for y, p in zip(yaw, xy)
    ]
    return Trajectory(dt_sec * np.arange(n, dtype=float), np.stack(T))


def as_vo_segment(gt: Trajectory, first: int, last: int, scale: float) -> Trajectory:
    """Poses ``first..last-1`` of ``gt`` in their own frame and scale (a monocular segment)."""
    T = np.linalg.inv(gt.T_world_cam[first]) @ gt.T_world_cam[first:last]
    T[:, :3, 3] *= scale
    return Trajectory(gt.t_sec[first:last], T)
