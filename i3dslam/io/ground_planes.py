"""The ground plane of each LiDAR scan, and a gtsam pose graph that holds the odometry to it.

A level spinning LiDAR moving over flat ground sees the same rings on the ground wherever it
is: the ground points of a scan match the previous scan's best with no motion at all. On
the simulator's campus (ground ~60 % of the returns) that pulls kiss-icp's steps 20-70 %
short. So the ground is split off each scan (open3d RANSAC plane) before kiss-icp, which
then registers the structure only; the height, roll and pitch that the ground alone
constrained come back from the ground planes in a gtsam graph::

    x_k --BetweenFactorPose3 (kiss-icp step: tight yaw and x, y; loose z, roll, pitch)--> x_k+1
    x_k --OrientedPlane3Factor(ground_k)--> g_k <--OrientedPlane3Factor(ground_k+1)-- x_k+1

Loop closures (``loop_closure``) and the scans refined against their neighbours
(``map_refine``) join the same graph as ``BetweenFactorPose3(x_i, x_j)``.
One plane landmark ``g_k`` per pair of consecutive scans: the ground is taken as locally
flat (one step), not as one plane for the whole route. Planes are ``[4]`` ``(n, d)`` with
``n . p + d = 0`` for ``p`` in the scan's LiDAR frame and ``n`` pointing up (``+z``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydantic import Field

from ..config import StrictModel
from ..geometry import Trajectory, invert_pose
from .loop_closure import Loop

BetweenGroup = tuple[Sequence[Loop], Sequence[float]]
"""Relative poses ``T_i_j`` of scan pairs and their noise: roll, pitch, yaw (rad), x, y, z (m)."""


class GroundConfig(StrictModel):
    """Ground split (RANSAC) and the pose graph's noise model."""

    inlier_m: float = Field(0.15, gt=0, description="RANSAC distance of a ground point")
    ransac_iterations: int = Field(200, ge=1)
    min_fraction: float = Field(0.1, ge=0, le=1, description="less ground: scan kept whole")
    max_tilt_deg: float = Field(30.0, gt=0, le=90, description="steeper plane: not ground")
    step_sigmas: tuple[float, float, float, float, float, float] = Field(
        (0.02, 0.02, 0.002, 0.02, 0.02, 0.5),
        description="kiss-icp step: roll, pitch, yaw (rad), x, y, z (m) in the LiDAR frame",
    )
    plane_normal_sigma_rad: float = Field(0.002, gt=0)
    plane_offset_sigma_m: float = Field(0.01, gt=0)


def split_ground(xyz: np.ndarray, config: GroundConfig) -> tuple[np.ndarray, np.ndarray | None]:
    """Points ``[N, 3]`` (LiDAR frame) -> ground mask ``[N]`` bool and the ground plane
    ``[4]`` (``None`` and an all-false mask where no plane is level and large enough)."""
    import open3d as o3d

    none = np.zeros(len(xyz), bool), None
    if len(xyz) < 3:
        return none
    o3d.utility.random.seed(0)  # each scan's RANSAC on its own: same scan, same ground
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    _, inliers = cloud.segment_plane(config.inlier_m, 3, config.ransac_iterations)
    inliers = np.asarray(inliers, dtype=np.int64)
    # least squares through the inliers (RANSAC's three-point plane is only within inlier_m),
    # whose ground is then every point near that plane
    centre = xyz[inliers].mean(axis=0)
    normal = np.linalg.svd(xyz[inliers] - centre, full_matrices=False)[2][2]
    normal = normal if normal[2] >= 0 else -normal
    plane = np.append(normal, -normal @ centre)
    ground = np.abs(xyz @ normal + plane[3]) < config.inlier_m
    level = plane[2] >= np.cos(np.radians(config.max_tilt_deg))
    if not level or ground.mean() < config.min_fraction:
        return none
    return ground, plane


def hold_to_ground(
    odometry: Trajectory,
    planes: list[np.ndarray | None],
    config: GroundConfig,
    between: Sequence[BetweenGroup] = (),
    initial: np.ndarray | None = None,
) -> Trajectory:
    """``T_world_lidar`` ``[S, 4, 4]`` of ``odometry`` (kiss-icp, first pose identity) after
    a gtsam Levenberg-Marquardt solve with the ground planes ``planes`` ``[S]`` (``None``:
    no ground in that scan) and the relative poses ``between`` (loop closures, refined
    scans), from ``initial`` ``[S, 4, 4]`` (default: the odometry). Without two consecutive
    planes or a relative pose the odometry comes back as it is."""
    import gtsam

    T = odometry.T_world_cam
    T_init = T if initial is None else initial
    pairs = [k for k in range(len(T) - 1) if planes[k] is not None and planes[k + 1] is not None]
    if not pairs and not any(len(loops) for loops, _ in between):
        return odometry
    X, G = (lambda k: gtsam.symbol("x", k)), (lambda k: gtsam.symbol("g", k))
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    graph.add(
        gtsam.PriorFactorPose3(X(0), gtsam.Pose3(T[0]), gtsam.noiseModel.Isotropic.Sigma(6, 1e-6))
    )
    step_noise = gtsam.noiseModel.Diagonal.Sigmas(np.asarray(config.step_sigmas))
    plane_noise = gtsam.noiseModel.Diagonal.Sigmas(
        np.array([config.plane_normal_sigma_rad] * 2 + [config.plane_offset_sigma_m])
    )
    for k, T_world_lidar in enumerate(T):
        values.insert(X(k), gtsam.Pose3(T_init[k]))
        if k:
            step = gtsam.Pose3(invert_pose(T[k - 1]) @ T_world_lidar)
            graph.add(gtsam.BetweenFactorPose3(X(k - 1), X(k), step, step_noise))
    for k in pairs:
        plane_world = gtsam.OrientedPlane3(planes[k]).transform(gtsam.Pose3(T_init[k]).inverse())
        values.insert(G(k), plane_world)
        graph.add(gtsam.OrientedPlane3Factor(planes[k], plane_noise, X(k), G(k)))
        graph.add(gtsam.OrientedPlane3Factor(planes[k + 1], plane_noise, X(k + 1), G(k)))
    for loops, sigmas in between:
        noise = gtsam.noiseModel.Diagonal.Sigmas(np.asarray(sigmas))
        for loop in loops:
            graph.add(
                gtsam.BetweenFactorPose3(X(loop.i), X(loop.j), gtsam.Pose3(loop.T_i_j), noise)
            )
    result = gtsam.LevenbergMarquardtOptimizer(graph, values).optimize()
    return Trajectory(
        odometry.t_sec.copy(), np.stack([result.atPose3(X(k)).matrix() for k in range(len(T))])
    )
