"""Training-time appearance augmentation of 64x64 equirect images (never at inference).

    x = randomize_sky(x, empty, cfg, rng)    # what the map cannot see gets a random look
    x = invert_structure(x, empty, cfg, rng) # facades: dark panes by day, lit ones at night
    x = add_point_lights(x, empty, cfg, rng) # lit windows, lamp heads: bright specks
    x = relight(x, cfg, rng)                 # lamp pools, shadows: light that varies in space
    x = add_fog(x, ranges, cfg, rng)         # haze: contrast falls with the paired range
    x = photometric_jitter(x, cfg, rng)      # brightness, gamma, colour gain, contrast, noise

The sky (and whatever lies beyond the projection's cut-off range) has no counterpart in a
range projection, yet by day it is the brightest, most textured part of an image: clouds and
sun the descriptor may latch onto. At night it is flat and dark and the skyline contrast
flips sign. ``randomize_sky`` replaces the pixels above the horizon that have no return in
the paired projection with a random flat or graded level, darker or brighter than the scene,
so that only the silhouette is left to learn from.

The fixed local-contrast normalization in front of the image encoder removes brightness that
is uniform over a few pixels, but not light that changes across the image: at night the
ground is bright under the lamps and black between them, by a low sun half a facade lies in
shadow. ``relight`` multiplies an image by a random smooth field of such pools.
"""

from __future__ import annotations

import numpy as np

from .config import AugmentConfig


def empty_above_horizon(ranges: np.ndarray) -> np.ndarray:
    """Normalized ranges ``[B, 1, H, W]`` (0 = no return) -> ``[B, 1, H, W]`` bool: no
    return in the upper half of the image (sky or beyond the cut-off; below the horizon an
    empty pixel is a hole in the map, not sky)."""
    H = ranges.shape[2]
    upper = (np.arange(H) < H // 2)[None, None, :, None]
    return (ranges <= 0) & upper


def randomize_sky(
    x: np.ndarray, empty: np.ndarray, cfg: AugmentConfig, rng: np.random.Generator
) -> np.ndarray:
    """Images ``[B, 3, H, W]`` in [0, 1]: with ``cfg.sky_probability`` per image, the
    ``empty`` pixels become ``level * tint * (1 + slope * (v - 0.5))`` plus a little noise,
    ``v`` the row in [0, 1] over the upper half; level uniform in [0, 1]."""
    B, _, H, _ = x.shape
    on = rng.uniform(size=B) < cfg.sky_probability
    if not on.any():
        return x
    level = rng.uniform(0.0, 1.0, B)
    tint = rng.uniform(0.85, 1.15, (B, 3))
    slope = rng.uniform(-0.8, 0.8, B)
    v = np.arange(H, dtype=np.float32) / max(1, H // 2 - 1)
    sky = (level[:, None, None] * tint[:, :, None])[..., None] * (
        1.0 + slope[:, None, None, None] * (v[None, None, :, None] - 0.5)
    )
    sky = sky + 0.01 * rng.standard_normal(x.shape)
    mask = empty & on[:, None, None, None]
    return np.where(mask, np.clip(sky, 0.0, 1.0), x).astype(np.float32)


def invert_structure(
    x: np.ndarray, empty: np.ndarray, cfg: AugmentConfig, rng: np.random.Generator
) -> np.ndarray:
    """Images ``[B, 3, H, W]``: with ``cfg.invert_probability`` per image, the pixels above
    the horizon that the map sees (not ``empty``: facades, trees, poles) become ``1 - x``.
    Their contrast polarity is no evidence of place: window panes are darker than the wall
    by day and brighter at night, and a silhouette may be darker or brighter than the sky."""
    B, _, H, _ = x.shape
    on = rng.uniform(size=B) < cfg.invert_probability
    if not on.any():
        return x
    upper = (np.arange(H) < H // 2)[None, None, :, None]
    mask = upper & ~empty & on[:, None, None, None]
    return np.where(mask, 1.0 - x, x).astype(np.float32)


def add_point_lights(
    x: np.ndarray, empty: np.ndarray, cfg: AugmentConfig, rng: np.random.Generator
) -> np.ndarray:
    """Images ``[B, 3, H, W]``: with ``cfg.lights_probability`` per image, up to
    ``cfg.max_lights`` single pixels on structure (not ``empty``) set to a warm bright
    colour, as lit windows and lamp heads look at 64x64."""
    B, _, H, W = x.shape
    out = x.copy()
    for b in np.flatnonzero(rng.uniform(size=B) < cfg.lights_probability):
        n = int(rng.integers(1, cfg.max_lights + 1))
        rows, cols = rng.integers(0, H, n), rng.integers(0, W, n)
        keep = ~empty[b, 0, rows, cols]
        colour = np.asarray([1.0, 0.9, 0.65], np.float32) * rng.uniform(0.7, 1.0)
        out[b, :, rows[keep], cols[keep]] = colour
    return out


def relight(x: np.ndarray, cfg: AugmentConfig, rng: np.random.Generator) -> np.ndarray:
    """Images ``[B, 3, H, W]`` in [0, 1]: with ``cfg.relight_probability`` per image, times
    ``ambient + sum_k a_k exp(-d_k^2 / 2 s_k^2)`` (clipped to [0, 1]): 1 to
    ``cfg.max_pools`` Gaussian pools of light, ``d_k`` the pixel distance to pool ``k``'s
    centre, wrapping across the seam; ambient in [0.05, 0.6], a_k in [0.5, 1.5], s_k in
    [H / 20, H / 4]. Draws nothing from ``rng`` when the probability is 0."""
    if cfg.relight_probability <= 0:
        return x
    B, _, H, W = x.shape
    on = rng.uniform(size=B) < cfg.relight_probability
    K = cfg.max_pools
    ambient = rng.uniform(0.05, 0.6, B)
    active = np.arange(K)[None, :] < rng.integers(1, K + 1, B)[:, None]  # [B, K]
    amp = np.where(active, rng.uniform(0.5, 1.5, (B, K)), 0.0)
    sigma = rng.uniform(H / 20, H / 4, (B, K))
    rows, cols = rng.uniform(0, H, (B, K)), rng.uniform(0, W, (B, K))
    dv = np.arange(H)[None, None, :] - rows[:, :, None]  # [B, K, H]
    du = np.arange(W)[None, None, :] - cols[:, :, None]  # [B, K, W]
    du = (du + W / 2) % W - W / 2  # the seam: column 0 neighbours column W - 1
    # a round Gaussian is separable: exp(-(dv^2 + du^2) / 2s^2) = exp(-dv^2 / 2s^2) exp(-du^2
    # / 2s^2), so B K (H + W) exponentials and one sum of outer products, not B K H W of each
    two_s2 = 2 * sigma[:, :, None] ** 2
    g_rows, g_cols = amp[:, :, None] * np.exp(-(dv**2) / two_s2), np.exp(-(du**2) / two_s2)
    pools = np.einsum("bkh,bkw->bhw", g_rows, g_cols)
    field = np.clip(ambient[:, None, None] + pools, 0.0, 1.0)  # [B, H, W]
    field = np.where(on[:, None, None], field, 1.0)
    return (x * field[:, None]).astype(np.float32)


def add_fog(
    x: np.ndarray,
    ranges: np.ndarray,
    cfg: AugmentConfig,
    rng: np.random.Generator,
    range_scale_m: float = 30.0,
) -> np.ndarray:
    """Images ``[B, 3, H, W]`` in [0, 1]: with ``cfg.fog_probability`` per image, the
    atmospheric scattering model ``x t + a (1 - t)``, ``t = exp(-3 d / visibility)`` (5 %
    contrast at the visibility, as the renderer's fog), ``d`` the paired range in metres
    (``ranges [B, 1, H, W]`` normalized by ``range_scale_m``); sky and whatever lies beyond
    the cut-off above the horizon get the airlight ``a`` (grey in [0.5, 0.95], slightly
    tinted), holes below it the cut-off range. Draws nothing when the probability is 0."""
    if cfg.fog_probability <= 0:
        return x
    B = len(x)
    on = rng.uniform(size=B) < cfg.fog_probability
    lo, hi = np.log(cfg.fog_visibility_m)
    visibility = np.exp(rng.uniform(lo, hi, B))
    air = rng.uniform(0.5, 0.95, (B, 1)) * rng.uniform(0.95, 1.05, (B, 3))
    d = np.where(ranges > 0, ranges, 1.0) * range_scale_m
    t = np.exp(-3.0 * d / visibility[:, None, None, None])
    t = np.where(empty_above_horizon(ranges), 0.0, t)
    t = np.where(on[:, None, None, None], t, 1.0)
    return (x * t + air[:, :, None, None] * (1.0 - t)).astype(np.float32)


def photometric_jitter(x: np.ndarray, cfg: AugmentConfig, rng: np.random.Generator) -> np.ndarray:
    """Jitter images ``[B, 3, H, W]`` float32 in [0, 1] (see ``AugmentConfig``)."""
    B = len(x)
    on = rng.uniform(size=B) < cfg.probability
    lo, hi = np.log(cfg.brightness)
    b = np.where(on, np.exp(rng.uniform(lo, hi, B)), 1.0)
    gamma = np.where(on, rng.uniform(*cfg.gamma, B), 1.0)
    gain = np.where(on[:, None], rng.uniform(1 - cfg.channel_gain, 1 + cfg.channel_gain, (B, 3)), 1)
    c = np.where(on, rng.uniform(*cfg.contrast, B), 1.0)
    sigma = np.where(on, rng.uniform(0, cfg.noise_sigma, B), 0.0)
    # float32 throughout (the images' type): the power and the noise sum at half the cost
    f32 = np.float32
    mean = x.mean(axis=(1, 2, 3), keepdims=True, dtype=f32)
    x = np.clip(mean + c.astype(f32)[:, None, None, None] * (x - mean), 0, 1)
    x = x ** gamma.astype(f32)[:, None, None, None]
    x = x * (b[:, None] * gain).astype(f32)[:, :, None, None]
    noise = rng.standard_normal(x.shape).astype(f32)  # the same draws as in float64
    x = x + sigma.astype(f32)[:, None, None, None] * noise
    return np.clip(x, 0.0, 1.0).astype(np.float32)


def augment_images(
    x: np.ndarray,
    ranges: np.ndarray,
    cfg: AugmentConfig,
    rng: np.random.Generator,
    range_scale_m: float = 30.0,
) -> np.ndarray:
    """Images ``[B, 3, H, W]`` and their paired ranges ``[B, 1, H / s, W / s]`` (normalized
    by ``range_scale_m``; ``s``: the model's image scale, each range pixel then covers s x s
    image pixels) -> augmented images ``[B, 3, H, W]`` float32 in [0, 1]."""
    scale = x.shape[-1] // ranges.shape[-1]
    if scale > 1:
        ranges = ranges.repeat(scale, axis=2).repeat(scale, axis=3)
    empty = empty_above_horizon(ranges)
    x = randomize_sky(x, empty, cfg, rng)
    x = invert_structure(x, empty, cfg, rng)
    x = add_point_lights(x, empty, cfg, rng)
    x = relight(x, cfg, rng)
    x = add_fog(x, ranges, cfg, rng, range_scale_m)
    return photometric_jitter(x, cfg, rng)
