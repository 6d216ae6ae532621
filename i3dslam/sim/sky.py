"""Sky radiance of the equirect renderer: gradient, clouds, sun glow and haze.

Computed at quarter resolution by a compiled per-pixel kernel and upsampled bilinearly;
the renderer overwrites the pixels whose rays hit geometry.
"""

from __future__ import annotations

import cv2
import numpy as np
from numba import njit

from .conditions import Condition
from .textures import cloud_texture

_CLOUD_HEIGHT_M, _CLOUD_TILE_M = 1500.0, 4000.0
# Rows of the colour table (linear RGB, float32).
_ZENITH, _HORIZON, _CLOUD, _SUN, _FOG = range(5)


class SkyModel:
    """Sky of one condition for a ``width`` x ``height`` camera; ``bearings_small``
    ``[h * w, 3]`` float32 are the pixel-centre bearings of the ``small_size`` = (w, h) grid
    the sky is computed on; ``seed`` fixes the clouds."""

    def __init__(
        self,
        condition: Condition,
        seed: int,
        width: int,
        height: int,
        bearings_small: np.ndarray,
        small_size: tuple[int, int],
        sun_dir: np.ndarray,
    ) -> None:
        self.width, self.height = width, height
        self._bearings, self._small_size = bearings_small, small_size
        self._clouds = cloud_texture(seed)
        cond = condition
        self._colors = np.array(
            [cond.sky_zenith_rgb, cond.sky_horizon_rgb, cond.cloud_rgb, cond.sun_rgb, cond.fog_rgb],
            np.float32,
        )
        self._sun = np.asarray(sun_dir, np.float32)
        extinction = 3.0 / cond.fog_visibility_m
        self._haze = np.float32(-extinction * 300.0)  # log transmittance at the zenith
        self._flags = (
            cond.cloud_cover > 0,
            max(cond.sun_rgb) > 0.0 and not cond.indoor,
            bool(np.isfinite(extinction)),
        )
        self._threshold = np.float32(2.4 * (0.5 - cond.cloud_cover))

    def radiance(self, R_world_cam: np.ndarray) -> np.ndarray:
        """Sky radiance along every pixel-centre ray ``[3, H * W]`` float32 (r, g, b)."""
        w, h = self._small_size
        small = np.empty((3, h, w), np.float32)
        _sky_kernel(
            np.asarray(R_world_cam, np.float64).astype(np.float32),
            self._bearings,
            self._colors,
            self._sun,
            self._clouds,
            self._threshold,
            self._haze,
            self._flags,
            small.reshape(3, -1),
        )
        planes = np.empty((3, self.height, self.width), np.float32)
        for k in range(3):
            cv2.resize(
                small[k], (self.width, self.height), dst=planes[k], interpolation=cv2.INTER_LINEAR
            )
        return planes.reshape(3, -1)


@njit(cache=True, nogil=True, error_model="numpy")
def _sky_kernel(R, bearings, colors, sun, clouds, threshold, haze, flags, out):
    """``out[k, i]``: sky radiance of channel ``k`` along ``R @ bearings[i]`` (world)."""
    clouds_on, sun_on, fog_on = flags
    zero, one = np.float32(0.0), np.float32(1.0)
    size = clouds.shape[0]
    scale_m = np.float32(_CLOUD_HEIGHT_M / _CLOUD_TILE_M)
    sky = np.empty(3, np.float32)
    for i in range(bearings.shape[0]):
        bx, by, bz = bearings[i, 0], bearings[i, 1], bearings[i, 2]
        dx = bx * R[0, 0] + by * R[0, 1] + bz * R[0, 2]
        dy = bx * R[1, 0] + by * R[1, 1] + bz * R[1, 2]
        dz = bx * R[2, 0] + by * R[2, 1] + bz * R[2, 2]
        h = np.sqrt(min(max(dz, zero), one))
        for k in range(3):
            if dz < zero:
                sky[k] = colors[_HORIZON, k] * np.float32(0.55)
            else:
                sky[k] = colors[_HORIZON, k] + (colors[_ZENITH, k] - colors[_HORIZON, k]) * h
        if clouds_on:
            scale = scale_m / max(dz, np.float32(0.03))  # the cloud layer is a plane
            x = np.int64(np.floor(dx * scale * np.float32(size))) % size
            y = np.int64(np.floor(dy * scale * np.float32(size))) % size
            density = clouds[y, x]
            alpha = min(max((density - threshold) * np.float32(0.8), zero), one)
            alpha *= min(max(dz * np.float32(8.0), zero), one)
            shade = np.float32(0.85) + np.float32(0.05) * density
            if alpha != zero:  # (else adds exactly nothing, as below)
                for k in range(3):
                    sky[k] += (colors[_CLOUD, k] * shade - sky[k]) * alpha
        mu = max(dx * sun[0] + dy * sun[1] + dz * sun[2], zero)
        if sun_on and mu > zero:
            glow32 = np.float32(0.08) * mu ** np.float32(8.0)
            glow32 += np.float32(0.5) * mu ** np.float32(200.0)
            glow = np.float64(glow32) + (20.0 if mu > np.float32(0.9997) else 0.0)  # the disc
            for k in range(3):
                sky[k] = np.float32(sky[k] + glow * colors[_SUN, k])
        if fog_on:
            fog = np.exp(haze / max(dz, np.float32(0.01)))
            for k in range(3):
                sky[k] = colors[_FOG, k] + (sky[k] - colors[_FOG, k]) * fog
        for k in range(3):
            out[k, i] = sky[k]
