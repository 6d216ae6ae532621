"""Loop closures of a LiDAR trajectory: revisits registered against the earlier place (open3d).

Where the route comes back to a place (positions within ``radius_m`` after at least
``min_gap_m`` of route), the later scan is registered with open3d point-to-plane ICP,
from the trajectory's relative pose, against a submap of the earlier place: scans
``i - submap_scans .. i + submap_scans`` merged at their (locally accurate) poses::

    T_world_lidar [S, 4, 4] --revisit pairs (i, j)--> ICP(scan j -> submap around i)
      --fitness >= min_fitness and correction within max_correction_m--> Loop(i, j, T_i_j)

A single 16-beam scan is no target: its ground is a few rings whose normals are ill-posed
(one ring is a line), which tilts the fit by 0.1-0.5 deg and shifts it by 4 cm on the tiny
campus; against the submap the loops are within 1 cm and 0.04 deg of the truth. Whole scans,
ground included: point-to-plane residuals on the ground constrain height, roll and pitch only,
so the flat ground's rings do not pull the translation as in kiss-icp's point-to-point ICP.

The loops become ``BetweenFactorPose3(x_i, x_j)`` in the ground-plane graph
(``ground_planes.hold_to_ground``), so one gtsam solve spreads the loop's correction over
the route.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pydantic import Field

from ..config import StrictModel
from ..geometry import invert_pose, transform_points

log = logging.getLogger(__name__)


class LoopConfig(StrictModel):
    """Which scan pairs are revisits, how they are registered, and their factor's noise."""

    radius_m: float = Field(3.0, gt=0, description="odometry positions nearer: a revisit")
    min_gap_m: float = Field(30.0, gt=0, description="route between the two scans, at least")
    stride: int = Field(1, ge=1, description="a loop at every stride-th revisiting scan")
    voxel_m: float = Field(0.2, gt=0, description="scans downsampled for the ICP")
    max_correspondence_m: tuple[float, ...] = (1.0, 0.4)
    min_fitness: float = Field(0.5, gt=0, le=1, description="share of points matched")
    max_correction_m: float = Field(2.0, gt=0, description="larger change of the odometry's")
    submap_scans: int = Field(5, ge=0, description="scans each side of i in its submap")
    sigmas: tuple[float, float, float, float, float, float] = Field(
        (0.002, 0.002, 0.002, 0.02, 0.02, 0.02),
        description="loop factor: roll, pitch, yaw (rad), x, y, z (m)",
    )


@dataclass(frozen=True)
class Loop:
    """Scan ``j`` seen from scan ``i``: ``T_i_j`` ``[4, 4]`` (``T_lidar_i_lidar_j``)."""

    i: int
    j: int
    T_i_j: np.ndarray
    fitness: float


def _route_m(T_world_lidar: np.ndarray) -> np.ndarray:
    """Route length ``[S]`` from the first pose to each."""
    steps_m = np.linalg.norm(np.diff(T_world_lidar[:, :3, 3], axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps_m)])


def revisit_pairs(T_world_lidar: np.ndarray, config: LoopConfig) -> list[tuple[int, int]]:
    """``(i, j)``, ``i < j``: for each revisiting scan ``j`` the nearest earlier scan."""
    xyz = T_world_lidar[:, :3, 3]
    route_m = _route_m(T_world_lidar)
    pairs, last_j = [], -config.stride
    for j in range(len(xyz)):
        earlier = np.flatnonzero(route_m <= route_m[j] - config.min_gap_m)
        if not len(earlier) or j - last_j < config.stride:
            continue
        dist_m = np.linalg.norm(xyz[earlier] - xyz[j], axis=1)
        if dist_m.min() < config.radius_m:
            pairs.append((int(earlier[np.argmin(dist_m)]), j))
            last_j = j
    return pairs


def _cloud(xyz: np.ndarray, voxel_m: float, normals: bool):
    import open3d as o3d

    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz)).voxel_down_sample(voxel_m)
    if normals:
        cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=5 * voxel_m, max_nn=30))
    return cloud


def register_pair(
    source_xyz: np.ndarray,
    target_xyz: np.ndarray,
    T_target_source: np.ndarray,
    voxel_m: float,
    max_correspondence_m: Sequence[float],
) -> tuple[np.ndarray, float]:
    """``source_xyz`` ``[N, 3]`` onto ``target_xyz`` ``[M, 3]`` (both thinned to ``voxel_m``)
    from the guess ``T_target_source``, point-to-plane ICP within each of
    ``max_correspondence_m`` in turn -> the registered ``T_target_source`` and its fitness."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    source, target = _cloud(source_xyz, voxel_m, False), _cloud(target_xyz, voxel_m, True)
    T, fitness = T_target_source, 0.0
    for max_m in max_correspondence_m:
        result = reg.registration_icp(
            source, target, max_m, T, reg.TransformationEstimationPointToPlane()
        )
        T, fitness = result.transformation, result.fitness
    return np.asarray(T), float(fitness)


def submap(
    T_world_lidar: np.ndarray, clouds: Sequence[np.ndarray], anchor: int, scans: Sequence[int]
) -> np.ndarray:
    """The points ``[M, 3]`` of ``clouds[k]`` for ``k`` in ``scans``, at their poses
    ``T_world_lidar`` ``[S, 4, 4]``, in the frame of scan ``anchor``."""
    T_anchor_world = invert_pose(T_world_lidar[anchor])
    return np.concatenate(
        [transform_points(T_anchor_world @ T_world_lidar[k], clouds[k]) for k in scans]
    )


def find_loops(
    T_world_lidar: np.ndarray, clouds: Sequence[np.ndarray], config: LoopConfig
) -> list[Loop]:
    """Registered revisits of the trajectory ``T_world_lidar`` ``[S, 4, 4]`` whose scans are
    ``clouds`` ``[S]`` of ``[N, 3]`` (LiDAR frame)."""
    loops, route_m = [], _route_m(T_world_lidar)
    for i, j in revisit_pairs(T_world_lidar, config):
        guess = invert_pose(T_world_lidar[i]) @ T_world_lidar[j]
        near = [  # the earlier place only, never the revisit itself
            k
            for k in range(i - config.submap_scans, i + config.submap_scans + 1)
            if 0 <= k < len(clouds) and route_m[k] <= route_m[j] - config.min_gap_m
        ]
        T_i_j, fitness = register_pair(
            clouds[j],
            submap(T_world_lidar, clouds, i, near),
            guess,
            config.voxel_m,
            config.max_correspondence_m,
        )
        correction_m = np.linalg.norm((invert_pose(guess) @ T_i_j)[:3, 3])
        accepted = fitness >= config.min_fitness and correction_m <= config.max_correction_m
        log.info(
            "loop %d -> %d: fitness %.2f, %.2f m from the odometry%s",
            j,
            i,
            fitness,
            correction_m,
            "" if accepted else ": rejected",
        )
        if accepted:
            loops.append(Loop(i, j, T_i_j, fitness))
    return loops
