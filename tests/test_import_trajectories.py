"""Trajectories as other tools write them: evo, kiss-icp, ORB-SLAM3 (numpy text), EuRoC
nanosecond times, CSV headers, CRLF, duplicated lines -> ``read_tum`` / ``read_kitti``."""

import numpy as np
import pytest
from evo.core.trajectory import PoseTrajectory3D
from evo.tools import file_interface
from helpers import toy_trajectory
from kiss_icp.pipeline import OdometryPipeline

from i3dslam.errors import DataError
from i3dslam.geometry import read_kitti, read_tum, tum_rows_from_poses

T0_SEC = 1403636579.763555  # a EuRoC MH_01 time: Unix seconds


@pytest.fixture
def traj():
    traj = toy_trajectory(20, seed=3)
    traj.t_sec = traj.t_sec + T0_SEC
    return traj


def tum_rows(traj):
    return np.c_[traj.t_sec, tum_rows_from_poses(traj.T_world_cam)]


def same_traj(a, b, atol_m=1e-6, atol_sec=1e-6):
    return (
        len(a) == len(b)
        and np.allclose(a.t_sec, b.t_sec, rtol=0, atol=atol_sec)
        and np.allclose(a.T_world_cam, b.T_world_cam, atol=atol_m)
    )


def test_evo_written_tum(tmp_path, traj):
    rows = tum_rows(traj)
    evo_traj = PoseTrajectory3D(
        positions_xyz=rows[:, 1:4],
        orientations_quat_wxyz=rows[:, [7, 4, 5, 6]],
        timestamps=rows[:, 0],
    )
    path = tmp_path / "evo.tum"
    file_interface.write_tum_trajectory_file(str(path), evo_traj)
    assert same_traj(read_tum(path), traj, atol_m=1e-9)


def test_kiss_icp_written_tum_and_kitti(tmp_path, traj):
    stem = str(tmp_path / "seq_poses")
    OdometryPipeline.save_poses_tum_format(stem, traj.T_world_cam, traj.t_sec)
    OdometryPipeline.save_poses_kitti_format(stem, traj.T_world_cam)
    # kiss-icp writes TUM with 4 decimals: 0.1 ms and 0.1 mm, quaternions not quite unit
    assert same_traj(read_tum(tmp_path / "seq_poses_tum.txt"), traj, atol_m=2e-3, atol_sec=1e-4)
    assert np.allclose(read_kitti(tmp_path / "seq_poses_kitti.txt"), traj.T_world_cam, atol=1e-9)


def test_orb_slam3_euroc_nanoseconds_are_converted(tmp_path, traj, caplog):
    # ORB-SLAM3's SaveTrajectoryEuRoC: fixed, 1e9 * t with 6 decimals, then 9 decimals
    rows = tum_rows(traj)
    rows[:, 0] = np.round(rows[:, 0] * 1e9)
    path = tmp_path / "CameraTrajectory.txt"
    np.savetxt(path, rows, fmt=["%.6f"] + ["%.9f"] * 7)
    assert same_traj(read_tum(path), traj, atol_sec=1e-6)
    assert "nanoseconds" in caplog.text


def test_csv_header_crlf_bom_and_trailing_spaces(tmp_path, traj):
    path = tmp_path / "traj.csv"
    with open(path, "w", encoding="utf-8-sig", newline="\r\n") as f:
        f.write("timestamp,tx,ty,tz,qx,qy,qz,qw\n")
        np.savetxt(f, tum_rows(traj), fmt="%.9f", delimiter=",", newline=" \t\n")
    assert path.read_bytes().startswith(b"\xef\xbb\xbf") and b"\r\n" in path.read_bytes()
    assert same_traj(read_tum(path), traj)


def test_exact_duplicate_lines_dropped_other_pose_refused(tmp_path, traj, caplog):
    rows = tum_rows(traj)
    path = tmp_path / "dup.tum"
    np.savetxt(path, np.insert(rows, 5, rows[4], axis=0), fmt="%.9f")
    assert same_traj(read_tum(path), traj)
    assert "1 lines repeat" in caplog.text
    moved = rows[4].copy()
    moved[1] += 0.5
    np.savetxt(path, np.insert(rows, 5, moved, axis=0), fmt="%.9f")
    with pytest.raises(DataError, match=r"dup.tum:6: .*repeats line 5 with another pose"):
        read_tum(path)


def test_column_names_only_before_the_first_row(tmp_path, traj):
    path = tmp_path / "late_names.tum"
    lines = [" ".join(f"{x:.9f}" for x in r) for r in tum_rows(traj)]
    path.write_text("\n".join([*lines[:3], "t x y z qx qy qz qw", *lines[3:]]) + "\n")
    with pytest.raises(DataError, match="late_names.tum:4: non-numeric"):
        read_tum(path)


def test_euroc_ground_truth_csv_names_the_converter(tmp_path, traj):
    # state_groundtruth_estimate0/data.csv: t_ns, p xyz, q wxyz, v xyz, bias_w xyz, bias_a xyz
    rows = tum_rows(traj)
    euroc = np.c_[
        np.round(rows[:, 0] * 1e9), rows[:, 1:4], rows[:, [7, 4, 5, 6]], np.zeros((20, 9))
    ]
    path = tmp_path / "data.csv"
    with open(path, "w") as f:
        f.write("#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [] ...\n")
        np.savetxt(f, euroc, fmt="%.9g", delimiter=",")
    with pytest.raises(
        DataError, match=r"data.csv:2: expected 8 numbers .* found 17 .*evo_traj euroc"
    ):
        read_tum(path)
