"""Shared fakes for tests: random poses, toy trajectories, tiny datasets."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from i3dslam.geometry import Trajectory, make_pose


def random_poses(n: int, seed: int = 0, scale_m: float = 10.0) -> np.ndarray:
    """``[n, 4, 4]`` random rigid poses."""
    rng = np.random.default_rng(seed)
    R = Rotation.random(n, random_state=seed).as_matrix()
    t = rng.uniform(-scale_m, scale_m, size=(n, 3))
    return np.stack([make_pose(R[i], t[i]) for i in range(n)])


def toy_trajectory(n: int = 20, seed: int = 0, rate_hz: float = 10.0) -> Trajectory:
    return Trajectory(np.arange(n) / rate_hz, random_poses(n, seed))
