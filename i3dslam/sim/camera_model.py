"""The simulated camera: linear radiance -> uint8 RGB.

Exposure with per-traversal white balance / exposure drift, a filmic tone curve and gamma
(as a lookup table), sensor noise and rain / snow particles from a per-frame RNG.
"""

from __future__ import annotations

import cv2
import numpy as np
from numba import njit

from .conditions import Condition

_LUT_SIZE = 4096
_LUT_MAX = 6.0  # sensor value that maps to the last LUT entry


class CameraModel:
    """Linear radiance -> uint8 RGB: exposure, white balance drift, tone curve, noise, particles."""

    def __init__(self, condition: Condition, seed: int, width: int, height: int) -> None:
        self.condition, self.seed = condition, seed
        rng = np.random.default_rng(np.random.SeedSequence([seed, 0xCA3E]))
        self._gain = condition.exposure * float(np.exp(0.12 * rng.standard_normal()))
        self._wb = np.exp(0.05 * rng.standard_normal(3))
        self._drift_phase = rng.uniform(0.0, 2.0 * np.pi, 4)
        self._drift_period = rng.uniform(200.0, 400.0, 4)
        x = (np.linspace(0.0, 1.0, _LUT_SIZE) ** 2) * _LUT_MAX  # LUT indexed by sqrt(value)
        tone = (1.0 - np.exp(-1.4 * x)) ** (1.0 / 2.2) * 255.0
        self._lut_f = tone.astype(np.float32)
        self._lut_u8 = np.clip(np.rint(tone), 0, 255).astype(np.uint8)
        self._noise = None
        if condition.noise_sigma > 0:
            n = width * height * 3 + 4096
            self._noise = condition.noise_sigma * rng.standard_normal(n, dtype=np.float32)

    def gains(self, frame_index: int) -> np.ndarray:
        """Per-channel sensor gain ``[3]`` of a frame (slowly drifting exposure and WB)."""
        f = 2.0 * np.pi * frame_index / self._drift_period + self._drift_phase
        exposure = self._gain * (1.0 + 0.06 * np.sin(f[0]))
        wb = self._wb * (1.0 + 0.02 * np.sin(f[1:]))
        return (exposure * wb).astype(np.float32)

    def expose(self, planes: np.ndarray, frame_index: int, height: int, width: int) -> np.ndarray:
        """Linear radiance ``[3, H * W]`` float32 (r, g, b planes) -> ``[H, W, 3]`` uint8 RGB."""
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, frame_index]))
        gains = self.gains(frame_index) * np.float32(1.0 / _LUT_MAX)
        start = int(rng.integers(0, 4096))
        noise = self._noise if self._noise is not None else np.zeros(0, np.float32)
        image = np.empty((height, width, 3), np.uint8)
        _tone_map(planes, gains, self._lut_f, self._lut_u8, noise, start, image.reshape(-1, 3))
        if self.condition.particles == "rain":
            _draw_rain(image, rng)
        elif self.condition.particles == "snow":
            _draw_snow(image, rng)
        return image


@njit(cache=True, nogil=True)
def _tone_map(planes, gains, lut_f, lut_u8, noise, start, out):
    """``out[j, k]`` = tone curve of ``planes[k, j] * gains[k]`` (+ noise, if any).

    The LUT is indexed by the square root of the sensor value; the noise of channel ``k``
    at pixel ``j`` is ``noise[start + k * n + j]``; values are truncated to uint8.
    """
    n = planes.shape[1]
    top = np.float32(_LUT_SIZE - 1)
    idx = np.empty(n, np.int32)
    for k in range(3):
        gain, plane, base = gains[k], planes[k], start + k * n
        for j in range(n):  # branch-free: vectorized
            idx[j] = np.int32(min(np.sqrt(max(plane[j] * gain, np.float32(0.0))) * top, top))
        if noise.size == 0:
            for j in range(n):
                out[j, k] = lut_u8[idx[j]]
        else:
            for j in range(n):
                value = lut_f[idx[j]] + noise[base + j]
                out[j, k] = np.uint8(min(max(value, np.float32(0.0)), np.float32(255.0)))


def _draw_rain(image: np.ndarray, rng: np.random.Generator) -> None:
    """Semi-transparent slanted streaks, in place."""
    h, w = image.shape[:2]
    n = max(w * h // 900, 4)
    x0, y0 = rng.uniform(0, w, n), rng.uniform(0, h, n)
    length = rng.uniform(0.01, 0.05, n) * h
    x1, y1 = x0 + 0.15 * length, y0 + length
    lines = np.stack([np.stack([x0, y0], 1), np.stack([x1, y1], 1)], 1).astype(np.int32)
    overlay = image.copy()
    cv2.polylines(overlay, list(lines), False, (205, 210, 220), 1, cv2.LINE_AA)
    cv2.addWeighted(overlay, 0.45, image, 0.55, 0.0, dst=image)


def _draw_snow(image: np.ndarray, rng: np.random.Generator) -> None:
    """Soft white flakes of a few sizes, in place."""
    h, w = image.shape[:2]
    n = max(w * h // 600, 4)
    x, y = rng.uniform(0, w, n), rng.uniform(0, h, n)
    size = rng.choice([1, 2, 3, 5], n, p=[0.45, 0.3, 0.17, 0.08])
    overlay = image.copy()
    for s in (1, 2, 3, 5):
        sel = size == s
        pts = np.stack([x[sel], y[sel]], 1).astype(np.int32)[:, None, :]
        if len(pts):
            cv2.polylines(
                overlay, list(np.concatenate([pts, pts], 1)), False, (245, 247, 250), s, cv2.LINE_AA
            )
    cv2.addWeighted(overlay, 0.75, image, 0.25, 0.0, dst=image)
