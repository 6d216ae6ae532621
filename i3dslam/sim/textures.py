"""Procedural, tileable surface textures with precomputed mip pyramids.

Every pattern named by a ``MaterialSpec.texture`` is generated deterministically from a seed
as a ``[S, S, 4]`` float32 tile (``S = TEXTURE_SIZE``): channels 0-2 multiply the material
albedo (mean about 1), channel 3 is a mask in [0, 1] that gates emission (lit windows at
night, window panes by day; 1 where a pattern has no mask). Patterns contain structure with
corners (joints, windows, planks, blobs with sharp edges) so that ORB finds features.

All tiles and their mip levels live in one flat ``[n_texels, 4]`` array; ``sample`` is a
vectorized nearest-texel gather at a per-pixel mip level, so distant and grazing surfaces
are band-limited instead of aliasing.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import numpy as np
from numba import njit

logger = logging.getLogger(__name__)

TEXTURE_SIZE = 256
N_LEVELS = int(np.log2(TEXTURE_SIZE)) + 1  # 256, 128, ..., 1

Pattern = Callable[[np.random.Generator, int], tuple[np.ndarray, np.ndarray | None]]


# --------------------------------------------------------------------------- building blocks


def fractal_noise(
    rng: np.random.Generator, size: int, beta: float, aniso: float = 1.0
) -> np.ndarray:
    """Tileable ``[size, size]`` noise with a ``1/f^beta`` spectrum, zero mean, unit std.

    ``aniso`` > 1 stretches features along rows (x), e.g. wood grain or brushed metal.
    """
    f = np.fft.fftfreq(size)
    fy, fx = np.meshgrid(f, f, indexing="ij")
    radius = np.sqrt((fx * aniso) ** 2 + fy**2)
    radius[0, 0] = 1.0
    spectrum = np.fft.fft2(rng.standard_normal((size, size))) / radius**beta
    spectrum[0, 0] = 0.0
    out = np.real(np.fft.ifft2(spectrum))
    return (out - out.mean()) / (out.std() + 1e-12)


def _grid(size: int) -> tuple[np.ndarray, np.ndarray]:
    """Texel-centre coordinates in [0, 1): ``(y, x)`` each ``[size, size]``."""
    c = (np.arange(size) + 0.5) / size
    return np.meshgrid(c, c, indexing="ij")


def _cells(
    rng: np.random.Generator, size: int, rows: int, cols: int, stagger: float = 0.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Brick-like cell layout: ``(cell_id, frac_y, frac_x)``, rows optionally staggered."""
    y, x = _grid(size)
    r = np.floor(y * rows).astype(np.int64)
    xs = x * cols + stagger * (r % 2)
    c = np.floor(xs).astype(np.int64) % cols
    return r * cols + c, y * rows - r, xs - np.floor(xs)


def _joints(frac_y: np.ndarray, frac_x: np.ndarray, width_y: float, width_x: float) -> np.ndarray:
    """1 inside cells, 0 on the joints between them."""
    inside_y = (frac_y > width_y) & (frac_y < 1.0 - width_y)
    inside_x = (frac_x > width_x) & (frac_x < 1.0 - width_x)
    return (inside_y & inside_x).astype(np.float64)


def _blobs(rng: np.random.Generator, size: int, beta: float, fraction: float) -> np.ndarray:
    """Sharp-edged random patches covering about ``fraction`` of the tile (0/1)."""
    n = fractal_noise(rng, size, beta)
    return (n > np.quantile(n, 1.0 - fraction)).astype(np.float64)


def _gray(v: np.ndarray) -> np.ndarray:
    return np.repeat(v[..., None], 3, axis=-1)


# --------------------------------------------------------------------------- patterns


def _asphalt(rng, s):
    v = 1.0 + 0.12 * fractal_noise(rng, s, 0.4) + 0.12 * fractal_noise(rng, s, 1.6)
    v -= 0.25 * _blobs(rng, s, 2.2, 0.12)  # tar patches
    v += 0.5 * (rng.random((s, s)) > 0.995)  # bright grit
    return _gray(v), None


def _paving(rng, s):
    cell, fy, fx = _cells(rng, s, 4, 4, stagger=0.5)
    per_cell = 1.0 + 0.2 * rng.standard_normal(cell.max() + 1)
    v = per_cell[cell] + 0.08 * fractal_noise(rng, s, 1.0)
    return _gray(np.where(_joints(fy, fx, 0.04, 0.04) > 0, v, 0.45)), None


def _grass(rng, s):
    v = 1.0 + 0.25 * fractal_noise(rng, s, 0.6) + 0.2 * fractal_noise(rng, s, 2.0)
    v += 0.3 * _blobs(rng, s, 2.0, 0.15) - 0.3 * _blobs(rng, s, 2.0, 0.1)
    rgb = _gray(v)
    rgb[..., 0] *= 1.0 + 0.15 * fractal_noise(rng, s, 2.0)  # yellowish patches
    return rgb, None


def _dirt(rng, s):
    v = 1.0 + 0.2 * fractal_noise(rng, s, 1.2) + 0.1 * fractal_noise(rng, s, 0.3)
    v += 0.4 * (fractal_noise(rng, s, 0.2) > 2.3) - 0.3 * _blobs(rng, s, 2.4, 0.1)
    return _gray(v), None


def _rock(rng, s):
    ridged = 1.0 - np.abs(fractal_noise(rng, s, 1.4)) * 0.5
    v = 0.7 * ridged + 0.3 + 0.15 * fractal_noise(rng, s, 0.5)
    v -= 0.4 * (np.abs(fractal_noise(rng, s, 1.8)) < 0.04)  # cracks
    return _gray(v), None


def _brick(rng, s):
    cell, fy, fx = _cells(rng, s, 16, 4, stagger=0.5)
    per = 1.0 + 0.18 * rng.standard_normal((cell.max() + 1, 3)) * np.array([1.0, 0.8, 0.6])
    rgb = per[cell] * (1.0 + 0.08 * fractal_noise(rng, s, 0.8))[..., None]
    mortar = _joints(fy, fx, 0.1, 0.03)[..., None]
    return rgb * mortar + (1.0 - mortar) * np.array([1.5, 1.9, 2.1]), None


def _window_grid(rng, s, rows, cols, y0, y1, x0, x1, frame):
    """Windows in a ``rows x cols`` grid: ``(window 0/1, frame 0/1, window id)``."""
    y, x = _grid(s)
    r, c = np.floor(y * rows), np.floor(x * cols)
    fy, fx = y * rows - r, x * cols - c
    win = (fy > y0) & (fy < y1) & (fx > x0) & (fx < x1)
    inner = (fy > y0 + frame) & (fy < y1 - frame) & (fx > x0 + frame) & (fx < x1 - frame)
    mull = np.abs(fx - 0.5 * (x0 + x1)) < frame * 0.5
    return inner & ~mull, win & ~(inner & ~mull), (r * cols + c).astype(np.int64)


def _facade(rng, s):
    plaster = 1.0 + 0.06 * fractal_noise(rng, s, 1.0) + 0.04 * fractal_noise(rng, s, 0.3)
    glass, frame, wid = _window_grid(rng, s, 2, 2, 0.3, 0.8, 0.25, 0.75, 0.04)
    n_win = wid.max() + 1
    lit = (rng.random(n_win) < 0.5).astype(np.float64)
    shade = 0.15 + 0.2 * rng.random(n_win)  # curtains / interiors differ per window
    v = np.where(glass, shade[wid], np.where(frame, 1.25, plaster))
    rgb = _gray(v)
    rgb[glass] *= np.array([0.8, 0.9, 1.1])
    return rgb, np.where(glass, lit[wid], 0.0)


def _glass(rng, s):
    cell, fy, fx = _cells(rng, s, 6, 6)
    n = cell.max() + 1
    per = 0.7 + 0.6 * rng.random(n)
    y, _ = _grid(s)
    v = per[cell] * (0.8 + 0.4 * (fy + 0.2 * fractal_noise(rng, s, 2.5)))
    inside = _joints(fy, fx, 0.03, 0.02)
    v = np.where(inside > 0, v, 1.8)
    lit = (rng.random(n) < 0.35).astype(np.float64)
    return _gray(v), lit[cell] * inside


def _tiles(rng, s):
    cell, fy, fx = _cells(rng, s, 12, 8, stagger=0.5)
    per = 1.0 + 0.15 * rng.standard_normal(cell.max() + 1)
    v = per[cell] * (0.6 + 0.6 * fy) * (0.8 + 0.3 * np.sin(np.pi * fx))
    return _gray(v + 0.05 * fractal_noise(rng, s, 1.0)), None


def _concrete(rng, s):
    v = 1.0 + 0.08 * fractal_noise(rng, s, 1.2) + 0.05 * fractal_noise(rng, s, 0.4)
    _, fy, fx = _cells(rng, s, 2, 2)
    v = np.where(_joints(fy, fx, 0.008, 0.008) > 0, v, 0.6)
    y, x = _grid(s)
    holes = ((np.mod(y * 4, 1.0) - 0.5) ** 2 + (np.mod(x * 4, 1.0) - 0.5) ** 2) < 0.002
    return _gray(np.where(holes, 0.35, v) - 0.15 * _blobs(rng, s, 2.0, 0.08)), None


def _bark(rng, s):
    n = fractal_noise(rng, s, 1.3, aniso=0.15)  # stretched vertically
    v = 1.0 + 0.3 * n - 0.4 * (np.abs(n) < 0.08)
    return _gray(v), None


def _foliage(rng, s):
    leaves = fractal_noise(rng, s, 0.9)
    v = 0.7 + 0.6 * (leaves > 0.2) + 0.15 * fractal_noise(rng, s, 2.0)
    v -= 0.4 * (leaves < -1.0)  # gaps between leaf clusters
    rgb = _gray(v)
    rgb[..., 0] *= 1.0 + 0.2 * fractal_noise(rng, s, 2.0)
    return rgb, None


def _metal(rng, s):
    v = 1.0 + 0.08 * fractal_noise(rng, s, 1.0, aniso=8.0) + 0.04 * fractal_noise(rng, s, 2.0)
    _, fy, _ = _cells(rng, s, 2, 1)
    return _gray(np.where(np.abs(fy - 0.5) < 0.47, v, 0.6)), None


def _plain(rng, s):
    return _gray(1.0 + 0.03 * fractal_noise(rng, s, 1.5)), None


def _planks(rng, s):
    _, x = _grid(s)
    cols = 6
    c = np.floor(x * cols).astype(np.int64)
    fx = x * cols - c
    per = 1.0 + 0.15 * rng.standard_normal(cols)
    grain = 0.15 * fractal_noise(rng, s, 1.2, aniso=0.08)
    knots = 0.4 * (fractal_noise(rng, s, 2.5) > 2.4)
    v = np.where((fx > 0.04) & (fx < 0.96), per[c] + grain - knots, 0.3)
    return _gray(v), None


def _grid_fence(rng, s):
    y, x = _grid(s)
    a, b = np.mod((x + y) * 8, 1.0), np.mod((x - y) * 8, 1.0)
    wire = (np.abs(a - 0.5) > 0.44) | (np.abs(b - 0.5) > 0.44)
    return _gray(np.where(wire, 1.5, 0.35) + 0.05 * fractal_noise(rng, s, 1.0)), None


def _cloth(rng, s):
    y, x = _grid(s)
    weave = 0.1 * np.sign(np.sin(2 * np.pi * 32 * x) * np.sin(2 * np.pi * 32 * y))
    folds = 0.2 * fractal_noise(rng, s, 2.2, aniso=0.3)
    return _gray(1.0 + weave + folds), None


def _wallpaper(rng, s):
    y, x = _grid(s)
    stripes = 0.12 * (np.mod(x * 8, 1.0) < 0.15)
    dy, dx = np.mod(y * 8, 1.0) - 0.5, np.mod(x * 8 + 0.5, 1.0) - 0.5
    diamonds = 0.25 * ((np.abs(dx) + np.abs(dy)) < 0.15)
    v = 1.0 - stripes - diamonds + 0.04 * fractal_noise(rng, s, 1.0)
    v -= 0.3 * _blobs(rng, s, 2.5, 0.03)  # stains, marks
    return _gray(v), None


def _floor_tiles(rng, s):
    cell, fy, fx = _cells(rng, s, 4, 4)
    r, c = cell // 4, cell % 4
    per = np.where((r + c) % 2 == 0, 1.15, 0.85)[..., None] + 0.05 * rng.standard_normal(3)
    rgb = per * (1.0 + 0.06 * fractal_noise(rng, s, 1.0))[..., None]
    inside = _joints(fy, fx, 0.03, 0.03)[..., None]
    return rgb * inside + (1.0 - inside) * 0.4, None


def _ceiling_panels(rng, s):
    cell, fy, fx = _cells(rng, s, 4, 4)
    per = 1.0 + 0.05 * rng.standard_normal(cell.max() + 1)
    dots = 0.08 * (rng.random((s, s)) > 0.97)
    v = np.where(_joints(fy, fx, 0.025, 0.025) > 0, per[cell] - dots, 0.55)
    return _gray(v), None


def _window_panes(rng, s):
    pane, frame, _ = _window_grid(rng, s, 1, 1, 0.06, 0.94, 0.06, 0.94, 0.04)
    _, fy, fx = _cells(rng, s, 3, 2)
    bars = _joints(fy, fx, 0.02, 0.02) > 0
    pane = pane & bars
    v = np.where(pane, 1.2 + 0.1 * fractal_noise(rng, s, 2.0), 0.35)
    return _gray(v), pane.astype(np.float64)


def _poster(rng, s):
    rgb = np.ones((s, s, 3)) * 1.3
    y, x = _grid(s)
    for _ in range(7):
        y0, x0 = rng.random(2) * 0.8
        h, w = 0.05 + 0.3 * rng.random(2)
        box = (y > y0) & (y < y0 + h) & (x > x0) & (x < x0 + w)
        rgb[box] = 0.2 + 1.5 * rng.random(3)
    text = (np.mod(y * 40, 1.0) < 0.4) & (fractal_noise(rng, s, 0.2) > 0.5) & (y > 0.8)
    rgb[text] = 0.2
    return rgb, None


PATTERNS: dict[str, Pattern] = {
    "asphalt": _asphalt,
    "paving": _paving,
    "grass": _grass,
    "dirt": _dirt,
    "rock": _rock,
    "brick": _brick,
    "facade": _facade,
    "glass": _glass,
    "tiles": _tiles,
    "concrete": _concrete,
    "bark": _bark,
    "foliage": _foliage,
    "metal": _metal,
    "plain": _plain,
    "planks": _planks,
    "grid": _grid_fence,
    "cloth": _cloth,
    "wallpaper": _wallpaper,
    "floor_tiles": _floor_tiles,
    "ceiling_panels": _ceiling_panels,
    "window_panes": _window_panes,
    "poster": _poster,
}
TEXTURE_NAMES: tuple[str, ...] = tuple(PATTERNS)


def make_texture(name: str, seed: int, size: int = TEXTURE_SIZE) -> np.ndarray:
    """One tile ``[size, size, 4]`` float32: RGB albedo multiplier and emission mask."""
    if name not in PATTERNS:
        raise KeyError(f"unknown texture '{name}' (known: {', '.join(TEXTURE_NAMES)})")
    index = TEXTURE_NAMES.index(name)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 7001, index]))
    rgb, mask = PATTERNS[name](rng, size)
    mask = np.ones((size, size)) if mask is None else mask
    out = np.concatenate([np.clip(rgb, 0.05, 3.0), np.clip(mask, 0.0, 1.0)[..., None]], axis=-1)
    return out.astype(np.float32)


def cloud_texture(seed: int, size: int = TEXTURE_SIZE) -> np.ndarray:
    """Tileable cloud density ``[size, size]`` float32 with values in about [-3, 3]."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 7002]))
    return fractal_noise(rng, size, 1.6).astype(np.float32)


def mip_pyramid(tile: np.ndarray) -> list[np.ndarray]:
    """Levels ``[S, S, C]``, ``[S/2, S/2, C]``, ..., ``[1, 1, C]``; each a 2x2 box mean."""
    levels = [np.asarray(tile, np.float64)]  # float64: exact means at every level
    while levels[-1].shape[0] > 1:
        t = levels[-1]
        levels.append(0.25 * (t[0::2, 0::2] + t[1::2, 0::2] + t[0::2, 1::2] + t[1::2, 1::2]))
    return levels


TEXEL_SCALE = 3.0 / 255.0  # uint8 texel -> albedo multiplier (channels 0-2)


@njit(cache=True, nogil=True, inline="always")
def texel_index(offsets_flat, texture_id, u, v, level):
    """Index into ``TextureAtlas.texels_u32`` of the nearest texel of one lookup.

    ``u``, ``v`` float64 tile coordinates, ``level`` float32 mip level (rounded, clipped).
    Compiled, so that the renderer's per-pixel kernel can inline it.
    """
    lvl = min(max(level + np.float32(0.5), np.float32(0.0)), np.float32(N_LEVELS - 1))
    lv = np.int32(lvl)
    size = np.int32(TEXTURE_SIZE >> lv)
    size_f = np.float64(np.float32(size))
    x = np.int32(np.floor(u * size_f)) & (size - 1)
    y = np.int32(np.floor(v * size_f)) & (size - 1)
    return offsets_flat[texture_id * N_LEVELS + lv] + y * size + x


@njit(cache=True, nogil=True)
def _texel_indices(offsets_flat, texture_ids, u, v, level):
    idx = np.empty(texture_ids.size, np.int32)
    for i in range(texture_ids.size):
        idx[i] = texel_index(offsets_flat, texture_ids[i], u[i], v[i], level[i])
    return idx


class TextureAtlas:
    """All textures with their mip pyramids, flattened into one gatherable array.

    ``texels`` ``[n_texels, 4]`` uint8 (RGB multiplier / ``TEXEL_SCALE``, mask * 255);
    ``offsets`` ``[n_textures, N_LEVELS]`` int64 is where level ``l`` of texture ``k`` starts
    (a row-major ``[S >> l, S >> l]`` block). uint8 keeps the gathers cache-friendly.
    """

    def __init__(self, seed: int, names: tuple[str, ...] = TEXTURE_NAMES) -> None:
        self.names = names
        self.size = TEXTURE_SIZE
        blocks, offsets, start = [], np.zeros((len(names), N_LEVELS), np.int64), 0
        scale = np.array([1 / TEXEL_SCALE] * 3 + [255.0], np.float32)
        for k, name in enumerate(names):
            for level, texels in enumerate(mip_pyramid(make_texture(name, seed))):
                offsets[k, level] = start
                blocks.append(np.clip(np.rint(texels.reshape(-1, 4) * scale), 0, 255))
                start += len(blocks[-1])
        self.texels = np.ascontiguousarray(np.concatenate(blocks).astype(np.uint8))
        self.offsets = offsets
        # Flat views for the compiled gathers (``texel_index``): one uint32 per texel.
        self.texels_u32 = self.texels.view(np.uint32).ravel()
        self.offsets_flat = offsets.ravel().astype(np.int32)
        self._channel_scale = np.array([TEXEL_SCALE] * 3 + [1.0 / 255.0], np.float32)
        logger.debug("texture atlas: %d textures, %d texels", len(names), len(self.texels))

    def index_of(self, name: str) -> int:
        return self.names.index(name)

    def sample_raw(
        self, texture_ids: np.ndarray, u: np.ndarray, v: np.ndarray, level: np.ndarray
    ) -> np.ndarray:
        """Nearest-texel lookups -> ``[N, 4]`` uint8 texels (scale with ``TEXEL_SCALE``).

        ``texture_ids`` ``[N]`` int; ``u``, ``v`` ``[N]`` float in tile units (any real
        value, the pattern repeats with period 1; ``v`` runs down the tile's rows);
        ``level`` ``[N]`` mip level = log2 of the footprint in base texels (rounded and
        clipped to the pyramid).
        """
        ids = np.asarray(texture_ids, np.int32)
        u, v = np.asarray(u, np.float64), np.asarray(v, np.float64)
        idx = _texel_indices(self.offsets_flat, ids, u, v, np.asarray(level, np.float32))
        return np.take(self.texels_u32, idx).view(np.uint8).reshape(-1, 4)

    def sample(
        self, texture_ids: np.ndarray, u: np.ndarray, v: np.ndarray, level: np.ndarray
    ) -> np.ndarray:
        """Like ``sample_raw`` but ``[N, 4]`` float32: RGB multiplier and mask in [0, 1]."""
        return self.sample_raw(texture_ids, u, v, level).astype(np.float32) * self._channel_scale
