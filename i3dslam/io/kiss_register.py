"""One kiss-icp step that re-locks at sharp turns: its registration from yaw-offset guesses.

kiss-icp predicts each scan's pose with a constant-velocity model and registers from there
within ``3 sigma`` of its adaptive threshold. Where the route's yaw rate changes sharply
between two scans (the simulator's campus turns 15 -> 26 -> 29 -> 16 deg per 1 m scan) the
prediction is 10+ deg off, ICP settles in a wrong minimum (a few percent of the scan's
points then lie near the local map) and the next constant-velocity guess carries the error
on: the track spins away. So each step scores the registered scan against the local map
(share of its points within ``inlier_m`` of a map point); where that share falls below
``relock_ratio`` of the recent scans' median, the same kiss-icp registration runs again
from the prediction turned by ``relock_yaw_deg`` (+-10 ... +-120 deg, nearest first, until one
fits as well as ``settle_ratio`` of the usual share) and the best-scoring pose is kept::

    guess = last_pose @ last_delta             (kiss-icp's constant velocity)
    pose  = align_points_to_map(scan, guess)    (kiss-icp's registration)
    share of scan points near the map < ratio * median?  -> align from guess @ Rz(dyaw)
    threshold, local map, last_delta, last_pose updated as KissICP.register_frame does

The steps are those of ``KissICP.register_frame`` (kiss-icp 1.3), with its components.
"""

from __future__ import annotations

import logging

import numpy as np
from pydantic import Field

from ..config import StrictModel
from ..geometry import transform_points

log = logging.getLogger(__name__)


class RelockConfig(StrictModel):
    """When and from where a kiss-icp step is registered again."""

    inlier_m: float = Field(0.3, gt=0, description="a scan point this near the map fits")
    relock_ratio: float = Field(0.6, gt=0, le=1, description="of the recent median share")
    history: int = Field(20, ge=1, description="recent steps whose median share is the norm")
    relock_yaw_deg: tuple[float, ...] = Field(
        tuple(float(sign * d) for d in range(10, 121, 10) for sign in (1, -1)),
        description="turns of the guess tried in this order, until one fits as well as usual",
    )
    settle_ratio: float = Field(0.9, gt=0, le=1, description="of the median share: stop")


def _rot_z(yaw_deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    return T


class RelockingStep:
    """``step(odometry, points)`` registers one scan into a ``KissICP`` ``odometry``."""

    def __init__(self, config: RelockConfig) -> None:
        self.config = config
        self.shares: list[float] = []
        self.relocked: list[int] = []  # step indices (0: the first scan)
        self.n_steps = 0

    def _share(self, tree, points: np.ndarray, T_world_lidar: np.ndarray) -> float:
        dist_m, _ = tree.query(
            transform_points(T_world_lidar, points),
            distance_upper_bound=self.config.inlier_m,
            workers=-1,
        )
        return float(np.mean(dist_m < self.config.inlier_m))

    def step(self, odometry, points: np.ndarray) -> np.ndarray:
        """Register ``points`` ``[N, 3]`` float64 (LiDAR frame) -> ``T_world_lidar`` ``[4, 4]``."""
        from scipy.spatial import cKDTree

        frame = odometry.preprocessor.preprocess(points, np.zeros(0), odometry.last_delta)
        source, frame_downsample = odometry.voxelize(frame)
        sigma = odometry.adaptive_threshold.get_threshold()

        def align(guess: np.ndarray) -> np.ndarray:
            return odometry.registration.align_points_to_map(
                points=source,
                voxel_map=odometry.local_map,
                initial_guess=guess,
                max_correspondance_distance=3 * sigma,
                kernel=sigma,
            )

        guess = odometry.last_pose @ odometry.last_delta  # constant velocity
        pose = align(guess)
        if not odometry.local_map.empty():
            tree = cKDTree(odometry.local_map.point_cloud())
            share = self._share(tree, source, pose)
            recent = self.shares[-self.config.history :]
            usual = float(np.median(recent)) if recent else 0.0
            if recent and share < self.config.relock_ratio * usual:
                guess, pose, share = self._relock(tree, source, align, guess, pose, share, usual)
            self.shares.append(share)
        # update: threshold, local map, motion model
        odometry.adaptive_threshold.update_model_deviation(np.linalg.inv(guess) @ pose)
        odometry.local_map.update(frame_downsample, pose)
        odometry.last_delta = np.linalg.inv(odometry.last_pose) @ pose
        odometry.last_pose = pose
        self.n_steps += 1
        return pose

    def _relock(self, tree, source, align, guess, pose, share, usual):
        best = (guess, pose, share)
        for yaw_deg in self.config.relock_yaw_deg:
            turned = guess @ _rot_z(yaw_deg)
            candidate = align(turned)
            candidate_share = self._share(tree, source, candidate)
            if candidate_share > best[2]:
                best = (turned, candidate, candidate_share)
            if best[2] >= self.config.settle_ratio * usual:
                break
        self.relocked.append(self.n_steps)
        log.info(
            "kiss-icp step %d re-locked: %.0f %% of the scan near the map from the constant-"
            "velocity guess, %.0f %% from a turned one",
            self.n_steps,
            100 * share,
            100 * best[2],
        )
        return best
