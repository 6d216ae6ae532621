"""Equirectangular range images of the LiDAR map, and the viewpoint perturbations around them.

A range projection renders the map points ``[N, 3]`` (world) as they would be seen from a
camera pose ``T_world_cam``: every point goes to the equirect pixel of its camera-frame
bearing (``i3dslam.geometry.pixel_index``, so pixels agree with the camera images and with
pycolmap), and each pixel keeps the range (m) of its nearest point; empty pixels are 0.

Cost: after cropping, projection is O(n) in the n points within ``max_range_m``
(``np.minimum.at`` keeps the nearest point per pixel; computing the n bearings' pixels
dominates, ~0.1 us per point). Cropping the whole map costs O(N) per call (~0.5 ms per 100k
points on 2 cores); ``MapProjector`` indexes the map once in an xy grid so that cropping
costs O(n) instead. Measured (``eval/bench_projection.py``, 64x64, 30 m, 500 m x 500 m
random maps, ~14k points in range per 1M): 1M points 8 ms plain / 2 ms ``MapProjector``;
3M points 22 ms / 5 ms.

Yaw and images: ``yaw_rotated(T, a)`` turns the camera counter-clockwise (seen from above)
by ``a`` about world up; for a gravity-aligned camera its image equals
``roll_equirect(image, a)``, a shift of the columns to the *right* by ``a W / (2 pi)``.
"""

from __future__ import annotations

import logging

import numpy as np
from scipy.spatial.transform import Rotation

from .geometry import pixel_index

logger = logging.getLogger(__name__)


def _project_candidates(
    points_world: np.ndarray,
    T_world_cam: np.ndarray,
    max_range_m: float,
    height: int,
    width: int,
) -> np.ndarray:
    """Range image ``[height, width]`` float32 of candidate points ``[n, 3]`` (world).

    Candidates may include points beyond ``max_range_m``; they are dropped here.
    """
    T = np.asarray(T_world_cam, dtype=np.float64)
    # p_cam = R^T (p - t), written for row vectors; float64 keeps pixel borders exact.
    points_cam = (points_world.astype(np.float64) - T[:3, 3]) @ T[:3, :3]
    range_m = np.sqrt(np.einsum("ij,ij->i", points_cam, points_cam))
    keep = (range_m <= max_range_m) & (range_m > 0.0)
    points_cam, range_m = points_cam[keep], range_m[keep]
    row, col = pixel_index(points_cam, width, height)
    # Nearest return per pixel. The reduction with np.minimum.at (numpy 2 fast path) takes
    # 0.03 ms for 15k points; argsort by range + np.unique(return_index=True) took 1.7 ms.
    image = np.full(height * width, np.inf)
    np.minimum.at(image, row * width + col, range_m)
    image[np.isinf(image)] = 0.0
    return image.astype(np.float32).reshape(height, width)


def _crop_box(points_world: np.ndarray, center: np.ndarray, half_size_m: float) -> np.ndarray:
    """Points ``[N, 3]`` within the axis-aligned cube of half edge ``half_size_m``."""
    # Filter axis by axis: each pass scans only the survivors of the previous one.
    out = points_world
    for axis in range(3):
        c = out[:, axis]
        keep = (c >= center[axis] - half_size_m) & (c <= center[axis] + half_size_m)
        out = np.compress(keep, out, axis=0)  # ~2x faster than boolean row indexing
    return out


def range_projection(
    map_points: np.ndarray,
    T_world_cam: np.ndarray,
    max_range_m: float = 30.0,
    height: int = 64,
    width: int = 64,
) -> np.ndarray:
    """Equirect range image of ``map_points`` ``[N, 3]`` (world) seen from ``T_world_cam``.

    Returns ``[height, width]`` float32: per pixel the range (m, from the camera centre) of
    the nearest map point whose camera-frame bearing falls in it, 0 where none does. Points
    farther than ``max_range_m`` are ignored. Pixels follow ``i3dslam.geometry.pixel_index``.
    Crops the whole map on every call (O(N)); use ``MapProjector`` for many calls.
    """
    T = np.asarray(T_world_cam, dtype=np.float64)
    candidates = _crop_box(np.asarray(map_points).reshape(-1, 3), T[:3, 3], max_range_m)
    return _project_candidates(candidates, T, max_range_m, height, width)


class MapProjector:
    """Holds a map and an xy grid index over it for fast repeated ``range_projection``.

    The map points ``[N, 3]`` (world) are reordered by grid cell (edge ``cell_size_m``), so
    that the points of a row of cells are one contiguous slice: a query gathers one slice
    per cell column within ``max_range_m`` of the camera, then crops exactly.
    """

    # (candidates [n, 3], T_world_cam [4, 4] float64, max_range_m, height, width) -> image
    project_candidates = staticmethod(_project_candidates)

    def __init__(self, map_points: np.ndarray, cell_size_m: float = 8.0) -> None:
        points = np.asarray(map_points).reshape(-1, 3)
        if cell_size_m <= 0.0:
            raise ValueError(f"cell_size_m must be positive, got {cell_size_m}")
        self.cell_size_m = float(cell_size_m)
        self.n_points = len(points)
        if not len(points):
            self.points_world = points
            self._xy_min = np.zeros(2)
            self._n_cells = np.zeros(2, dtype=np.int64)
            self._cell_start = np.zeros(1, dtype=np.int64)
            return
        self._xy_min = points[:, :2].min(axis=0).astype(np.float64)
        cell = np.floor((points[:, :2] - self._xy_min) / cell_size_m).astype(np.int64)
        self._n_cells = cell.max(axis=0) + 1
        key = cell[:, 0] * self._n_cells[1] + cell[:, 1]
        order = np.argsort(key, kind="stable")
        self.points_world = np.ascontiguousarray(points[order])
        # Points of cell c are points_world[_cell_start[c] : _cell_start[c + 1]].
        self._cell_start = np.searchsorted(key[order], np.arange(self._n_cells.prod() + 1))

    def candidates(self, center_world: np.ndarray, radius_m: float) -> np.ndarray:
        """Map points ``[n, 3]`` (world) within the xy cells touching the square of half
        edge ``radius_m`` around ``center_world`` ``[3]``, cropped to the cube around it."""
        if not self.n_points:
            return self.points_world
        lo = np.floor((center_world[:2] - radius_m - self._xy_min) / self.cell_size_m)
        hi = np.floor((center_world[:2] + radius_m - self._xy_min) / self.cell_size_m)
        lo = np.maximum(lo.astype(np.int64), 0)
        hi = np.minimum(hi.astype(np.int64), self._n_cells - 1)
        if np.any(hi < lo):
            return self.points_world[:0]
        ny = self._n_cells[1]
        slices = [
            self.points_world[
                self._cell_start[cx * ny + lo[1]] : self._cell_start[cx * ny + hi[1] + 1]
            ]
            for cx in range(lo[0], hi[0] + 1)
        ]
        return _crop_box(np.concatenate(slices), center_world, radius_m)

    def project(
        self,
        T_world_cam: np.ndarray,
        max_range_m: float = 30.0,
        height: int = 64,
        width: int = 64,
    ) -> np.ndarray:
        """Same as ``range_projection(map_points, T_world_cam, ...)``: ``[height, width]``."""
        T = np.ascontiguousarray(T_world_cam, dtype=np.float64)
        return self.project_candidates(
            self.candidates(T[:3, 3], max_range_m), T, max_range_m, height, width
        )


# --------------------------------------------------------------------------- viewpoints


def yaw_rotated(T_world_cam: np.ndarray, yaw_rad: float) -> np.ndarray:
    """Pose ``[4, 4]`` turned by ``yaw_rad`` about world ``+z`` through the camera centre.

    Positive yaw turns the camera counter-clockwise seen from above (to its left); the
    camera centre stays where it is.
    """
    T = np.array(T_world_cam, dtype=np.float64)
    T[:3, :3] = Rotation.from_euler("z", yaw_rad).as_matrix() @ T[:3, :3]
    return T


def translated(T_world_cam: np.ndarray, offset_world_m: np.ndarray) -> np.ndarray:
    """Pose ``[4, 4]`` with its centre moved by ``offset_world_m`` ``[3]`` (world frame)."""
    T = np.array(T_world_cam, dtype=np.float64)
    T[:3, 3] += np.asarray(offset_world_m, dtype=np.float64).reshape(3)
    return T


def perturbed_poses(
    T_world_cam: np.ndarray,
    yaw_deg_choices: list[float] | np.ndarray,
    max_offset_m: float,
    rng: np.random.Generator,
    n: int,
) -> np.ndarray:
    """``n`` viewpoints around ``T_world_cam`` ``[4, 4]`` -> poses ``[n, 4, 4]``.

    Each is ``translated(yaw_rotated(T, yaw), offset)``: ``yaw`` drawn uniformly from
    ``yaw_deg_choices`` (degrees), ``offset`` horizontal (world z unchanged) and uniform
    over the disc of radius ``max_offset_m``. The two steps commute.
    """
    yaw_deg = rng.choice(np.asarray(yaw_deg_choices, dtype=np.float64), size=n)
    radius_m = max_offset_m * np.sqrt(rng.uniform(0.0, 1.0, size=n))
    angle_rad = rng.uniform(0.0, 2.0 * np.pi, size=n)
    offsets = np.stack([radius_m * np.cos(angle_rad), radius_m * np.sin(angle_rad), np.zeros(n)], 1)
    return np.stack(
        [
            translated(yaw_rotated(T_world_cam, np.radians(y)), o)
            for y, o in zip(yaw_deg, offsets, strict=True)
        ]
    ).reshape(n, 4, 4)


def roll_equirect(image: np.ndarray, yaw_rad: float, col_axis: int = 1) -> np.ndarray:
    """Rotate an equirect image about the vertical axis by a circular shift of its columns.

    Columns move right (towards larger ``u``) by ``round(yaw_rad * W / (2 pi))``, with ``W``
    the size of ``col_axis``. The default ``1`` is the column axis of both ``[H, W]`` and
    ``[H, W, C]`` images; pass ``-1`` for channel-first or batched ``[..., H, W]``. For a
    gravity-aligned camera this is the image seen from ``yaw_rotated(T_world_cam, yaw_rad)``
    (turning the camera left moves the world to the right in its image); it is exact when
    the shift is a whole number of pixels, otherwise rounded to the nearest one.
    """
    width = image.shape[col_axis]
    shift = yaw_rad * width / (2.0 * np.pi)
    shift_px = int(round(shift))
    if abs(shift - shift_px) > 1e-6:
        logger.debug("roll_equirect: shift of %.3f px rounded to %d", shift, shift_px)
    return np.roll(image, shift_px, axis=col_axis)
