"""Camera and mapping traversals, and the per-traversal layouts of cars and people."""

from __future__ import annotations

import numpy as np
import pytest

from i3dslam.geometry import R_world_cam_from_yaw_pitch_roll, yaw_of_R_world_cam
from i3dslam.sim.dynamics import dynamic_objects_mesh
from i3dslam.sim.materials import Material
from i3dslam.sim.trajectory import _R_world_cam, camera_trajectory, mapping_trajectory
from i3dslam.sim.world import DynamicSlot, World
from i3dslam.sim.worlds import build_world
from i3dslam.sim.worlds.routes import Route

WALK = dict(
    rate_hz=10.0,
    speed_mps=1.2,
    eye_height_m=1.6,
    roll_pitch_jitter_deg=2.0,
    casual_yaw_deg=15.0,
    lateral_offset_m=1.0,
)


@pytest.fixture(scope="module")
def campus() -> World:
    return build_world("campus", 0, 40.0)


@pytest.fixture(scope="module")
def street() -> World:
    """An open straight route along +x with one car and one person slot."""
    x = np.arange(0.0, 30.01, 0.5)
    slots = [
        DynamicSlot(np.array([5.0, -8.0, 0.0]), 0.0, "car"),
        DynamicSlot(np.array([9.0, 3.0, 0.0]), 0.0, "person"),
    ]
    empty = build_world("campus", 0, 10.0).static_mesh
    return World(
        "street", 0, empty, np.column_stack([x, 0 * x, 0 * x]), False, 2.0, np.zeros((0, 3)), slots
    )


def test_vectorized_rotation_matches_geometry():
    rng = np.random.default_rng(0)
    ang = rng.uniform(-1.0, 1.0, (5, 3))
    R = _R_world_cam(ang[:, 0], ang[:, 1], ang[:, 2])
    for k in range(5):
        assert np.allclose(R[k], R_world_cam_from_yaw_pitch_roll(*ang[k]), atol=1e-12)


def test_camera_walk_properties(street):
    traj = camera_trajectory(street, reverse=False, seed=1, **WALK)
    assert traj.t_sec[0] == 0.0 and np.allclose(np.diff(traj.t_sec), 0.1)
    xyz = traj.positions_xyz
    speed = np.linalg.norm(np.diff(xyz[:, :2], axis=0), axis=1) * 10.0
    assert 1.0 < speed.mean() < 1.4 and speed.max() < 1.6
    assert xyz[0, 0] < 0.5 and xyz[-1, 0] > 29.0  # walks the whole open route forwards
    assert np.abs(xyz[:, 1]).max() <= 1.0 + 1e-9  # lateral offset bound
    assert np.abs(xyz[:, 2] - 1.6).max() < 0.02  # eye height plus bob
    R = traj.T_world_cam[:, :3, :3]
    up_cam = -R[:, :, 1]  # image up in the world
    tilt_deg = np.degrees(np.arccos(np.clip(up_cam[:, 2], -1, 1)))
    assert tilt_deg.max() < 2.0 * 2.9 * np.sqrt(2) and tilt_deg.std() > 0.3
    yaw_deg = np.degrees([yaw_of_R_world_cam(r) for r in R])
    assert np.abs(yaw_deg).max() <= 15.0 + 0.5 and np.abs(yaw_deg).max() > 3.0
    steps = np.linalg.norm(np.diff(R, axis=0), axis=(1, 2))
    assert steps.max() < 0.06  # smooth, not white: < ~2.4 degrees per frame


def test_reverse_and_determinism(street, campus):
    fwd = camera_trajectory(street, reverse=False, seed=2, **WALK)
    back = camera_trajectory(street, reverse=True, seed=2, **WALK)
    assert back.positions_xyz[0, 0] > 29.0 and back.positions_xyz[-1, 0] < 1.0
    again = camera_trajectory(street, reverse=False, seed=2, **WALK)
    assert np.array_equal(fwd.T_world_cam, again.T_world_cam)
    other = camera_trajectory(street, reverse=False, seed=3, **WALK)
    assert not np.allclose(fwd.T_world_cam[:20], other.T_world_cam[:20])

    def signed_area(xy):
        return 0.5 * np.sum(xy[:, 0] * np.roll(xy[:, 1], -1) - np.roll(xy[:, 0], -1) * xy[:, 1])

    loop = camera_trajectory(campus, reverse=False, seed=0, **WALK)
    rev = camera_trajectory(campus, reverse=True, seed=0, **WALK)
    assert signed_area(loop.positions_xyz[:, :2]) * signed_area(rev.positions_xyz[:, :2]) < 0
    # One full loop: it ends close to where it started and stays on the path.
    assert np.linalg.norm(loop.positions_xyz[-1, :2] - loop.positions_xyz[0, :2]) < 2.5
    assert abs(loop.path_length_m() - campus.route_length_m()) < 0.15 * campus.route_length_m()
    d = Route(campus.route_xyz, True).distance_xy(rev.positions_xyz[:, :2])
    assert d.max() <= min(WALK["lateral_offset_m"], campus.walk_half_width_m) + 0.05
    short = camera_trajectory(campus, reverse=False, seed=0, max_frames=7, **WALK)
    assert len(short) == 7 and np.allclose(short.T_world_cam, loop.T_world_cam[:7])


def test_mapping_trajectory(street, campus):
    traj = mapping_trajectory(street, mount_height_m=1.8, spacing_m=1.0, seed=0)
    assert len(traj) == 31
    step = np.linalg.norm(np.diff(traj.positions_xyz, axis=0), axis=1)
    assert np.allclose(step, 1.0, atol=0.05)
    R = traj.T_world_cam[:, :3, :3]
    assert np.allclose(R[:, :, 2], [0.0, 0.0, 1.0])  # level: lidar z is world up
    assert np.all(R[:, 0, 0] > 0.99)  # lidar x points along the walking direction
    assert np.allclose(traj.positions_xyz[:, 2], 1.8)
    loop = mapping_trajectory(campus, mount_height_m=1.8, spacing_m=2.0, seed=0)
    assert len(loop) == int(np.ceil(campus.route_length_m() / 2.0))
    assert np.all(np.diff(loop.t_sec) > 0)


def test_dynamic_layouts(street, campus):
    a = dynamic_objects_mesh(campus, seed=0)
    b = dynamic_objects_mesh(campus, seed=0)
    c = dynamic_objects_mesh(campus, seed=1)
    assert np.array_equal(a.vertices, b.vertices)
    assert a.vertices.shape != c.vertices.shape or not np.array_equal(a.vertices, c.vertices)
    assert a.object_ids.min() >= 1_000_000
    assert dynamic_objects_mesh(street, seed=0, occupancy=0.0).n_triangles == 0
    full = dynamic_objects_mesh(street, seed=0, occupancy=1.0)
    mats = set(np.unique(full.material_ids).tolist())
    assert {
        Material.CAR_PAINT,
        Material.CAR_GLASS,
        Material.TYRE,
        Material.PERSON_CLOTH,
        Material.PERSON_SKIN,
    } <= mats
    assert len(np.unique(full.object_ids)) == 2
    # Objects move a little between layouts but stay near their slot.
    shifted = dynamic_objects_mesh(street, seed=5, occupancy=1.0)
    assert not np.allclose(full.vertices.mean(0), shifted.vertices.mean(0))
    assert np.abs(full.vertices.mean(0) - shifted.vertices.mean(0)).max() < 1.0
