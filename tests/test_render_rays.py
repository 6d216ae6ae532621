"""Primary rays: skipping the sky never drops a ray that would hit, and rays are exact."""

from __future__ import annotations

import numpy as np
import open3d as o3d

from i3dslam.geometry import R_world_cam_from_yaw_pitch_roll, equirect_bearing_grid, make_pose
from i3dslam.sim.materials import Material
from i3dslam.sim.mesh import MeshBuilder
from i3dslam.sim.rays import PrimaryRays

W, H = 256, 128


def _town():
    """Ground, a tall tower, a thin pole, an overhang at 3 m and a distant low wall."""
    b = MeshBuilder()
    xs = np.linspace(-40.0, 40.0, 9)
    b.add_heightfield(xs, xs, np.zeros((9, 9)), Material.ASPHALT)
    b.add_box([12.0, 5.0, 15.0], [6.0, 6.0, 30.0], Material.FACADE_BRICK)
    b.add_cylinder([-3.0, 2.0, 0.0], 0.08, 7.0, Material.METAL_POLE, segments=6)
    b.add_box([0.0, -6.0, 3.0], [4.0, 4.0, 0.2], Material.ROOF)
    b.add_box([-35.0, 0.0, 1.0], [0.5, 60.0, 2.0], Material.CONCRETE)
    return b.build()


def _all_rays_t_hit(scene, T):
    bearings = equirect_bearing_grid(W, H).reshape(-1, 3)
    rays = np.empty((len(bearings), 6), np.float32)
    rays[:, :3] = T[:3, 3]
    rays[:, 3:] = bearings @ T[:3, :3].T
    return scene.cast_rays(o3d.core.Tensor.from_numpy(rays))["t_hit"].numpy()


def test_skipped_pixels_are_exactly_misses():
    mesh = _town()
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(mesh.to_open3d())
    bearings = np.ascontiguousarray(equirect_bearing_grid(W, H).reshape(-1, 3), np.float32)
    primary = PrimaryRays([mesh], bearings, W, H)
    rng = np.random.default_rng(0)
    # Open street, beside the tower, at the pole, under the slab, near the world's edge.
    centres = [[0.0, 0.0], [7.5, 5.0], [-3.0, 2.1], [0.0, -6.0], [30.0, -30.0]]
    skipped = {k: [] for k in range(len(centres))}
    for k in range(40):
        xy = np.asarray(centres[k % len(centres)]) + rng.uniform(-1.0, 1.0, 2)
        R = R_world_cam_from_yaw_pitch_roll(*rng.uniform([-np.pi, -0.2, -0.2], [np.pi, 0.2, 0.2]))
        T = make_pose(R, [*xy, rng.uniform(1.0, 2.5)])
        rays, pix = primary.cast_set(T)
        t_hit = _all_rays_t_hit(scene, T)
        cast = np.zeros(W * H, bool)
        cast[pix] = True
        assert len(np.unique(pix)) == len(pix)
        assert np.isinf(t_hit[~cast]).all(), k  # nothing that hits was skipped
        np.testing.assert_allclose(rays[:, :3], np.broadcast_to(T[:3, 3], (len(pix), 3)), atol=1e-5)
        np.testing.assert_allclose(rays[:, 3:], bearings[pix] @ T[:3, :3].T, atol=1e-6)
        skipped[k % len(centres)].append((1.0 - cast.mean()) / np.isinf(t_hit).mean())
    assert np.mean(skipped[0] + skipped[4]) > 0.6  # in the open most of the sky is skipped


def test_camera_under_an_overhang_casts_everything_above():
    mesh = _town()
    bearings = np.ascontiguousarray(equirect_bearing_grid(W, H).reshape(-1, 3), np.float32)
    primary = PrimaryRays([mesh], bearings, W, H)
    T = make_pose(np.eye(3), [0.0, -6.0, 1.6])  # right below the roof slab at 3 m
    _, pix = primary.cast_set(T)
    rows = pix // W
    assert (rows < H // 8).any()  # the zenith is cast: the slab covers it
