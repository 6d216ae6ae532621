"""VisualOdometry end to end on a tiny rendered box world: tracking, loss, re-initialization."""

import numpy as np
import open3d as o3d
import pytest

from i3dslam.geometry import (
    R_world_cam_from_yaw_pitch_roll,
    Trajectory,
    equirect_bearing_grid,
    make_pose,
)
from i3dslam.vo.config import VOConfig
from i3dslam.vo.results import TrackingStatus, write_vo_results
from i3dslam.vo.visual_odometry import get_visual_odometry

W, H = 384, 192


def box_world(seed=0):
    """A 30 m room with boxes, as a raycasting scene."""
    rng = np.random.default_rng(seed)
    mesh = o3d.geometry.TriangleMesh()
    boxes = [
        ([-15, -15, -0.5], [15, 15, 0]),
        ([-15, 15, 0], [15, 15.5, 6]),
        ([-15, -15.5, 0], [15, -15, 6]),
        ([15, -15, 0], [15.5, 15, 6]),
        ([-15.5, -15, 0], [-15, 15, 6]),
    ]
    for _ in range(20):
        c = rng.uniform(-12, 12, 2)
        if np.hypot(*c) < 4:
            continue
        boxes.append(([c[0], c[1], 0], [c[0] + 1.5, c[1] + 1.5, rng.uniform(1, 4)]))
    for lo, hi in boxes:
        box = o3d.geometry.TriangleMesh.create_box(*np.subtract(hi, lo))
        mesh += box.translate(lo)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    return scene


def render(scene, T_world_cam):
    """``[H, W, 3]`` uint8: a band-limited procedural texture by world position."""
    d = equirect_bearing_grid(W, H).reshape(-1, 3) @ T_world_cam[:3, :3].T
    o = np.broadcast_to(T_world_cam[:3, 3], d.shape)
    t = scene.cast_rays(o3d.core.Tensor(np.hstack([o, d]).astype(np.float32)))["t_hit"].numpy()
    p = o + d * np.where(np.isfinite(t), t, 0.0)[:, None]
    rng = np.random.default_rng(7)
    freqs = rng.normal(0, 2.5, (24, 3))  # cycles per metre
    phases = rng.uniform(0, 2 * np.pi, 24)
    val = np.sin(p @ freqs.T * 2 * np.pi + phases).sum(axis=1) / 5.0
    img = np.where(np.isfinite(t), 128 + 100 * np.tanh(val), 210.0)
    return np.repeat(img.reshape(H, W, 1), 3, axis=2).astype(np.uint8)


def walk(n, step_m=0.15):
    """Camera poses ``T_world_cam`` ``[n, 4, 4]`` along a gentle arc."""
    poses = []
    for k in range(n):
        a = k * step_m / 8.0
        R = R_world_cam_from_yaw_pitch_roll(a + np.pi / 2 + 0.2, 0.01 * np.sin(k), 0.0)
        poses.append(make_pose(R, [8 * np.cos(a) - 8, 8 * np.sin(a), 1.6]))
    return np.array(poses)


@pytest.fixture(scope="module")
def sequence():
    scene = box_world()
    T_world_cam = walk(24)
    return [render(scene, T) for T in T_world_cam], T_world_cam


def small_config():
    # The defaults, adapted to 384 px wide frames by get_visual_odometry.
    return VOConfig()


def test_tracks_a_rendered_walk_with_bounded_error(sequence, tmp_path):
    images, T_world_cam = sequence
    vo = get_visual_odometry(small_config(), W, H)
    results = [vo.track(img, 0.1 * k) for k, img in enumerate(images)]
    assert results[-1].status is TrackingStatus.TRACKING
    assert all(r.segment_id == 0 for r in results if r.status is TrackingStatus.TRACKING)
    est = vo.trajectory(0).to_evo()
    from evo.core import sync

    ref, est = sync.associate_trajectories(
        Trajectory(0.1 * np.arange(24), T_world_cam).to_evo(), est
    )
    est.align(ref, correct_scale=True)
    err = np.linalg.norm(est.positions_xyz - ref.positions_xyz, axis=1)
    assert len(err) >= 18 and err.max() < 0.05 * ref.path_length
    kfs = vo.keyframes
    assert kfs[0].new_segment and kfs[1].T_prev_cur is not None
    assert kfs[-1].cov_prev_cur.shape == (6, 6)
    write_vo_results(tmp_path, kfs)
    assert len((tmp_path / "vo.tum").read_text().splitlines()) == len(kfs)


def test_black_frames_are_skipped_and_blank_ones_lose_tracking(sequence):
    images, _ = sequence
    black, white = np.zeros_like(images[0]), np.full_like(images[0], 200)
    frames = images[:10] + [black] * 3 + images[12:16] + [white] + images[17:]
    vo = get_visual_odometry(small_config(), W, H)
    results = [vo.track(img, 0.1 * k) for k, img in enumerate(frames)]
    skipped = [r for r in results if r.status is TrackingStatus.SKIPPED]
    assert [r.frame_index for r in skipped] == [10, 11, 12]
    assert all(r.T_vo_cam is None and "black" in r.lost_reason for r in skipped)
    lost = [r for r in results if r.status is TrackingStatus.LOST]
    assert [r.frame_index for r in lost] == [17] and "blank" in lost[0].lost_reason
    assert results[-1].status is TrackingStatus.TRACKING and results[-1].segment_id == 1
    assert [k.segment_id for k in vo.keyframes if k.new_segment] == [0, 1]
    assert vo.frame_check.summary()["black"] == 3
