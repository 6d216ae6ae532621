"""Loop closures of ``map from-scans``: revisit pairs, pair registration (open3d), and the
loop factors in the ground-plane graph (gtsam)."""

import numpy as np
from scipy.spatial.transform import Rotation
from test_import_lidar import drive, scans_of

from i3dslam.geometry import Trajectory, invert_pose, make_pose
from i3dslam.io.ground_planes import GroundConfig, hold_to_ground, split_ground
from i3dslam.io.loop_closure import Loop, LoopConfig, find_loops, register_pair, revisit_pairs


def circle(n=40, radius_m=6.0, yaw_drift_deg=0.0):
    """``T_world_lidar`` ``[n + 1, 4, 4]`` once round a circle (the last pose is the first's
    place), heading along it; ``yaw_drift_deg`` per step added to the heading of the route."""
    poses, heading, xy = [], 0.0, np.zeros(2)
    step_m = 2 * np.pi * radius_m / n
    for _ in range(n + 1):
        poses.append(make_pose(Rotation.from_euler("z", heading).as_matrix(), [*xy, 0.0]))
        xy = xy + step_m * np.array([np.cos(heading), np.sin(heading)])
        heading += 2 * np.pi / n + np.radians(yaw_drift_deg)
    return np.stack(poses)


def test_revisit_pairs_only_after_the_route_came_back():
    T = circle()  # 37.7 m round
    pairs = revisit_pairs(T, LoopConfig(radius_m=0.5, min_gap_m=30.0))
    assert pairs == [(0, 40)]
    assert revisit_pairs(T, LoopConfig(radius_m=0.5, min_gap_m=40.0)) == []
    many = revisit_pairs(T, LoopConfig(radius_m=2.0, min_gap_m=30.0))
    assert len(many) > 1 and all(j - i >= 30 for i, j in many) and (0, 40) in many


def test_register_pair_recovers_the_relative_pose():
    traj = drive(n=5)
    (_, first), *_, (_, last) = list(scans_of(traj))
    xyz = [s[:, :3].astype(np.float64) for s in (first, last)]
    structure = [p[~split_ground(p, GroundConfig())[0]] for p in xyz]
    truth = invert_pose(traj.T_world_cam[0]) @ traj.T_world_cam[-1]  # 2 m, 6 degrees
    guess = truth @ make_pose(
        Rotation.from_euler("z", 3, degrees=True).as_matrix(), [0.4, -0.3, 0.1]
    )
    T, fitness = register_pair(structure[1], structure[0], guess, LoopConfig())
    # walls and pillars hold yaw and x, y; z, roll and pitch are the ground planes' to hold
    assert fitness > 0.8 and np.linalg.norm(T[:2, 3] - truth[:2, 3]) < 0.03
    yaw_error_deg = Rotation.from_matrix(T[:3, :3] @ truth[:3, :3].T).as_euler("xyz", True)[2]
    assert abs(yaw_error_deg) < 0.2 and abs(T[2, 3]) < 0.2
    # a loop found on the same scans keeps that pose; a bad guess far off is rejected
    loops = find_loops(
        np.stack([np.eye(4), guess]),
        xyz,
        [np.abs(p[:, 2] + 1.2) < 0.15 for p in xyz],
        LoopConfig(min_gap_m=1.0),
    )
    assert len(loops) == 1 and np.allclose(loops[0].T_i_j, T, atol=0.02)


def test_loop_factor_takes_out_the_drift_of_a_round():
    truth = circle()
    drifted = circle(yaw_drift_deg=0.3)  # 12 degrees and 1.2 m off when back at the start
    odometry = Trajectory(np.arange(len(truth)) * 0.1, drifted)
    loop = Loop(0, len(truth) - 1, invert_pose(truth[0]) @ truth[-1], 1.0)
    none = [None] * len(truth)
    held = hold_to_ground(odometry, none, GroundConfig(), [loop]).T_world_cam
    before_m = np.linalg.norm(drifted[:, :3, 3] - truth[:, :3, 3], axis=1)
    after_m = np.linalg.norm(held[:, :3, 3] - truth[:, :3, 3], axis=1)
    assert before_m[-1] > 1.0 and after_m[-1] < 0.1 and after_m.max() < 0.5 * before_m.max()
    assert hold_to_ground(odometry, none, GroundConfig()) is odometry  # nothing to hold to
