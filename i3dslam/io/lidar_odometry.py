"""LiDAR scans -> trajectory and map with kiss-icp (its pipeline, not our own ICP).

::

    scans (a scans/ folder or a bag's PointCloud2 topic)
      --ground split off (open3d RANSAC plane, ``ground_planes``)
      --kiss-icp step on the rest (re-locked from turned guesses at sharp turns,
        ``kiss_register``)--> kiss-icp steps
      --gtsam graph: steps + ground planes--> held trajectory
      --revisits registered against the earlier place (``loop_closure``)--> loop factors
      --the same graph with the loops--> T_world_lidar per scan (world = first scan's frame)
      --refine_rounds x: each scan against its neighbours' submap (``map_refine``), the
        relative poses into the same graph--> refined T_world_lidar
      --all points transformed, voxelized in chunks--> map/map.pcd + map/lidar_poses.tum

Scans are taken as instantaneous (no per-point times are stored, so no deskewing). Why the
ground is kept out of kiss-icp: ``ground_planes``; ``ground=None`` registers whole scans.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np
from pydantic import Field

from ..config import StrictModel
from ..dataset import DatasetWriter
from ..geometry import Trajectory, transform_points
from ..progress import NoProgress, Progress
from .ground_planes import GroundConfig, hold_to_ground, split_ground
from .kiss_register import RelockConfig, RelockingStep
from .loop_closure import LoopConfig, find_loops
from .map_refine import RefineConfig, match_to_previous, thin_scans
from .pointcloud import voxelize_chunks

log = logging.getLogger(__name__)


class LidarOdometryConfig(StrictModel):
    """kiss-icp settings plus the stored map's voxel size."""

    min_range_m: float = Field(0.5, ge=0)
    max_range_m: float = Field(100.0, gt=0)
    icp_voxel_m: float | None = Field(None, gt=0, description="kiss-icp voxel; None: max/100")
    map_voxel_m: float = Field(0.1, gt=0, description="voxel size of map/map.pcd")
    ground: GroundConfig | None = GroundConfig()
    relock: RelockConfig | None = RelockConfig()  # None: kiss-icp's register_frame as it is
    loops: LoopConfig | None = LoopConfig()  # None: no loop closure
    refine_rounds: int = Field(1, ge=0, description="scans refined against their neighbours")
    refine: RefineConfig = RefineConfig()


def kiss_icp(config: LidarOdometryConfig):
    """A ``kiss_icp.kiss_icp.KissICP`` built from ``config``."""
    from kiss_icp.config import KISSConfig
    from kiss_icp.kiss_icp import KissICP

    kiss = KISSConfig()
    kiss.data.min_range, kiss.data.max_range = config.min_range_m, config.max_range_m
    kiss.data.deskew = False
    kiss.mapping.voxel_size = config.icp_voxel_m or config.max_range_m / 100.0
    return KissICP(kiss)


def kiss_steps(
    scans: Iterable[tuple[float, np.ndarray]], config: LidarOdometryConfig, advance=None
) -> tuple[Trajectory, list[np.ndarray], list[np.ndarray | None]]:
    """kiss-icp over ``(t_sec, points [N, >=3])`` scans in order -> its ``T_world_lidar`` per
    scan, the scans' xyz ``[N, 3]`` float64 (within range) and their ground planes."""
    odometry = kiss_icp(config)
    relock = None if config.relock is None else RelockingStep(config.relock)
    t_sec, poses, clouds, planes = [], [], [], []
    for t, points in scans:
        xyz = np.ascontiguousarray(points[:, :3], dtype=np.float64)
        rng = np.linalg.norm(xyz, axis=1)
        xyz = xyz[(rng >= config.min_range_m) & (rng <= config.max_range_m)]
        ground, plane = (np.zeros(len(xyz), bool), None)
        if config.ground is not None:
            ground, plane = split_ground(xyz, config.ground)
        structure = np.ascontiguousarray(xyz[~ground])
        if relock is None:
            odometry.register_frame(structure, np.zeros(0))
        else:
            relock.step(odometry, structure)
        planes.append(plane)
        t_sec.append(t)
        poses.append(odometry.last_pose.copy())
        clouds.append(xyz)
        if advance is not None:
            advance(1)
    if relock is not None and relock.relocked:
        log.info("kiss-icp re-locked at scans %s", relock.relocked)
    return Trajectory(np.asarray(t_sec), np.asarray(poses)), clouds, planes


def lidar_odometry(
    scans: Iterable[tuple[float, np.ndarray]], config: LidarOdometryConfig, advance=None
) -> tuple[Trajectory, list[np.ndarray]]:
    """Register ``(t_sec, points [N, >=3])`` scans in order -> ``T_world_lidar`` per scan and
    the scans' xyz ``[N, 3]`` float64 (within range), for accumulation."""
    odometry, clouds, planes = kiss_steps(scans, config, advance)
    return solve_trajectory(odometry, clouds, planes, config), clouds


def solve_trajectory(
    odometry: Trajectory,
    clouds: list[np.ndarray],
    planes: list[np.ndarray | None],
    config: LidarOdometryConfig,
) -> Trajectory:
    """kiss-icp's ``odometry`` held to the ground ``planes``, closed at its loops and refined
    against the map ``config.refine_rounds`` times -> ``T_world_lidar`` per scan."""
    ground_config = config.ground or GroundConfig()  # its step noise, where no planes
    traj = odometry
    if config.ground is not None:
        traj = hold_to_ground(odometry, planes, ground_config)
        log.info("ground plane in %d of %d scans", sum(p is not None for p in planes), len(traj))
    between = []
    if config.loops is not None:  # found on the held trajectory, solved in one graph with it
        loops = find_loops(traj.T_world_cam, clouds, config.loops)
        if loops:
            between.append((loops, config.loops.sigmas))
            traj = hold_to_ground(odometry, planes, ground_config, between, traj.T_world_cam)
            log.info("%d loop closures", len(loops))
    thin = thin_scans(clouds, config.refine.voxel_m) if config.refine_rounds else []
    for _ in range(config.refine_rounds):  # register against the map, solve the graph again
        matches = match_to_previous(traj.T_world_cam, thin, config.refine)
        refined = [*between, (matches, config.refine.sigmas)]
        traj = hold_to_ground(odometry, planes, ground_config, refined, traj.T_world_cam)
    return traj


def _world_chunks(traj: Trajectory, clouds: list[np.ndarray]) -> Iterator[np.ndarray]:
    for T_world_lidar, xyz in zip(traj.T_world_cam, clouds):
        yield transform_points(T_world_lidar, xyz)


def map_from_scans(
    scans: Iterable[tuple[float, np.ndarray]],
    n_scans: int,
    out_dir: Path,
    config: LidarOdometryConfig | None = None,
    progress: Progress | None = None,
) -> Path:
    """kiss-icp over ``scans`` -> ``out_dir/map/map.pcd`` + ``map/lidar_poses.tum`` (the
    map frame is the first scan's LiDAR frame); returns the map path."""
    config = config or LidarOdometryConfig()
    advance = (progress or NoProgress()).task("LiDAR odometry", n_scans)
    traj, clouds = lidar_odometry(scans, config, advance)
    points, n_points = voxelize_chunks(
        _world_chunks(traj, clouds), config.map_voxel_m, Path(out_dir)
    )
    log.info(
        "map from %d scans: %d points -> %d voxels, %.1f m travelled",
        len(traj),
        n_points,
        len(points),
        traj.path_length_m(),
    )
    return DatasetWriter(out_dir).write_map(points, traj)
