"""Primary rays of the equirect renderer, without the sky that cannot hit anything.

About a third of an outdoor frame is open sky, and Embree spends ~20 % of its time on
those rays. ``PrimaryRays`` casts only rays that may hit: a ray is skipped when its
elevation is above a conservative skyline, so the skipped pixels are exactly those that
would have missed (the image does not change).

* Once per renderer, the geometry's top heights are binned into a ``cell_m`` grid (max
  vertex height of every triangle whose xy bounding box touches the cell).
* Per frame, each cell above the camera bounds the elevation of anything in it by
  ``atan((z_max - z_cam) / distance to the cell)`` over the azimuths it subtends: the
  skyline is the maximum per azimuth sector (``_N_SECTORS`` of them).
* The image is split into tiles of pixel centres; a tile is skipped when the lowest
  elevation of its bearing cone is above the skyline over the cone's azimuth range.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .mesh import TriangleMesh

_N_SECTORS = 256
_MARGIN_RAD = 2e-3  # angular slack on every bound (Embree's hit tolerance is far smaller)
_TILE = (8, 16)  # rows, columns of one culling tile


class PrimaryRays:
    """Builds the rays ``[M, 6]`` float32 (origin, direction; world) of the pixel centres of
    a ``width`` x ``height`` equirect camera that may hit ``meshes``, and their pixels.

    ``bearings`` ``[H * W, 3]`` float32 are the pixel-centre bearings (camera frame).
    """

    def __init__(
        self,
        meshes: list[TriangleMesh],
        bearings: np.ndarray,
        width: int,
        height: int,
        cell_m: float = 1.0,
    ) -> None:
        self._bearings, self._width, self._height = bearings, width, height
        self._cell_m = cell_m
        tri_xyz = np.concatenate([m.vertices[m.triangles] for m in meshes]).astype(np.float64)
        lo, hi = tri_xyz.min(axis=1), tri_xyz.max(axis=1)  # [T, 3] bounding boxes
        self._origin_xy = lo[:, :2].min(axis=0) - cell_m
        n_xy = np.ceil((hi[:, :2].max(axis=0) - self._origin_xy) / cell_m).astype(np.int64) + 1
        self._top_z = _height_grid(
            lo[:, :2], hi[:, :2], hi[:, 2], self._origin_xy, cell_m, int(n_xy[0]), int(n_xy[1])
        )
        self._tile_dir, self._tile_radius = _tile_cones(
            bearings.reshape(height, width, 3).astype(np.float64), *_TILE
        )

    def cast_set(self, T_world_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """-> (rays ``[M, 6]`` float32, pixel index ``[M]`` int32 of each ray, row-major
        within each band of tile rows) for camera pose ``T_world_cam`` ``[4, 4]``."""
        T = np.asarray(T_world_cam, np.float64)
        skyline = _skyline(self._top_z, self._origin_xy, self._cell_m, T[:3, 3], _N_SECTORS)
        keep = _keep_tiles(T[:3, :3], self._tile_dir, self._tile_radius, skyline)
        return _build_rays(
            T[:3, :3].astype(np.float32),
            T[:3, 3].astype(np.float32),
            self._bearings,
            keep,
            self._width,
            self._height,
            *_TILE,
        )


@njit(cache=True)
def _height_grid(xy_min, xy_max, z_max, origin_xy, cell_m, nx, ny):
    """``[ny, nx]`` max height of the triangles (xy bounding boxes ``xy_min``, ``xy_max``
    ``[T, 2]``, top ``z_max`` ``[T]``) touching each cell; ``-inf`` where none does."""
    top = np.full((ny, nx), -np.inf)
    for t in range(z_max.size):
        i0 = int((xy_min[t, 0] - origin_xy[0]) // cell_m)
        i1 = int((xy_max[t, 0] - origin_xy[0]) // cell_m)
        j0 = int((xy_min[t, 1] - origin_xy[1]) // cell_m)
        j1 = int((xy_max[t, 1] - origin_xy[1]) // cell_m)
        for j in range(j0, j1 + 1):
            for i in range(i0, i1 + 1):
                top[j, i] = max(top[j, i], z_max[t])
    return top


@njit(cache=True)
def _tile_cones(bearings, tile_h, tile_w):
    """Per tile of ``bearings`` ``[H, W, 3]``: unit mean direction ``[n_ty, n_tx, 3]`` and
    the largest angle (rad) between it and any of the tile's bearings ``[n_ty, n_tx]``."""
    h, w = bearings.shape[0], bearings.shape[1]
    n_ty, n_tx = (h + tile_h - 1) // tile_h, (w + tile_w - 1) // tile_w
    centre, radius = np.zeros((n_ty, n_tx, 3)), np.zeros((n_ty, n_tx))
    for ty in range(n_ty):
        for tx in range(n_tx):
            r0, r1 = ty * tile_h, min((ty + 1) * tile_h, h)
            q0, q1 = tx * tile_w, min((tx + 1) * tile_w, w)
            cx = cy = cz = 0.0
            for r in range(r0, r1):
                for q in range(q0, q1):
                    cx, cy, cz = (
                        cx + bearings[r, q, 0],
                        cy + bearings[r, q, 1],
                        cz + bearings[r, q, 2],
                    )
            norm = np.sqrt(cx * cx + cy * cy + cz * cz)
            cx, cy, cz = cx / norm, cy / norm, cz / norm
            worst = 1.0
            for r in range(r0, r1):
                for q in range(q0, q1):
                    dot = cx * bearings[r, q, 0] + cy * bearings[r, q, 1] + cz * bearings[r, q, 2]
                    worst = min(worst, dot)
            centre[ty, tx, 0], centre[ty, tx, 1], centre[ty, tx, 2] = cx, cy, cz
            radius[ty, tx] = np.arccos(min(max(worst, -1.0), 1.0))
    return centre, radius


@njit(cache=True, nogil=True)
def _sector(azimuth_rad, n_sectors):
    return int(np.floor((azimuth_rad + np.pi) / (2.0 * np.pi) * n_sectors))


@njit(cache=True, nogil=True)
def _skyline(top_z, origin_xy, cell_m, cam, n_sectors):
    """``[n_sectors]`` upper bound of tan(elevation) of any geometry seen from ``cam`` per
    azimuth sector (``0``: nothing rises above the camera there)."""
    skyline = np.zeros(n_sectors)
    half_diag = cell_m * np.sqrt(0.5)
    for j in range(top_z.shape[0]):
        for i in range(top_z.shape[1]):
            rise = top_z[j, i] - cam[2]
            if rise <= 0.0:
                continue
            x0, y0 = origin_xy[0] + i * cell_m, origin_xy[1] + j * cell_m
            dx = max(x0 - cam[0], 0.0, cam[0] - (x0 + cell_m))  # to the nearest point
            dy = max(y0 - cam[1], 0.0, cam[1] - (y0 + cell_m))
            tan_el = rise / max(np.sqrt(dx * dx + dy * dy), 1e-9)
            cx, cy = x0 + 0.5 * cell_m - cam[0], y0 + 0.5 * cell_m - cam[1]
            dist = np.sqrt(cx * cx + cy * cy)
            if dist <= half_diag * 1.01:  # the camera may be inside: all azimuths
                s0, s1 = 0, n_sectors - 1
            else:
                half = np.arcsin(half_diag / dist) + _MARGIN_RAD
                azimuth = np.arctan2(cy, cx)
                s0, s1 = _sector(azimuth - half, n_sectors), _sector(azimuth + half, n_sectors)
            for s in range(s0, s1 + 1):
                k = s % n_sectors
                skyline[k] = max(skyline[k], tan_el)
    return skyline


@njit(cache=True, nogil=True)
def _keep_tiles(R, tile_dir, tile_radius, skyline):
    """``[n_ty, n_tx]`` bool: False where no bearing of the tile (camera frame; world
    direction ``R @ b``) can rise to the skyline."""
    n_ty, n_tx = tile_radius.shape
    n_sectors = skyline.size
    keep = np.ones((n_ty, n_tx), np.bool_)
    top = 0.0
    for s in range(n_sectors):
        top = max(top, skyline[s])
    for ty in range(n_ty):
        for tx in range(n_tx):
            c = tile_dir[ty, tx]
            up = R[2, 0] * c[0] + R[2, 1] * c[1] + R[2, 2] * c[2]
            elevation = np.arcsin(min(max(up, -1.0), 1.0))
            radius = tile_radius[ty, tx] + _MARGIN_RAD
            lowest = elevation - radius
            if lowest <= 0.0:
                continue
            bound = top
            if elevation + radius < 0.5 * np.pi:  # the cone leaves out the zenith
                x = R[0, 0] * c[0] + R[0, 1] * c[1] + R[0, 2] * c[2]
                y = R[1, 0] * c[0] + R[1, 1] * c[1] + R[1, 2] * c[2]
                half = np.arcsin(min(np.sin(radius) / np.cos(elevation), 1.0)) + _MARGIN_RAD
                azimuth = np.arctan2(y, x)
                bound = 0.0
                for s in range(
                    _sector(azimuth - half, n_sectors), _sector(azimuth + half, n_sectors) + 1
                ):
                    bound = max(bound, skyline[s % n_sectors])
            keep[ty, tx] = np.tan(lowest) <= bound
    return keep


@njit(cache=True, nogil=True)
def _build_rays(R, origin, bearings, keep, width, height, tile_h, tile_w):
    """Rays from ``origin`` ``[3]`` along ``R @ b`` (``R`` ``[3, 3]`` float32, world from
    camera) for the bearings ``b`` of the kept tiles -> (rays ``[M, 6]``, pixels ``[M]``)."""
    n_ty, n_tx = keep.shape
    n = 0
    for ty in range(n_ty):
        rows = min((ty + 1) * tile_h, height) - ty * tile_h
        for tx in range(n_tx):
            if keep[ty, tx]:
                n += rows * (min((tx + 1) * tile_w, width) - tx * tile_w)
    rays, pix = np.empty((n, 6), np.float32), np.empty(n, np.int32)
    m = 0
    for ty in range(n_ty):
        for r in range(ty * tile_h, min((ty + 1) * tile_h, height)):
            for tx in range(n_tx):
                if not keep[ty, tx]:
                    continue
                for q in range(tx * tile_w, min((tx + 1) * tile_w, width)):
                    p = r * width + q
                    bx, by, bz = bearings[p, 0], bearings[p, 1], bearings[p, 2]
                    for k in range(3):
                        rays[m, k] = origin[k]
                        rays[m, 3 + k] = R[k, 0] * bx + R[k, 1] * by + R[k, 2] * bz
                    pix[m] = p
                    m += 1
    return rays, pix
