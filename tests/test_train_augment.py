"""Training-time appearance augmentation: what it may touch, ranges, determinism."""

from __future__ import annotations

import numpy as np

from i3dslam.train.augment import (
    add_fog,
    add_point_lights,
    augment_images,
    empty_above_horizon,
    invert_structure,
    randomize_sky,
    relight,
)
from i3dslam.train.config import AugmentConfig


def _batch(seed: int = 0, B: int = 6, H: int = 16, W: int = 32):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.2, 0.8, (B, 3, H, W)).astype(np.float32)
    ranges = rng.uniform(0.1, 1.0, (B, 1, H, W)).astype(np.float32)
    ranges[:, :, :4] = 0.0  # sky rows
    ranges[:, :, 12:, :3] = 0.0  # a hole in the map below the horizon: not sky
    return x, ranges


def test_empty_above_horizon_is_sky_only():
    _, ranges = _batch()
    empty = empty_above_horizon(ranges)
    assert empty[:, :, :4].all() and not empty[:, :, 4:].any()


def test_sky_is_the_only_part_randomized():
    x, ranges = _batch()
    empty = empty_above_horizon(ranges)
    out = randomize_sky(x, empty, AugmentConfig(sky_probability=1.0), np.random.default_rng(1))
    assert np.array_equal(
        out[~np.broadcast_to(empty, x.shape)], x[~np.broadcast_to(empty, x.shape)]
    )
    assert not np.allclose(out[:, :, :4], x[:, :, :4])
    assert out.min() >= 0.0 and out.max() <= 1.0
    same = randomize_sky(x, empty, AugmentConfig(sky_probability=0.0), np.random.default_rng(1))
    assert np.array_equal(same, x)


def test_inversion_touches_structure_above_the_horizon_only():
    x, ranges = _batch()
    empty = empty_above_horizon(ranges)
    out = invert_structure(
        x, empty, AugmentConfig(invert_probability=1.0), np.random.default_rng(5)
    )
    assert np.allclose(out[:, :, 4:8], 1.0 - x[:, :, 4:8])  # structure above the horizon
    assert np.array_equal(out[:, :, :4], x[:, :, :4])  # sky
    assert np.array_equal(out[:, :, 8:], x[:, :, 8:])  # below the horizon


def test_point_lights_land_on_structure():
    x, ranges = _batch()
    empty = empty_above_horizon(ranges)
    cfg = AugmentConfig(lights_probability=1.0, max_lights=200)
    out = add_point_lights(x, empty, cfg, np.random.default_rng(2))
    changed = np.any(out != x, axis=1, keepdims=True)
    assert changed.any() and not (changed & empty).any()
    assert np.all(out[np.broadcast_to(changed, x.shape)] >= 0.69 * 0.65)


def test_augmentation_is_seeded_and_in_range():
    x, ranges = _batch()
    cfg = AugmentConfig(enabled=True, sky_probability=0.5, lights_probability=0.5)
    a = augment_images(x, ranges, cfg, np.random.default_rng(3))
    b = augment_images(x, ranges, cfg, np.random.default_rng(3))
    assert a.dtype == np.float32 and a.shape == x.shape
    assert np.array_equal(a, b) and 0.0 <= a.min() and a.max() <= 1.0
    assert not np.array_equal(a, augment_images(x, ranges, cfg, np.random.default_rng(4)))


def test_images_at_twice_the_range_size_are_augmented_as_their_upsampled_ranges_say():
    x, ranges = _batch()
    big = x.repeat(2, axis=2).repeat(2, axis=3)
    cfg = AugmentConfig(enabled=True, sky_probability=1.0, fog_probability=1.0)
    a = augment_images(big, ranges, cfg, np.random.default_rng(3))
    b = augment_images(
        big, ranges.repeat(2, axis=2).repeat(2, axis=3), cfg, np.random.default_rng(3)
    )
    assert a.shape == big.shape and np.array_equal(a, b)


def test_relighting_is_a_smooth_field_that_only_darkens():
    x, _ = _batch(B=8, H=32, W=64)
    cfg = AugmentConfig(relight_probability=1.0, max_pools=1)
    out = relight(x, cfg, np.random.default_rng(6))
    field = out / x  # the same field multiplies every channel
    assert np.allclose(field[:, 0], field[:, 2], atol=1e-5)
    assert field.min() >= 0.05 - 1e-6 and field.max() <= 1.0 + 1e-6
    assert np.all(field.reshape(8, -1).std(axis=1) > 0.01)  # varies across the image
    # smooth, across the seam too: no step between neighbouring columns, or between column
    # 0 and W - 1, above the steepest slope of one pool (amplitude 1.5, sigma H / 20)
    steepest = 1.5 / (32 / 20 * np.sqrt(np.e))
    assert np.abs(np.diff(field[:, 0], axis=2)).max() <= steepest
    assert np.abs(field[:, 0, :, 0] - field[:, 0, :, -1]).max() <= steepest
    rng = np.random.default_rng(7)
    assert relight(x, AugmentConfig(), rng) is x
    assert rng.uniform() == np.random.default_rng(7).uniform()  # off: nothing drawn


def test_relighting_pools_are_round_gaussians_wrapping_at_the_seam():
    """The separable computation gives the field of its docstring, pixel by pixel."""
    x, _ = _batch(B=4, H=32, W=64)
    cfg = AugmentConfig(relight_probability=1.0, max_pools=3)
    out = relight(x, cfg, np.random.default_rng(8))
    rng = np.random.default_rng(8)  # the same draws, in relight's order
    B, K, H, W = 4, 3, 32, 64
    rng.uniform(size=B)
    ambient = rng.uniform(0.05, 0.6, B)
    active = np.arange(K)[None, :] < rng.integers(1, K + 1, B)[:, None]
    amp = np.where(active, rng.uniform(0.5, 1.5, (B, K)), 0.0)
    sigma = rng.uniform(H / 20, H / 4, (B, K))
    rows, cols = rng.uniform(0, H, (B, K)), rng.uniform(0, W, (B, K))
    v, u = np.meshgrid(np.arange(H), np.arange(W), indexing="ij")
    for b in range(B):
        field = np.full((H, W), ambient[b])
        for k in range(K):
            du = np.abs(u - cols[b, k])
            d2 = (v - rows[b, k]) ** 2 + np.minimum(du, W - du) ** 2
            field += amp[b, k] * np.exp(-d2 / (2 * sigma[b, k] ** 2))
        assert np.allclose(out[b], x[b] * np.clip(field, 0, 1), atol=1e-6)


def test_fog_hides_far_structure_first_and_the_sky_entirely():
    x, ranges = _batch(B=16)
    cfg = AugmentConfig(fog_probability=1.0, fog_visibility_m=(40.0, 40.0))
    out = add_fog(x, ranges, cfg, np.random.default_rng(8), range_scale_m=30.0)
    # out = x t + a (1 - t): the airlight a per image and channel is where t = 0 (sky)
    air = out[:, :, 0, 0]
    assert np.allclose(out[:, :, :4], air[:, :, None, None], atol=1e-6)  # sky: airlight only
    contrast = x - air[:, :, None, None]
    ok = np.abs(contrast[:, 0, 4:]) > 0.05  # where t is well determined
    t = (out - air[:, :, None, None])[:, 0, 4:][ok] / contrast[:, 0, 4:][ok]
    d_m = 30.0 * ranges[:, 0, 4:]
    expected = np.exp(-3.0 * np.where(d_m > 0, d_m, 30.0) / 40.0)  # holes: the cut-off
    assert ok.mean() > 0.5 and np.allclose(t, expected[ok], atol=1e-3)
    assert 0.5 * 0.95 - 1e-6 <= air.min() and air.max() <= 0.95 * 1.05 + 1e-6
    rng = np.random.default_rng(9)
    assert add_fog(x, ranges, AugmentConfig(), rng) is x
    assert rng.uniform() == np.random.default_rng(9).uniform()  # off: nothing drawn
