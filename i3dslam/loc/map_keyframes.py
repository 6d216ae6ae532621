"""Map keyframes: where range projections of the offline map are rendered for the database.

Keyframes sit on the mapping traversal (the only places the map is known to be observed
from), about every ``spacing_m`` metres, each looking along the LiDAR's forward axis.
"""

from __future__ import annotations

import numpy as np

from ..geometry import T_LIDAR_CAM, Trajectory


def spaced_frame_indices(positions_xyz: np.ndarray, spacing_m: float) -> np.ndarray:
    """Indices ``[K]`` of frames about every ``spacing_m`` of travelled distance (first
    frame always included) along positions ``[N, 3]`` (world, m)."""
    if len(positions_xyz) == 0:
        return np.zeros(0, dtype=np.int64)
    step = np.linalg.norm(np.diff(positions_xyz, axis=0), axis=1)
    travelled = np.concatenate([[0.0], np.cumsum(step)])
    keep, last = [0], 0.0
    for i in range(1, len(travelled)):
        if travelled[i] - last >= spacing_m - 1e-9:
            keep.append(i)
            last = travelled[i]
    return np.asarray(keep, dtype=np.int64)


def map_keyframe_poses(lidar_poses: Trajectory, spacing_m: float = 1.0) -> np.ndarray:
    """``T_world_key`` ``[K, 4, 4]`` (camera convention) every ``spacing_m`` along the mapping
    traversal ``lidar_poses`` (``T_world_lidar``); always includes the first pose."""
    keep = spaced_frame_indices(lidar_poses.positions_xyz, spacing_m)
    return lidar_poses.T_world_cam[keep] @ T_LIDAR_CAM
