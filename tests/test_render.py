"""Renderer and textures: exact ranges, determinism, shadows, mip pyramids, timing smoke."""

from __future__ import annotations

import numpy as np
import pytest

from i3dslam.geometry import (
    R_world_cam_from_yaw_pitch_roll,
    equirect_bearing_grid,
    invert_pose,
    make_pose,
    pixel_index,
    transform_points,
)
from i3dslam.sim.conditions import get_condition
from i3dslam.sim.materials import MATERIALS, Material
from i3dslam.sim.mesh import MeshBuilder
from i3dslam.sim.render import EquirectRenderer, sun_direction
from i3dslam.sim.textures import (
    N_LEVELS,
    TEXEL_SCALE,
    TEXTURE_NAMES,
    TextureAtlas,
    make_texture,
    mip_pyramid,
)

W, H = 128, 64
NO_LAMPS = np.zeros((0, 3))


def box_room(size=(8.0, 6.0, 3.0), center=(1.0, -2.0, 1.5)):
    b = MeshBuilder()
    b.add_box(np.asarray(center), np.asarray(size), Material.WALL_PAINT)
    return b.build(), np.asarray(size), np.asarray(center)


def test_box_room_ranges_at_pixel_centres():
    mesh, size, center = box_room()
    R = R_world_cam_from_yaw_pitch_roll(0.3, 0.1, -0.05)
    cam = center + np.array([1.5, -0.7, 0.2])
    renderer = EquirectRenderer(mesh, get_condition("indoor_day"), W, H, 0, NO_LAMPS)
    range_m = renderer.range_image(make_pose(R, cam))
    assert range_m.shape == (H, W) and range_m.dtype == np.float32
    d = equirect_bearing_grid(W, H) @ R.T  # world directions
    with np.errstate(divide="ignore"):
        to_wall = np.where(d > 0, center + size / 2 - cam, center - size / 2 - cam) / d
    expected = np.where(np.isfinite(to_wall) & (to_wall > 0), to_wall, np.inf).min(axis=-1)
    np.testing.assert_allclose(range_m, expected, rtol=1e-4, atol=1e-4)


def test_missed_rays_are_inf_and_dynamic_mesh_adds_geometry():
    b = MeshBuilder()
    b.add_box([5.0, 0.0, 0.0], [1.0, 1.0, 1.0], Material.CONCRETE)
    d = MeshBuilder(first_object_id=100)
    d.add_box([-5.0, 0.0, 0.0], [1.0, 1.0, 1.0], Material.CAR_PAINT)
    T = make_pose(R_world_cam_from_yaw_pitch_roll(0.0, 0.0, 0.0), np.zeros(3))
    cond = get_condition("overcast")
    static_only = EquirectRenderer(b.build(), cond, W, H, 0, NO_LAMPS).range_image(T)
    both = EquirectRenderer(b.build(), cond, W, H, 0, NO_LAMPS, dynamic_mesh=d.build())
    range_both = both.range_image(T)
    assert np.isinf(static_only).mean() > 0.8
    assert np.isfinite(range_both).sum() > np.isfinite(static_only).sum()
    ahead, behind = static_only[H // 2, W // 2], range_both[H // 2, 0]
    assert ahead == pytest.approx(4.5, rel=1e-2) and behind == pytest.approx(4.5, rel=1e-2)
    image = both.render(T, 0)  # both meshes shade (dynamic triangle ids are offset)
    assert image.shape == (H, W, 3)


def _street():
    b = MeshBuilder()
    xs = np.linspace(-30.0, 30.0, 7)
    b.add_heightfield(xs, xs, np.zeros((7, 7)), Material.SIDEWALK)
    b.add_box([0.0, 0.0, 3.0], [4.0, 4.0, 6.0], Material.FACADE_BRICK)
    b.add_ellipsoid([8.0, 8.0, 3.0], [2.0, 2.0, 2.0], Material.FOLIAGE)
    return b.build()


def test_render_is_deterministic_and_seeded():
    mesh = _street()
    T = make_pose(R_world_cam_from_yaw_pitch_roll(0.2, 0.0, 0.0), [-10.0, 3.0, 1.6])
    cond = get_condition("rain")
    a = EquirectRenderer(mesh, cond, W, H, 7, NO_LAMPS).render(T, 5)
    b = EquirectRenderer(mesh, cond, W, H, 7, NO_LAMPS).render(T, 5)
    c = EquirectRenderer(mesh, cond, W, H, 8, NO_LAMPS).render(T, 5)
    assert a.dtype == np.uint8 and a.shape == (H, W, 3)
    assert a.tobytes() == b.tobytes()
    assert a.tobytes() != c.tobytes()
    renderer = EquirectRenderer(mesh, cond, W, H, 7, NO_LAMPS)
    renderer.render(T, 9)  # history must not matter
    assert renderer.render(T, 5).tobytes() == a.tobytes()
    assert renderer.render(T, 6).tobytes() != a.tobytes()  # per-frame noise / particles


def test_shadow_darkens_ground_behind_box():
    mesh = _street()
    cond = get_condition("sunny_noon")
    sun = sun_direction(cond)
    away = -sun[:2] / np.linalg.norm(sun[:2])
    shadowed = np.array([*(away * 3.0), 0.0])  # behind the 4 m box, in its shadow
    lit = np.array([*(-away * 3.0), 0.0])  # in front of it, towards the sun
    side = np.array([-away[1], away[0]])
    T = make_pose(R_world_cam_from_yaw_pitch_roll(0.0, 0.0, 0.0), [*(side * 9.0), 1.6])
    image = EquirectRenderer(mesh, cond, 256, 128, 0, NO_LAMPS).render(T, 0)
    gray = image.mean(axis=2)
    pts_cam = transform_points(invert_pose(T), np.stack([shadowed, lit]))
    rows, cols = pixel_index(pts_cam, 256, 128)
    dark, bright = gray[rows[0], cols[0]], gray[rows[1], cols[1]]
    assert dark < 0.7 * bright, (dark, bright)
    no_shadow = EquirectRenderer(mesh, get_condition("overcast"), 256, 128, 0, NO_LAMPS)
    gray_overcast = no_shadow.render(T, 0).mean(axis=2)
    ratio = gray_overcast[rows[0], cols[0]] / gray_overcast[rows[1], cols[1]]
    assert ratio > 0.8


def test_indoor_lamps_light_only_their_storey():
    b = MeshBuilder()
    b.add_box([0.0, 0.0, 3.0], [10.0, 10.0, 6.0], Material.WALL_PAINT)
    b.add_quad([[-5, -5, 3.0], [5, -5, 3.0], [5, 5, 3.0], [-5, 5, 3.0]], Material.FLOOR_TILE)
    mesh = b.build()
    T = make_pose(R_world_cam_from_yaw_pitch_roll(0.0, 0.0, 0.0), [0.0, 0.0, 1.5])
    lamp_lower, lamp_upper = np.array([[2.0, 0.0, 2.8]]), np.array([[2.0, 0.0, 5.8]])
    cond = get_condition("indoor_night")
    lower = EquirectRenderer(mesh, cond, W, H, 0, lamp_lower, floor_height_m=3.0).render(T, 0)
    upper = EquirectRenderer(mesh, cond, W, H, 0, lamp_upper, floor_height_m=3.0).render(T, 0)
    assert lower.mean() > upper.mean() + 10  # the upper lamp cannot reach the lower storey


def test_every_material_texture_exists():
    assert {spec.texture for spec in MATERIALS.values()} <= set(TEXTURE_NAMES)
    tile = make_texture("facade", 0)
    assert tile.shape == (256, 256, 4) and tile.dtype == np.float32
    assert 0.0 <= tile[..., 3].min() and tile[..., 3].max() <= 1.0
    assert np.array_equal(tile, make_texture("facade", 0))
    assert not np.array_equal(tile, make_texture("facade", 1))


def test_mip_levels_average_the_base():
    base = make_texture("brick", 3).astype(np.float64)
    levels = mip_pyramid(base)
    assert len(levels) == N_LEVELS and levels[-1].shape == (1, 1, 4)
    for k, level in enumerate(levels):
        f = 2**k
        blocks = base.reshape(256 // f, f, 256 // f, f, 4).mean(axis=(1, 3))
        np.testing.assert_allclose(level, blocks, atol=1e-9)
    atlas = TextureAtlas(3)
    k = atlas.index_of("brick")
    coarse = atlas.sample(
        np.array([k]), np.array([0.3]), np.array([0.6]), np.array([N_LEVELS - 1.0])
    )
    np.testing.assert_allclose(coarse[0, :3], base[..., :3].mean(axis=(0, 1)), atol=TEXEL_SCALE)


def test_atlas_sampling_tiles_and_is_vectorized():
    atlas = TextureAtlas(0)
    rng = np.random.default_rng(0)
    n = 1000
    ids = rng.integers(0, len(TEXTURE_NAMES), n)
    u, v = rng.uniform(-5, 5, n).astype(np.float32), rng.uniform(-5, 5, n).astype(np.float32)
    level = rng.uniform(0, 3, n).astype(np.float32)
    a = atlas.sample(ids, u, v, level)
    b = atlas.sample(ids, u + 2.0, v - 3.0, level)  # one tile is the period
    assert a.shape == (n, 4) and a.dtype == np.float32
    np.testing.assert_array_equal(a, b)


def test_threads_change_only_speed():
    mesh = _street()
    T = make_pose(R_world_cam_from_yaw_pitch_roll(0.7, 0.05, 0.0), [-6.0, 2.0, 1.6])
    for name in ("sunny_noon", "night"):
        cond = get_condition(name)
        lamps = np.array([[0.0, 4.0, 5.0], [-8.0, 0.0, 5.0]])
        images = [
            EquirectRenderer(mesh, cond, 512, 256, 3, lamps, threads=threads).render(T, 2)
            for threads in (0, 1)
        ]
        assert images[0].tobytes() == images[1].tobytes()
