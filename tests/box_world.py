"""A rendered box world for VO tests: a 30 m room with boxes, textured by world position."""

import numpy as np
import open3d as o3d

from i3dslam.geometry import R_world_cam_from_yaw_pitch_roll, equirect_bearing_grid, make_pose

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
