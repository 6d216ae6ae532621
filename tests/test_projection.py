"""Range projections against analytic scenes, and the viewpoint perturbations."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from i3dslam.geometry import (
    R_world_cam_from_yaw_pitch_roll,
    bearing_to_pixel,
    equirect_bearing_grid,
    invert_pose,
    make_pose,
    pixel_to_bearing,
    transform_points,
    yaw_of_R_world_cam,
)
from i3dslam.projection import (
    MapProjector,
    perturbed_poses,
    range_projection,
    roll_equirect,
    translated,
    yaw_rotated,
)

ROOM_LO = np.array([-10.0, -6.0, -3.0])
ROOM_HI = np.array([10.0, 6.0, 3.0])


def range_to_room_walls(origin: np.ndarray, dirs_world: np.ndarray) -> np.ndarray:
    """Distance along unit ``dirs_world`` ``[..., 3]`` from ``origin`` inside the room."""
    with np.errstate(divide="ignore"):
        t = np.where(
            dirs_world > 0, (ROOM_HI - origin) / dirs_world, (ROOM_LO - origin) / dirs_world
        )
    return np.where(dirs_world != 0, t, np.inf).min(axis=-1)


def room_wall_points(spacing_m: float, rng: np.random.Generator) -> np.ndarray:
    """Random points ``[N, 3]`` on the six room faces, about one per ``spacing_m`` squared."""
    size = ROOM_HI - ROOM_LO
    faces = []
    for axis in range(3):
        u, v = [a for a in range(3) if a != axis]
        n = int(size[u] * size[v] / spacing_m**2)
        for bound in (ROOM_LO[axis], ROOM_HI[axis]):
            p = np.empty((n, 3))
            p[:, axis] = bound
            p[:, u] = rng.uniform(ROOM_LO[u], ROOM_HI[u], n)
            p[:, v] = rng.uniform(ROOM_LO[v], ROOM_HI[v], n)
            faces.append(p)
    return np.concatenate(faces).astype(np.float32)


def level_pose(yaw_rad: float, t: tuple[float, float, float]) -> np.ndarray:
    return make_pose(R_world_cam_from_yaw_pitch_roll(yaw_rad, 0.0, 0.0), np.asarray(t))


@pytest.mark.parametrize("height,width", [(64, 64), (32, 128), (512, 1024)])
def test_pixel_centre_points_give_analytic_wall_distance(height, width):
    # One wall point per pixel, on the pixel centre's bearing: the image is the analytic range.
    T_world_cam = make_pose(
        R_world_cam_from_yaw_pitch_roll(0.5, 0.1, -0.05), np.array([1.0, 0.5, 0.3])
    )
    dirs_world = equirect_bearing_grid(width, height) @ T_world_cam[:3, :3].T
    range_m = range_to_room_walls(T_world_cam[:3, 3], dirs_world)
    points_world = T_world_cam[:3, 3] + dirs_world * range_m[..., None]
    image = range_projection(points_world.reshape(-1, 3), T_world_cam, 50.0, height, width)
    assert image.shape == (height, width) and image.dtype == np.float32
    np.testing.assert_allclose(image, range_m, rtol=1e-6)


def test_dense_room_straight_ahead_and_pixel_bounds():
    # Level camera 9 m from the +x wall, looking at it: column W/2 starts at straight ahead.
    T_world_cam = level_pose(0.0, (1.0, 0.0, 0.0))
    points_world = room_wall_points(0.05, np.random.default_rng(0))
    image = range_projection(points_world, T_world_cam, 30.0, 64, 64)
    # Closed room, dense walls: every pixel is hit, except tiny ones near the poles.
    assert (image[8:-8] > 0).all()
    # Pixels (31, 32) and (32, 32) touch the straight-ahead bearing: nearest point ~9 m.
    assert image[31, 32] == pytest.approx(9.0, abs=0.05)
    assert image[32, 32] == pytest.approx(9.0, abs=0.05)
    # Every pixel holds a value between the analytic min and centre range over its footprint.
    sub = np.linspace(0.0, 1.0, 9)
    rows, cols = np.meshgrid(np.arange(64), np.arange(64), indexing="ij")
    uu = cols[..., None, None] + sub[None, None, None, :]
    vv = rows[..., None, None] + sub[None, None, :, None]
    uu, vv = np.broadcast_arrays(uu, vv)
    dirs_world = pixel_to_bearing(np.stack([uu, vv], -1), 64, 64) @ T_world_cam[:3, :3].T
    sub_range = range_to_room_walls(T_world_cam[:3, 3], dirs_world)  # [64, 64, 9, 9]
    hit = image > 0
    assert (image[hit] >= sub_range.min(axis=(2, 3))[hit] - 0.05).all()
    assert (image[hit] <= sub_range[:, :, 4, 4][hit] + 0.05).all()


def test_nearest_return_wins_empty_is_zero_and_max_range():
    T_world_cam = level_pose(0.0, (0.0, 0.0, 0.0))
    ahead_world = T_world_cam[:3, :3] @ pixel_to_bearing(np.array([10.5, 20.5]), 64, 64)
    other_world = T_world_cam[:3, :3] @ pixel_to_bearing(np.array([40.5, 30.5]), 64, 64)
    points_world = np.stack(
        [ahead_world * 7.0, ahead_world * 5.0, ahead_world * 6.0, other_world * 40.0]
    )
    image = range_projection(points_world, T_world_cam, 30.0, 64, 64)
    assert image[20, 10] == pytest.approx(5.0)
    assert np.count_nonzero(image) == 1  # the 40 m point is beyond max range
    image = range_projection(points_world, T_world_cam, 50.0, 64, 64)
    assert image[30, 40] == pytest.approx(40.0) and np.count_nonzero(image) == 2
    assert not range_projection(np.zeros((0, 3)), T_world_cam).any()


def test_agrees_with_geometry_bearing_to_pixel():
    rng = np.random.default_rng(3)
    T_world_cam = make_pose(Rotation.random(random_state=4).as_matrix(), np.array([5.0, -2.0, 1.0]))
    points_world = rng.uniform(-20, 20, size=(3000, 3)) + T_world_cam[:3, 3]
    height, width = 32, 128
    points_cam = transform_points(invert_pose(T_world_cam), points_world)
    uv = bearing_to_pixel(points_cam, width, height)
    range_m = np.linalg.norm(points_cam, axis=1)
    expected = np.zeros((height, width))
    for (u, v), r in zip(uv, range_m, strict=True):
        if r <= 25.0:
            i, j = min(int(v), height - 1), int(u)
            expected[i, j] = r if expected[i, j] == 0 else min(expected[i, j], r)
    image = range_projection(points_world, T_world_cam, 25.0, height, width)
    np.testing.assert_allclose(image, expected, rtol=1e-6)


@pytest.mark.parametrize("shift_px", [5, -17, 64])
def test_yaw_rotation_is_a_column_shift(shift_px):
    height, width = 64, 128
    points_world = room_wall_points(0.1, np.random.default_rng(1))
    T_world_cam = level_pose(0.7, (2.0, -1.0, 0.5))
    yaw_rad = shift_px * 2.0 * np.pi / width
    image = range_projection(points_world, T_world_cam, 30.0, height, width)
    rotated = range_projection(points_world, yaw_rotated(T_world_cam, yaw_rad), 30.0, height, width)
    rolled = roll_equirect(image, yaw_rad)
    # Points lying exactly on a column border may fall either way after the rotation.
    assert np.mean(np.isclose(rotated, rolled, rtol=1e-5)) > 0.999
    # Channel-last [H, W, C] images roll along their columns too; [C, H, W] with col_axis=-1.
    rgb = np.stack([image, 2 * image, 3 * image], axis=-1)
    np.testing.assert_array_equal(roll_equirect(rgb, yaw_rad)[..., 1], 2 * rolled)
    chw = np.moveaxis(rgb, -1, 0)
    np.testing.assert_array_equal(roll_equirect(chw, yaw_rad, col_axis=-1)[2], 3 * rolled)


def test_map_projector_matches_range_projection():
    rng = np.random.default_rng(5)
    points_world = np.concatenate(
        [rng.uniform(0, 200, (100_000, 2)), rng.uniform(0, 10, (100_000, 1))], axis=1
    ).astype(np.float32)
    projector = MapProjector(points_world, cell_size_m=7.0)
    for k, t in enumerate(
        [(100.0, 100.0, 1.6), (3.0, 197.0, 1.6), (-20.0, 50.0, 1.0), (-500.0, 0, 0)]
    ):
        T_world_cam = level_pose(0.3 * k, t)
        np.testing.assert_array_equal(
            projector.project(T_world_cam, 25.0, 32, 64),
            range_projection(points_world, T_world_cam, 25.0, 32, 64),
        )
    assert not MapProjector(np.zeros((0, 3))).project(level_pose(0.0, (0, 0, 0))).any()


def test_perturbed_poses():
    T_world_cam = make_pose(
        R_world_cam_from_yaw_pitch_roll(0.2, 0.05, 0.0), np.array([3.0, 4.0, 1.6])
    )
    poses = perturbed_poses(T_world_cam, [0.0, 90.0, 180.0], 2.0, np.random.default_rng(0), 200)
    assert poses.shape == (200, 4, 4)
    offsets = poses[:, :3, 3] - T_world_cam[:3, 3]
    assert np.abs(offsets[:, 2]).max() == 0.0
    assert np.linalg.norm(offsets, axis=1).max() <= 2.0
    yaw_deg = np.degrees([yaw_of_R_world_cam(T[:3, :3]) - 0.2 for T in poses])
    yaw_deg = (yaw_deg + 180.0) % 360.0 - 180.0
    assert set(np.round(np.abs(yaw_deg)).astype(int)) == {0, 90, 180}
    # Pitch is kept: the optical axis' height component is unchanged by a world-up rotation.
    np.testing.assert_allclose(poses[:, 2, 2], T_world_cam[2, 2], atol=1e-12)
    # The two perturbations commute; yaw keeps the centre.
    a = translated(yaw_rotated(T_world_cam, 0.7), [1.0, -2.0, 0.5])
    b = yaw_rotated(translated(T_world_cam, [1.0, -2.0, 0.5]), 0.7)
    np.testing.assert_allclose(a, b, atol=1e-12)
    np.testing.assert_array_equal(yaw_rotated(T_world_cam, 0.7)[:3, 3], T_world_cam[:3, 3])
