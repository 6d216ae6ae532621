import numpy as np
import pycolmap
import pytest
from helpers import random_poses, toy_trajectory

from i3dslam.errors import DataError
from i3dslam.geometry import (
    R_world_cam_from_yaw_pitch_roll,
    Trajectory,
    bearing_to_pixel,
    equirect_bearing_grid,
    invert_pose,
    latitude_mask,
    pixel_index,
    pixel_to_bearing,
    read_kitti,
    read_tum,
    transform_points,
    write_kitti,
    write_tum,
    yaw_of_R_world_cam,
)

W, H = 512, 256


def random_bearings(n, seed=0):
    b = np.random.default_rng(seed).normal(size=(n, 3))
    return b / np.linalg.norm(b, axis=1, keepdims=True)


def test_pixel_bearing_round_trip():
    b = random_bearings(2000)
    assert np.allclose(pixel_to_bearing(bearing_to_pixel(b, W, H), W, H), b, atol=1e-12)


def test_convention_matches_pycolmap_equirectangular():
    cam = pycolmap.Camera(model="EQUIRECTANGULAR", width=W, height=H, params=[W, H])
    b = random_bearings(2000, seed=1)
    ours = bearing_to_pixel(b, W, H)
    theirs = cam.img_from_cam(b)
    du = np.abs(ours[:, 0] - theirs[:, 0])
    du = np.minimum(du, W - du)  # the seam u = 0 = W
    assert du.max() < 1e-9 and np.abs(ours[:, 1] - theirs[:, 1]).max() < 1e-9


def test_named_directions():
    ahead, right, up = bearing_to_pixel(np.array([[0, 0, 1.0], [1.0, 0, 0], [0, -1.0, 0]]), W, H)
    assert np.allclose(ahead, [W / 2, H / 2])
    assert np.allclose(right, [3 * W / 4, H / 2])
    assert np.isclose(up[1], 0.0)


def test_bearing_grid_centres_and_pixel_index():
    grid = equirect_bearing_grid(W, H)
    assert grid.shape == (H, W, 3)
    assert np.allclose(np.linalg.norm(grid, axis=-1), 1.0)
    row, col = pixel_index(grid, W, H)
    assert np.array_equal(row, np.repeat(np.arange(H)[:, None], W, 1))
    assert np.array_equal(col, np.repeat(np.arange(W)[None], H, 0))


def test_latitude_mask():
    mask = latitude_mask(W, H, 60.0)
    assert mask.shape == (H, W)
    assert not mask[0].any() and mask[H // 2].all()
    assert abs(mask[:, 0].mean() - 120 / 180) < 2 / H


def test_pose_inverse_and_transform():
    T = random_poses(5)
    assert np.allclose(np.einsum("nij,njk->nik", T, invert_pose(T)), np.eye(4), atol=1e-12)
    p = np.random.default_rng(0).normal(size=(10, 3))
    assert np.allclose(transform_points(invert_pose(T[0]), transform_points(T[0], p)), p)


def test_yaw_pitch_roll():
    R = R_world_cam_from_yaw_pitch_roll(0.0, 0.0, 0.0)
    assert np.allclose(R[:, 2], [1, 0, 0]) and np.allclose(R[:, 1], [0, 0, -1])
    R = R_world_cam_from_yaw_pitch_roll(0.7, 0.2, 0.1)
    assert np.isclose(yaw_of_R_world_cam(R), 0.7)
    assert np.isclose(np.arcsin(R[2, 2]), 0.2)  # optical axis pitched up
    assert np.allclose(R.T @ R, np.eye(3))


def test_tum_round_trip_and_evo(tmp_path):
    traj = toy_trajectory(30)
    back = read_tum(write_tum(tmp_path / "t.tum", traj))
    assert np.allclose(back.t_sec, traj.t_sec)
    assert np.allclose(back.T_world_cam, traj.T_world_cam, atol=1e-8)
    from evo.tools import file_interface

    evo_traj = file_interface.read_tum_trajectory_file(str(tmp_path / "t.tum"))
    assert np.allclose(evo_traj.positions_xyz, traj.positions_xyz)
    assert np.allclose(traj.to_evo().poses_se3, evo_traj.poses_se3, atol=1e-8)


def test_kitti_round_trip(tmp_path):
    T = random_poses(7)
    assert np.allclose(read_kitti(write_kitti(tmp_path / "k.txt", T)), T, atol=1e-8)


@pytest.mark.parametrize(
    "content, line, what",
    [
        ("0 0 0 0 0 0 0 1\n1 0 0 0 0 0 0\n", 2, "expected 8 numbers"),
        ("# header\n0 0 0 0 0 0 0 1\n1 0 0 x 0 0 0 1\n", 3, "non-numeric"),
        ("0 0 0 0 0 0 0 1\n0 1 0 0 0 0 0 1\n", 2, "does not increase"),
        ("0 0 0 0 0 0 0 2\n", 1, "quaternion norm"),
        ("0 0 0 nan 0 0 0 1\n", 1, "non-finite"),
    ],
)
def test_bad_tum_lines_name_the_line(tmp_path, content, line, what):
    path = tmp_path / "bad.tum"
    path.write_text(content)
    with pytest.raises(DataError, match=f"bad.tum:{line}: .*{what}"):
        read_tum(path)


def test_empty_and_missing_tum(tmp_path):
    (tmp_path / "empty.tum").write_text("# nothing\n")
    with pytest.raises(DataError, match="no poses"):
        read_tum(tmp_path / "empty.tum")
    with pytest.raises(DataError, match="not found"):
        read_tum(tmp_path / "missing.tum")


def test_trajectory_length():
    T = np.tile(np.eye(4), (3, 1, 1))
    T[:, 0, 3] = [0, 3, 7]
    assert Trajectory(np.arange(3), T).path_length_m() == pytest.approx(7.0)
