"""Each scan registered again against the previous scans' submap (open3d point-to-plane ICP).

After odometry, ground planes and loops, the steps between scans are still a centimetre
off: kiss-icp registered the structure alone (the ground split off), against its running
local map. So every scan ``k`` is registered again, in order and whole (ground included),
against the submap of the ``submap_scans`` previous scans at their refined poses, in the
frame of scan ``k - 1``, from its current relative pose::

    T_world_lidar [S, 4, 4] --ICP(scan k -> previous scans' submap in scan k-1's frame)-->
      fitness >= min_fitness and within max_correction_m of the current step
      --> Loop(k - 1, k, T_k-1_k)  (one between factor per scan)

Against a submap of its predecessors a scan's step is within 2-3 mm of the truth on the
simulator's campus (9 mm before), but its pitch is biased by 0.02-0.05 deg per step, always
the same way: a chain of such steps bends (its older scans tilt the submap that the next scan
follows). So the relative poses join the ground-plane graph (``ground_planes.hold_to_ground``)
with tight yaw, x and y and loose roll, pitch and z, which the ground planes keep; the kiss-icp
steps and the loops stay in the same graph. A round is one pass and one solve.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np
from pydantic import Field

from ..config import StrictModel
from ..geometry import invert_pose
from .loop_closure import Loop, register_pair, submap

log = logging.getLogger(__name__)


class RefineConfig(StrictModel):
    """Which scans form a scan's submap, the ICP, and the factor's noise."""

    submap_scans: int = Field(5, ge=1, description="previous scans in a scan's submap")
    voxel_m: float = Field(0.2, gt=0, description="scans and submaps thinned for the ICP")
    max_correspondence_m: tuple[float, ...] = (0.5, 0.2)
    min_fitness: float = Field(0.5, gt=0, le=1, description="share of points matched")
    max_correction_m: float = Field(0.5, gt=0, description="larger change of the current pose")
    sigmas: tuple[float, float, float, float, float, float] = Field(
        (0.01, 0.01, 0.0005, 0.005, 0.005, 0.05),  # roll, pitch, z: the ground planes'
        description="refined relative pose: roll, pitch, yaw (rad), x, y, z (m)",
    )


def thin_scans(clouds: Sequence[np.ndarray], voxel_m: float) -> list[np.ndarray]:
    """Each scan ``[N, 3]`` voxelized (open3d) -> ``[N', 3]`` float64, for cheaper submaps."""
    import open3d as o3d

    return [
        np.asarray(
            o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
            .voxel_down_sample(voxel_m)
            .points
        )
        for xyz in clouds
    ]


def match_to_previous(
    T_world_lidar: np.ndarray, clouds: Sequence[np.ndarray], config: RefineConfig
) -> list[Loop]:
    """Scans ``1 .. S-1`` of ``clouds`` ``[S]`` of ``[N, 3]`` (LiDAR frame) in order, each
    registered against the previous ones at their refined poses, from its relative pose in
    ``T_world_lidar`` ``[S, 4, 4]`` -> ``Loop(k - 1, k, T_k-1_k)`` for the accepted fits."""
    T_refined = np.array(T_world_lidar, dtype=np.float64)
    matches, corrections_m = [], []
    for k in range(1, len(clouds)):
        guess = invert_pose(T_world_lidar[k - 1]) @ T_world_lidar[k]
        T, fitness = register_pair(
            clouds[k],
            submap(T_refined, clouds, k - 1, range(max(0, k - config.submap_scans), k)),
            guess,
            config.voxel_m,
            config.max_correspondence_m,
        )
        correction_m = float(np.linalg.norm((invert_pose(guess) @ T)[:3, 3]))
        if fitness >= config.min_fitness and correction_m <= config.max_correction_m:
            matches.append(Loop(k - 1, k, T, fitness))
            corrections_m.append(correction_m)
        else:  # the current relative pose carries the chain on
            T = guess
        T_refined[k] = T_refined[k - 1] @ T
    log.info(
        "%d of %d scans refined against the previous ones, median correction %.3f m",
        len(matches),
        len(clouds) - 1,
        float(np.median(corrections_m)) if corrections_m else 0.0,
    )
    return matches
