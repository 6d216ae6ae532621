"""Camera ground truth from LiDAR: the traversal's own scans registered to the prior map.

::

    scans --kiss-icp--> T_odom_lidar (smooth, drifting)
          --open3d point-to-plane ICP against map.pcd, seeded by the last refined pose
            times the odometry step--> T_world_lidar (in the map, no drift)
          --@ T_lidar_cam, interpolated at the frame times--> poses_gt.tum (T_world_cam)

This is how the paper obtains its ground truth. The first scan's pose in the map
(``T_world_lidar0``) must be known roughly (within the ICP's reach, ~1 m).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable

import numpy as np
from pydantic import Field

from ..config import StrictModel
from ..dataset import Sequence
from ..errors import DataError
from ..geometry import Trajectory, invert_pose, write_tum
from ..progress import NoProgress, Progress
from .lidar_odometry import LidarOdometryConfig, lidar_odometry
from .rosbag import interpolate_poses

log = logging.getLogger(__name__)


class MapRegistrationConfig(StrictModel):
    """ICP of each scan against the map (open3d)."""

    odometry: LidarOdometryConfig = LidarOdometryConfig(refine_rounds=0)  # the map refines
    max_correspondence_m: float = Field(0.5, gt=0)
    normal_radius_m: float = Field(0.5, gt=0)
    scan_voxel_m: float = Field(0.2, gt=0, description="scans are thinned to this before ICP")
    crop_radius_m: float = Field(60.0, gt=0, description="map points this near the scan only")


class MapRegistrar:
    """Registers scans (LiDAR frame) to a fixed map: ``refine(points, T_guess) -> T``."""

    def __init__(
        self,
        map_points: np.ndarray,
        normal_radius_m: float,
        max_correspondence_m: float,
        scan_voxel_m: float,
        crop_radius_m: float,
    ) -> None:
        import open3d as o3d

        self.o3d = o3d
        self.map_xyz = np.asarray(map_points, dtype=np.float64)
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(self.map_xyz))
        cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(normal_radius_m, 30))
        self.map_cloud = cloud
        self.max_corr, self.scan_voxel = max_correspondence_m, scan_voxel_m
        self.crop = crop_radius_m

    def refine(self, points_lidar: np.ndarray, T_world_guess: np.ndarray) -> np.ndarray:
        """``T_world_lidar`` ``[4, 4]`` of one scan ``[N, 3]``, starting from ``T_world_guess``."""
        o3d = self.o3d
        near = np.flatnonzero(
            np.linalg.norm(self.map_xyz - T_world_guess[:3, 3], axis=1) < self.crop
        )
        target = self.map_cloud.select_by_index(near)
        source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points_lidar))
        source = source.voxel_down_sample(self.scan_voxel)
        result = o3d.pipelines.registration.registration_icp(
            source,
            target,
            self.max_corr,
            T_world_guess,
            o3d.pipelines.registration.TransformationEstimationPointToPlane(),
            o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=50),
        )
        return np.asarray(result.transformation)


def register_scans(
    scans: Iterable[tuple[float, np.ndarray]],
    map_points: np.ndarray,
    T_world_lidar0: np.ndarray,
    config: MapRegistrationConfig | None = None,
    progress: Progress | None = None,
) -> Trajectory:
    """``T_world_lidar`` per scan: kiss-icp steps, each refined by ICP against the map."""
    config = config or MapRegistrationConfig()
    scans = list(scans)
    advance = (progress or NoProgress()).task("LiDAR odometry", len(scans))
    odom, clouds = lidar_odometry(scans, config.odometry, advance)
    registrar = MapRegistrar(
        map_points,
        config.normal_radius_m,
        config.max_correspondence_m,
        config.scan_voxel_m,
        config.crop_radius_m,
    )
    advance = (progress or NoProgress()).task("register scans to the map", len(scans))
    T_world = np.empty_like(odom.T_world_cam)
    T_guess = np.asarray(T_world_lidar0, dtype=np.float64)
    for k, xyz in enumerate(clouds):
        if k > 0:  # last refined pose, moved by the odometry step
            T_step = invert_pose(odom.T_world_cam[k - 1]) @ odom.T_world_cam[k]
            T_guess = T_world[k - 1] @ T_step
        T_world[k] = registrar.refine(xyz, T_guess)
        advance(1)
    return Trajectory(odom.t_sec, T_world)


def camera_poses(lidar: Trajectory, t_frames: np.ndarray, T_cam_lidar: np.ndarray) -> Trajectory:
    """``T_world_lidar`` of ``lidar`` interpolated at ``t_frames`` ``[F]`` (within its time
    span) -> ``T_world_cam = T_world_lidar @ T_lidar_cam`` ``[F, 4, 4]``."""
    T_world_lidar = interpolate_poses(lidar.t_sec, lidar.T_world_cam, t_frames)
    return Trajectory(t_frames, T_world_lidar @ invert_pose(T_cam_lidar))


def gt_from_lidar(
    sequence: Sequence,
    scans: Iterable[tuple[float, np.ndarray]],
    map_points: np.ndarray,
    T_cam_lidar: np.ndarray,
    T_world_lidar0: np.ndarray,
    config: MapRegistrationConfig | None = None,
    progress: Progress | None = None,
) -> Trajectory:
    """Register the traversal's scans to the map and write the camera's ``poses_gt.tum``
    (``T_world_cam = T_world_lidar @ T_lidar_cam`` at the frame times) -> the trajectory."""
    lidar = register_scans(scans, map_points, T_world_lidar0, config, progress)
    t_frames = sequence.t_sec
    if t_frames[0] < lidar.t_sec[0] - 1e-6 or t_frames[-1] > lidar.t_sec[-1] + 1e-6:
        raise DataError(
            f"{sequence.root}: scans cover {lidar.t_sec[0]:.3f}..{lidar.t_sec[-1]:.3f}"
            f" s, frames {t_frames[0]:.3f}..{t_frames[-1]:.3f} s"
        )
    traj = camera_poses(lidar, t_frames, T_cam_lidar)
    write_tum(sequence.root / "poses_gt.tum", traj)
    write_tum(sequence.root / "lidar_poses_registered.tum", lidar)
    log.info(
        "%s: %d scans registered to the map -> %s",
        sequence.name,
        len(lidar),
        sequence.root / "poses_gt.tum",
    )
    return traj
