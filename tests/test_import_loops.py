"""Loop closures of ``map from-scans``: revisit pairs, pair registration (open3d), and the
loop factors in the ground-plane graph (gtsam)."""

import numpy as np
from scipy.spatial.transform import Rotation
from test_import_lidar import drive, scans_of

from i3dslam.geometry import Trajectory, invert_pose, make_pose
from i3dslam.io.ground_planes import GroundConfig, hold_to_ground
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
    xyz = [s[:, :3].astype(np.float64) for _, s in scans_of(traj)]
    truth = invert_pose(traj.T_world_cam[0]) @ traj.T_world_cam  # the last: 2 m, 6 degrees on
    turn = Rotation.from_euler("z", 3, degrees=True).as_matrix()
    guess = truth[-1] @ make_pose(turn, [0.4, -0.3, 0.1])
    config = LoopConfig()
    T, fitness = register_pair(xyz[-1], xyz[0], guess, config.voxel_m, config.max_correspondence_m)
    assert fitness > 0.8 and np.linalg.norm(T[:3, 3] - truth[-1, :3, 3]) < 0.03
    assert np.degrees(Rotation.from_matrix(T[:3, :3] @ truth[-1, :3, :3].T).magnitude()) < 0.2
    # found as a loop against the submap of the nearest earlier scan and its neighbours (at
    # their true poses), from the same guess: the relative pose comes back
    poses = truth.copy()
    poses[-1] = guess
    loops = find_loops(poses, xyz, LoopConfig(min_gap_m=1.5, submap_scans=1))
    assert len(loops) == 1 and loops[0].j == 4 and loops[0].i < 2
    T_i_4 = invert_pose(truth[loops[0].i]) @ truth[-1]
    assert np.linalg.norm(loops[0].T_i_j[:3, 3] - T_i_4[:3, 3]) < 0.02
    rejected = find_loops(poses, xyz, LoopConfig(min_gap_m=1.5, max_correction_m=0.1))
    assert rejected == []


def test_loop_factor_takes_out_the_drift_of_a_round():
    truth = circle()
    drifted = circle(yaw_drift_deg=0.3)  # 12 degrees and 1.2 m off when back at the start
    odometry = Trajectory(np.arange(len(truth)) * 0.1, drifted)
    loop = Loop(0, len(truth) - 1, invert_pose(truth[0]) @ truth[-1], 1.0)
    none = [None] * len(truth)
    held = hold_to_ground(odometry, none, GroundConfig(), [([loop], LoopConfig().sigmas)])
    held = held.T_world_cam
    before_m = np.linalg.norm(drifted[:, :3, 3] - truth[:, :3, 3], axis=1)
    after_m = np.linalg.norm(held[:, :3, 3] - truth[:, :3, 3], axis=1)
    assert before_m[-1] > 1.0 and after_m[-1] < 0.1 and after_m.max() < 0.5 * before_m.max()
    assert hold_to_ground(odometry, none, GroundConfig()) is odometry  # nothing to hold to
