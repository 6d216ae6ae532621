"""A compiled ``MapProjector``: the same range projections, several times faster.

The samples generator projects a dense map (~1M points, ~500k within 30 m of a camera on
a 150 m campus loop) once per sample; numpy's projection (temporaries for the camera-frame
points, bearings and pixels) then dominates a world's generation time. This subclass keeps
``MapProjector``'s grid index and crop (``candidates``) and replaces only the per-point
work with one compiled loop doing the same float64 arithmetic: camera-frame point, range,
``geometry.pixel_index``'s longitude/latitude -> pixel, nearest return per pixel. Results
equal ``MapProjector.project`` except where a point lies on a pixel border to within
rounding (``tests/test_samples.py`` checks the agreement).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..projection import MapProjector


@njit(cache=True, nogil=True)
def _nearest_returns(points, T, max_range_m, height, width, out):  # pragma: no cover (jit)
    """``out`` ``[H * W]`` (inf-initialized) <- nearest range per pixel of ``points``."""
    two_pi = 2.0 * math.pi
    for i in range(points.shape[0]):
        dx = np.float64(points[i, 0]) - T[0, 3]
        dy = np.float64(points[i, 1]) - T[1, 3]
        dz = np.float64(points[i, 2]) - T[2, 3]
        x = dx * T[0, 0] + dy * T[1, 0] + dz * T[2, 0]  # p_cam = R^T (p - t)
        y = dx * T[0, 1] + dy * T[1, 1] + dz * T[2, 1]
        z = dx * T[0, 2] + dy * T[1, 2] + dz * T[2, 2]
        r = math.sqrt(x * x + y * y + z * z)
        if not (r <= max_range_m and r > 0.0):
            continue
        lon = math.atan2(x, z)
        lat = math.atan2(-y, math.hypot(x, z))
        u = width * (0.5 + lon / two_pi)  # in [0, W]: np.mod(u, W) as two branches
        if u >= width:
            u -= width
        elif u < 0.0:
            u += width
        col = min(int(u), width - 1)
        row = min(max(int(height * (0.5 - lat / math.pi)), 0), height - 1)
        k = row * width + col
        if r < out[k]:
            out[k] = r


def _project_compiled(points, T_world_cam, max_range_m, height, width) -> np.ndarray:
    """``projection._project_candidates`` through the compiled loop: ``[height, width]``."""
    image = np.full(height * width, np.inf)
    points = np.ascontiguousarray(points)
    _nearest_returns(points, T_world_cam, float(max_range_m), int(height), int(width), image)
    image[np.isinf(image)] = 0.0
    return image.astype(np.float32).reshape(height, width)


class CompiledMapProjector(MapProjector):
    """``MapProjector`` whose per-point work runs compiled (same arguments, same result)."""

    project_candidates = staticmethod(_project_compiled)
