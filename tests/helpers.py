"""Shared fakes for tests: random poses, toy trajectories, tiny datasets."""

from __future__ import annotations

import numpy as np
from evo.core import metrics, sync
from scipy.spatial.transform import Rotation

from i3dslam.backend import BackendConfig, BackendStats, PriorSet
from i3dslam.backend.aligner import SegmentAligner
from i3dslam.geometry import R_world_cam_from_yaw_pitch_roll, Trajectory, invert_pose, make_pose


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


VO_SCALE = 0.37  # VO units per metre


def route(n: int = 300, seed: int = 0) -> Trajectory:
    """A smooth ~300 m walk (1 m per keyframe, 1 s apart), gently undulating in z."""
    rng = np.random.default_rng(seed)
    yaw = np.cumsum(np.convolve(rng.normal(0.0, 0.08, n), np.ones(15) / 15, mode="same"))
    xy = np.cumsum(np.stack([np.cos(yaw), np.sin(yaw)], axis=1), axis=0)
    z = 1.6 + 0.5 * np.sin(np.arange(n) / 40.0)
    T = [
        make_pose(R_world_cam_from_yaw_pitch_roll(y, 0.0, 0.0), [p[0], p[1], h])
        for y, p, h in zip(yaw, xy, z)
    ]
    return Trajectory(np.arange(n, dtype=float), np.stack(T))


def drifting_vo(
    gt: Trajectory,
    seed: int = 1,
    T_vo_start: np.ndarray | None = None,
    yaw_drift_rad: float = 0.003,
) -> Trajectory:
    """Monocular-like odometry of ``gt``: scale 0.37, ``yaw_drift_rad`` per keyframe (0.17
    deg), noise; in a frame whose origin is ``T_vo_start`` (identity: the first camera)."""
    rng = np.random.default_rng(seed)
    T = [np.eye(4) if T_vo_start is None else T_vo_start]
    for i in range(1, len(gt)):
        d = invert_pose(gt.T_world_cam[i - 1]) @ gt.T_world_cam[i]
        rotvec = np.array([0.0, -yaw_drift_rad, 0.0]) + rng.normal(0.0, 0.003, 3)  # -y_cam = up
        R = d[:3, :3] @ Rotation.from_rotvec(rotvec).as_matrix()
        T.append(T[-1] @ make_pose(R, VO_SCALE * (d[:3, 3] + rng.normal(0.0, 0.01, 3))))
    return Trajectory(gt.t_sec, np.stack(T))


def noisy_priors(
    gt: Trajectory, every: int = 3, sigma_m: float = 1.0, outlier_share: float = 0.0, seed: int = 2
) -> PriorSet:
    """A prior every ``every`` poses (sigma ``sigma_m``); a share are 10-110 m off."""
    rng = np.random.default_rng(seed)
    idx = np.arange(0, len(gt), every)
    p = gt.positions_xyz[idx] + rng.normal(0.0, sigma_m, (len(idx), 3))
    bad = rng.random(len(idx)) < outlier_share
    direction = rng.normal(size=(int(bad.sum()), 3)) * [1.0, 1.0, 0.1]
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    p[bad] += direction * rng.uniform(10.0, 110.0, (int(bad.sum()), 1))
    return PriorSet(gt.t_sec[idx], p, np.full(len(idx), sigma_m))


def ape_rmse_m(gt: Trajectory, est: Trajectory) -> float:
    """Translation APE RMSE (m), no alignment."""
    ref, e = sync.associate_trajectories(gt.to_evo(), est.to_evo(), max_diff=0.01)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, e))
    return float(ape.get_statistic(metrics.StatisticsType.rmse))


R_YDOWN_ZUP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # z-up -> y-down


def odometry_of(gt: Trajectory, scale: float = 0.4) -> Trajectory:
    """``gt`` in another frame (first pose at the origin) and scale: a monocular odometry."""
    T = np.linalg.inv(gt.T_world_cam[0]) @ gt.T_world_cam
    T[:, :3, 3] *= scale
    return Trajectory(gt.t_sec, T)


def aligner_on_route(n: int, **config) -> tuple[SegmentAligner, Trajectory, Trajectory]:
    """A ``SegmentAligner`` holding ``n`` keyframes of one VO segment of a drifting VO of
    ``route(n)``, with that ground truth and VO."""
    gt = route(n)
    vo = drifting_vo(gt)
    aligner = SegmentAligner(BackendConfig(**config), False, BackendStats())
    for i in range(n):
        aligner.add_keyframe(i, float(i), 0, vo.T_world_cam[i], None, lambda T: np.eye(6))
    return aligner, gt, vo
