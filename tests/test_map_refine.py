"""Scans refined against the previous ones (``map_refine``) and in the ground-plane graph:
scans of the box courtyard of ``test_import_lidar`` at perturbed poses."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_import_lidar import drive, scans_of

from i3dslam.geometry import Trajectory, invert_pose, make_pose
from i3dslam.io.ground_planes import GroundConfig, split_ground
from i3dslam.io.lidar_odometry import LidarOdometryConfig, solve_trajectory
from i3dslam.io.map_refine import RefineConfig, match_to_previous, thin_scans


def perturbed(T_world_lidar, seed=0, shift_m=0.05, turn_deg=0.3):
    """Each pose but the first moved by up to ``shift_m`` and turned by up to ``turn_deg``."""
    rng = np.random.default_rng(seed)
    out = T_world_lidar.copy()
    for k in range(1, len(out)):
        turn = Rotation.from_rotvec(np.radians(rng.uniform(-turn_deg, turn_deg, 3))).as_matrix()
        out[k] = out[k] @ make_pose(turn, rng.uniform(-shift_m, shift_m, 3))
    return out


def relative_errors(T_i_j, truth, i, j):
    """Translation (m) and rotation (deg) of ``T_i_j`` off the true relative pose."""
    D = invert_pose(invert_pose(truth[i]) @ truth[j]) @ T_i_j
    return np.linalg.norm(D[:3, 3]), np.degrees(Rotation.from_matrix(D[:3, :3]).magnitude())


N_SCANS = 7


@pytest.fixture(scope="module")
def yard():
    """A drive's true ``T_world_lidar`` (first pose identity), time stamps and its scans."""
    traj = drive(n=N_SCANS)
    truth = invert_pose(traj.T_world_cam[0]) @ traj.T_world_cam
    return truth, traj.t_sec, [s[:, :3].astype(np.float64) for _, s in scans_of(traj)]


def test_match_to_previous_pulls_perturbed_steps_back(yard):
    truth, _, clouds = yard
    clouds = thin_scans(clouds, 0.2)
    start = perturbed(truth)
    matches = match_to_previous(start, clouds, RefineConfig())
    assert [(m.i, m.j) for m in matches] == [(k - 1, k) for k in range(1, N_SCANS)]
    before = np.array(
        [
            relative_errors(invert_pose(start[k - 1]) @ start[k], truth, k - 1, k)
            for k in range(1, N_SCANS)
        ]
    )
    after = np.array([relative_errors(m.T_i_j, truth, m.i, m.j) for m in matches])
    assert np.median(before[:, 0]) > 0.03 and np.median(before[:, 1]) > 0.2
    assert after[:, 0].max() < 0.01 and after[:, 1].max() < 0.1, after
    # a guess beyond max_correction_m: no factor, the chain goes on from the guess
    assert match_to_previous(start[:3], clouds[:3], RefineConfig(max_correction_m=0.001)) == []


def test_refine_rounds_take_the_perturbation_out_of_the_graph(yard):
    truth, t_sec, clouds = yard
    odometry = Trajectory(t_sec, perturbed(truth, seed=1))  # as if kiss-icp's steps
    planes = [split_ground(xyz, GroundConfig())[1] for xyz in clouds]
    errors_m = []
    for rounds in (0, 1):
        config = LidarOdometryConfig(max_range_m=60.0, loops=None, refine_rounds=rounds)
        est = solve_trajectory(odometry, clouds, planes, config).T_world_cam
        errors_m.append(np.linalg.norm(est[:, :3, 3] - truth[:, :3, 3], axis=1))
    assert errors_m[0].max() > 0.04 and errors_m[1].max() < 0.015, errors_m
