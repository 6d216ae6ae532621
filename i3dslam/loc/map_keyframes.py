"""Map keyframes: where range projections of the offline map are rendered for the database.

Keyframes sit on the mapping traversal (the only places the map is known to be observed
from), about every ``spacing_m`` metres, each looking along the LiDAR's forward axis, raised
or lowered to the height the query camera is carried at (``camera_height_offset_m``): a
projection from 20 cm higher sees the ground and kerbs at other rows than the camera does.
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


def map_keyframe_poses(
    lidar_poses: Trajectory, spacing_m: float = 1.0, height_offset_m: float = 0.0
) -> np.ndarray:
    """``T_world_key`` ``[K, 4, 4]`` (camera convention) every ``spacing_m`` along the mapping
    traversal ``lidar_poses`` (``T_world_lidar``), ``height_offset_m`` above it (world z);
    always includes the first pose."""
    keep = spaced_frame_indices(lidar_poses.positions_xyz, spacing_m)
    T_world_key = lidar_poses.T_world_cam[keep] @ T_LIDAR_CAM
    T_world_key[:, 2, 3] += height_offset_m
    return T_world_key


def camera_height_offset_m(
    lidar_poses: Trajectory, camera_trajectories: list[Trajectory], max_horizontal_m: float = 2.0
) -> float:
    """Median height (world z, m) of the camera poses ``camera_trajectories`` (``T_world_cam``,
    e.g. the train traversals' ground truth) above the mapping traversal pose nearest each
    of them horizontally, within ``max_horizontal_m``; 0 when none is that near."""
    from scipy.spatial import cKDTree

    tree = cKDTree(lidar_poses.positions_xyz[:, :2])
    dz = []
    for traj in camera_trajectories:
        p = traj.positions_xyz
        dist, nearest = tree.query(p[:, :2], distance_upper_bound=max_horizontal_m)
        near = np.isfinite(dist)
        dz.append(p[near, 2] - lidar_poses.positions_xyz[nearest[near], 2])
    dz = np.concatenate(dz) if dz else np.zeros(0)
    return float(np.median(dz)) if len(dz) else 0.0
