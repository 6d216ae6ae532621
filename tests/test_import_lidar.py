"""LiDAR scans -> map with kiss-icp: scans of a box courtyard from the simulator's LiDAR.

The commands (`map from-scans` and `gt from-lidar`) run through
``i3dslam/cli/importers.py``.
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from i3dslam.cli import app
from i3dslam.geometry import Trajectory, make_pose, read_tum
from i3dslam.io.ground_planes import GroundConfig, hold_to_ground, split_ground
from i3dslam.io.kiss_register import RelockConfig
from i3dslam.io.lidar_odometry import LidarOdometryConfig, lidar_odometry, map_from_scans
from i3dslam.io.scans import ScanWriter
from i3dslam.map_io import read_map_pcd
from i3dslam.sim.lidar import SpinningLidar

runner = CliRunner(env={"COLUMNS": "200"})


def courtyard():
    """An open3d raycasting scene: ground, four walls of a 40 m x 30 m yard, thirty pillars."""
    import open3d as o3d

    rng = np.random.default_rng(0)
    boxes = [
        ((40, 30, 0.2), (-20, -15, -0.2)),
        ((40, 0.5, 4), (-20, 15, 0)),
        ((40, 0.5, 4), (-20, -15.5, 0)),
        ((0.5, 30, 4), (20, -15, 0)),
        ((0.5, 30, 4), (-20.5, -15, 0)),
    ]
    path_xy = drive().T_world_cam[:, :2, 3]
    while len(boxes) < 35:  # pillars clear of the drive
        size, corner = rng.uniform(0.5, 2.0, 2), rng.uniform(-14, 14, 2)
        if np.linalg.norm(path_xy - (corner + size / 2), axis=1).min() > 3.0:
            boxes.append(((size[0], size[1], 3.0), (*corner, 0)))
    scene = o3d.t.geometry.RaycastingScene()
    for (w, d, h), origin in boxes:
        box = o3d.geometry.TriangleMesh.create_box(w, d, h).translate(origin)
        scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(box))
    return scene


def drive(n=30, step_m=0.5):
    """A curving drive of ``n`` LiDAR poses (x forward, z up) at 1.2 m, ``step_m`` apart."""
    yaw = np.linspace(0, 0.8, n)
    xy = np.cumsum(step_m * np.stack([np.cos(yaw), np.sin(yaw)], axis=1), axis=0) - [8, 4]
    T = np.stack(
        [
            make_pose(Rotation.from_euler("z", y).as_matrix(), [p[0], p[1], 1.2])
            for y, p in zip(yaw, xy)
        ]
    )
    return Trajectory(np.arange(n) * 0.1, T)


def scans_of(traj, seed=0):
    lidar = SpinningLidar(
        n_beams=32,
        min_elevation_deg=-10.0,
        max_elevation_deg=20.0,
        azimuth_resolution_deg=0.4,
        max_range_m=60.0,
    )
    scene = courtyard()
    rng = np.random.default_rng(seed)
    for t, T in zip(traj.t_sec, traj.T_world_cam):
        xyz = lidar.scan(scene, T, rng)
        yield float(t), np.concatenate([xyz, np.full((len(xyz), 1), np.nan, np.float32)], 1)


def test_map_from_scans_tracks_and_maps(tmp_path):
    traj = drive()
    path = map_from_scans(
        scans_of(traj),
        len(traj),
        tmp_path / "ds",
        LidarOdometryConfig(icp_voxel_m=0.5, max_range_m=60.0),
    )
    est = read_tum(tmp_path / "ds" / "map" / "lidar_poses.tum")
    assert len(est) == len(traj) and np.allclose(est.T_world_cam[0], np.eye(4), atol=1e-6)
    # tracked from the first step on (the ground is kept out of kiss-icp): 14.5 m, no drift
    gt_rel = np.linalg.inv(traj.T_world_cam[0]) @ traj.T_world_cam
    err_m = np.linalg.norm(est.T_world_cam[:, :3, 3] - gt_rel[:, :3, 3], axis=1)
    assert err_m.max() < 0.1, err_m
    assert np.linalg.norm(gt_rel[-1, :3, 3]) > 12.0
    # the map's ground is flat at z = -1.2 in the first scan's frame
    points = read_map_pcd(path)
    ground = np.abs(points[:, 2] + 1.2) < 0.3
    assert ground.mean() > 0.2 and np.median(np.abs(points[ground, 2] + 1.2)) < 0.05


def test_ground_rings_pull_whole_scan_steps_short():
    """The cause the ground split removes: a level LiDAR over flat ground sees the same rings
    wherever it is, so kiss-icp on whole scans under-estimates the steps (7 % in this yard
    of pillars, 20-70 % on the open campus)."""
    traj = drive(n=12)
    kiss = LidarOdometryConfig(max_range_m=60.0, refine_rounds=0)  # kiss-icp's steps only
    whole, _ = lidar_odometry(scans_of(traj), kiss.model_copy(update={"ground": None}))
    split, _ = lidar_odometry(scans_of(traj), kiss)
    travelled = [np.linalg.norm(t.T_world_cam[-1, :3, 3]) for t in (whole, split)]
    truth = np.linalg.norm(traj.T_world_cam[-1, :3, 3] - traj.T_world_cam[0, :3, 3])
    assert travelled[0] < 0.95 * truth and abs(travelled[1] - truth) < 0.02 * truth, travelled


def turning_drive(yaw_steps_deg):
    """LiDAR poses 0.5 m apart whose heading turns by ``yaw_steps_deg`` ``[n]`` per step."""
    yaw = np.radians(np.cumsum(yaw_steps_deg))
    xy = np.cumsum(0.5 * np.stack([np.cos(yaw), np.sin(yaw)], axis=1), axis=0) - [8, 4]
    T = [make_pose(Rotation.from_euler("z", y).as_matrix(), [*p, 1.2]) for y, p in zip(yaw, xy)]
    return Trajectory(np.arange(len(yaw)) * 0.1, np.stack(T))


def test_relock_keeps_track_through_a_sharp_turn():
    """Straight, then 40 and 45 degrees between two scans: kiss-icp's constant-velocity guess
    is 40 degrees off, its ICP settles beside the truth and the track runs away; registered
    again from yaw-offset guesses where few points fit the map, the step is right."""
    traj = turning_drive([0, 0, 0, 0, 5, 40, 45, 10, 0])
    gt_rel = np.linalg.inv(traj.T_world_cam[0]) @ traj.T_world_cam
    errors_m = []
    for relock in (None, RelockConfig()):
        config = LidarOdometryConfig(
            max_range_m=60.0, icp_voxel_m=0.5, relock=relock, refine_rounds=0
        )
        est, _ = lidar_odometry(scans_of(traj), config)
        errors_m.append(np.linalg.norm(est.T_world_cam[:, :3, 3] - gt_rel[:, :3, 3], axis=1))
    assert errors_m[0][-1] > 1.0 and errors_m[1].max() < 0.1, errors_m


def test_split_ground_and_hold_to_ground():
    scan = next(scans_of(drive(n=1)))[1][:, :3].astype(np.float64)
    ground, plane = split_ground(scan, GroundConfig())
    assert np.allclose(plane, [0, 0, 1, 1.2], atol=0.02)
    assert np.mean(ground == (np.abs(scan[:, 2] + 1.2) < 0.15)) > 0.99
    assert split_ground(scan[~ground], GroundConfig(min_fraction=0.5))[1] is None
    # odometry that climbs 2 cm and pitches 0.2 degrees per step over flat ground: the
    # planes (all the same ground, 1.2 m below) bring height and attitude back
    n = 20
    truth = np.tile(np.eye(4), (n, 1, 1))
    truth[:, 0, 3] = np.arange(n) * 0.5
    drift = truth.copy()
    for k in range(n):
        drift[k, :3, :3] = Rotation.from_euler("y", 0.2 * k, degrees=True).as_matrix()
        drift[k, 2, 3] = 0.02 * k
    held = hold_to_ground(Trajectory(np.arange(n) * 0.1, drift), [plane] * n, GroundConfig())
    assert np.abs(held.T_world_cam[:, 2, 3]).max() < 0.01
    assert np.abs(held.T_world_cam[:, 2, 0]).max() < 0.05 * np.radians(0.2 * n)  # ~level
    assert np.abs(held.T_world_cam[:, 0, 3] - truth[:, 0, 3]).max() < 0.05


@pytest.mark.parametrize("source", ["scans", "bag"])
def test_cli_map_from_scans(tmp_path, source):
    traj = drive(n=12)
    writer = ScanWriter(tmp_path / "scans")
    for t, points in scans_of(traj):
        writer.write(t, points)
    writer.finish()
    args = ["--scans", str(tmp_path / "scans")]
    if source == "bag":
        from i3dslam.dataset import CameraMeta, DatasetWriter, Sequence, SequenceMeta
        from i3dslam.io.rosbag_export import LIDAR_TOPIC, export_rosbag

        meta = SequenceMeta(
            world="w", condition="c", camera=CameraMeta(width=4, height=2, rate_hz=10)
        )
        seq = DatasetWriter(tmp_path / "d").sequence("s", meta)
        seq.write_image(0, np.zeros((2, 4, 3), np.uint8))
        seq.finish(t_sec=np.zeros(1))
        (tmp_path / "scans").rename(seq.root / "scans")
        bag = export_rosbag(Sequence.open(seq.root), tmp_path / "s.bag")
        args = [
            "--bag",
            str(bag),
            "--lidar-topic",
            LIDAR_TOPIC,
            "--no-loops",
            "--refine-rounds",
            "0",
        ]
    result = runner.invoke(
        app, ["map", "from-scans", *args, "--max-range", "60", "--out", str(tmp_path / "ds")]
    )
    assert result.exit_code == 0, result.output
    assert len(read_tum(tmp_path / "ds" / "map" / "lidar_poses.tum")) == 12
    result = runner.invoke(app, ["map", "from-scans", "--out", str(tmp_path / "x")])
    assert result.exit_code == 2


def test_gt_from_lidar_recovers_the_camera_trajectory(tmp_path):
    from i3dslam.dataset import CameraMeta, DatasetWriter, Sequence, SequenceMeta
    from i3dslam.geometry import invert_pose, transform_points
    from i3dslam.io.lidar_gt import gt_from_lidar
    from i3dslam.io.pointcloud import voxelize_chunks

    mapping = drive(n=30)
    chunks = (
        transform_points(T, p[:, :3].astype(np.float64))
        for T, (_, p) in zip(mapping.T_world_cam, scans_of(mapping))
    )
    map_points, _ = voxelize_chunks(chunks, 0.1, tmp_path)
    traversal = drive(n=20)
    traversal.T_world_cam[:, 1, 3] += 1.0  # a metre to the side of the mapping drive
    R_lidar_cam = np.array([[0.0, 0, 1], [-1, 0, 0], [0, -1, 0]])  # COLMAP camera on the LiDAR
    T_lidar_cam = make_pose(R_lidar_cam, [0.1, 0.0, 0.3])
    t_frames = np.arange(0.05, 1.85, 0.2)
    meta = SequenceMeta(world="w", condition="c", camera=CameraMeta(width=4, height=2, rate_hz=5))
    writer = DatasetWriter(tmp_path / "ds").sequence("walk", meta)
    for i in range(len(t_frames)):
        writer.write_image(i, np.zeros((2, 4, 3), np.uint8))
    writer.finish(t_sec=t_frames)
    T_guess = traversal.T_world_cam[0] @ make_pose(
        Rotation.from_euler("z", 2, degrees=True).as_matrix(), [0.3, -0.2, 0.05]
    )
    traj = gt_from_lidar(
        Sequence.open(writer.root),
        scans_of(traversal, seed=1),
        map_points,
        invert_pose(T_lidar_cam),
        T_guess,
    )
    from i3dslam.io.rosbag import interpolate_poses

    T_true = interpolate_poses(traversal.t_sec, traversal.T_world_cam, t_frames) @ T_lidar_cam
    err_m = np.linalg.norm(traj.T_world_cam[:, :3, 3] - T_true[:, :3, 3], axis=1)
    assert np.sqrt(np.mean(err_m**2)) <= 0.05, err_m
    seq = Sequence.open(writer.root)
    assert seq.poses_gt is not None and np.allclose(
        seq.poses_gt.T_world_cam, traj.T_world_cam, atol=1e-6
    )


def test_cli_gt_from_lidar_bad_input(tmp_path):
    from i3dslam.dataset import CameraMeta, DatasetWriter, SequenceMeta

    meta = SequenceMeta(world="w", condition="c", camera=CameraMeta(width=4, height=2, rate_hz=5))
    writer = DatasetWriter(tmp_path / "ds").sequence("walk", meta)
    writer.write_image(0, np.zeros((2, 4, 3), np.uint8))
    writer.finish(t_sec=np.zeros(1))
    (tmp_path / "T.txt").write_text("1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n")
    eye = str(tmp_path / "T.txt")
    args = [
        "gt",
        "from-lidar",
        str(tmp_path / "ds"),
        "walk",
        "--extrinsic",
        eye,
        "--initial-pose",
        eye,
    ]
    result = runner.invoke(app, args)
    assert result.exit_code == 1 and "Traceback" not in result.output
    assert "walk/scans/timestamps.txt: timestamps file not found" in result.output
