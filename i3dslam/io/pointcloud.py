"""LiDAR maps in: PCD, PLY (open3d), LAS/LAZ (laspy), E57 (pye57), XYZ text -> ``map/map.pcd``.

::

    MAP.{las,laz} --laspy, chunk by chunk--+
    MAP.e57       --pye57, scan by scan----+--> T_world_map --> voxel centroids --> map.pcd
    MAP.{pcd,ply} --open3d-----------------+    (--transform)   (merged per chunk)
    MAP.{xyz,txt,csv} --numpy, by lines----+

The readers are in ``i3dslam.io.map_readers``.

Points stream through in chunks of ``chunk_points``: only one chunk and the running voxel
sums are in memory, so a cloud larger than RAM imports as long as its voxels fit.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ..dataset import DatasetWriter
from ..errors import DataError
from ..geometry import read_tum, transform_points
from ..map_io import write_map_pcd
from ..progress import NoProgress, Progress
from ..sim.lidar import voxel_keys
from .map_readers import DEFAULT_CHUNK_POINTS, MAP_SUFFIXES, iter_point_chunks

__all__ = ["MAP_SUFFIXES", "import_map", "iter_point_chunks", "read_transform", "voxelize_chunks"]

log = logging.getLogger(__name__)

FLOAT32_STEP_WARN_M = 1e-3  # float32 steps exceed 1 mm beyond 16 km from the origin
KEY_BITS = 21  # bits per voxel index in a packed key (``i3dslam.sim.lidar.voxel_keys``)


def read_transform(path: Path) -> np.ndarray:
    """A rigid ``T_world_map`` ``[4, 4]`` from a text file of 4 rows of 4 numbers."""
    path = Path(path)
    try:
        T = np.loadtxt(path, dtype=np.float64, ndmin=2)
    except (OSError, ValueError) as exc:
        raise DataError(f"{path}: not a 4x4 matrix of numbers ({exc})") from None
    if T.shape != (4, 4):
        raise DataError(f"{path}: expected a 4x4 matrix, got {T.shape[0]}x{T.shape[1]}")
    R = T[:3, :3]
    if not np.allclose(T[3], [0, 0, 0, 1]) or not np.allclose(R @ R.T, np.eye(3), atol=1e-4):
        raise DataError(
            f"{path}: not a rigid transform (rotation not orthonormal or last row not 0 0 0 1)"
        )
    return T


def _compact(keys: np.ndarray) -> tuple[np.ndarray, int]:
    """Packed voxel keys ``[N]`` -> the same order as mixed-radix codes over the chunk's own
    index box (``(x * ny + y) * nz + z`` from its minimum corner) and their bit length."""
    mask = (1 << KEY_BITS) - 1
    axes = [(keys >> (2 * KEY_BITS)) & mask, (keys >> KEY_BITS) & mask, keys & mask]
    code, size = np.zeros(len(keys), np.int64), 1
    for axis in axes:
        lo, n = axis.min(), int(axis.max() - axis.min()) + 1
        code *= n
        code += axis - lo
        size *= n
    return code, (size - 1).bit_length()


def _sort_order(keys: np.ndarray) -> np.ndarray:
    """``np.argsort(keys, kind="stable")`` without argsort: when compact keys and point
    indices fit one int64 together, ``code << bits | index`` goes through ``np.sort`` (SIMD,
    ~4x faster than argsort on int64) and the indices come back from the low bits."""
    n = len(keys)
    if not n:
        return np.zeros(0, np.int64)
    code, code_bits = _compact(keys)
    index_bits = max(1, (n - 1).bit_length())
    if code_bits + index_bits > 62:
        return np.argsort(keys, kind="stable")
    code <<= index_bits
    code |= np.arange(n, dtype=np.int64)
    code.sort()
    return code & ((1 << index_bits) - 1)


def _reduce_voxels(keys: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One chunk -> its sorted unique voxel ``keys`` ``[K]`` and ``[K, 4]`` float64 rows of
    point sums (x, y, z) and point count (exact in float64 up to 2**53)."""
    order = _sort_order(keys)  # deterministic for equal input, so sums are too
    keys = keys[order]
    rows = np.empty((len(keys), 4))
    rows[:, :3] = points[order]
    rows[:, 3] = 1.0
    starts = np.flatnonzero(np.concatenate([[True], keys[1:] != keys[:-1]]))
    return keys[starts], np.add.reduceat(rows, starts, axis=0)


def _merge_sorted(grid, chunk):
    """Merge a reduced chunk into the running sorted grid ``(keys, rows)``: voxels seen
    before get the chunk's rows added, new ones are placed in key order (one pass that
    writes both into a new array, instead of ``np.insert``)."""
    keys, rows = grid
    chunk_keys, chunk_rows = chunk
    pos = np.searchsorted(keys, chunk_keys)
    seen = pos < len(keys)
    seen[seen] = keys[pos[seen]] == chunk_keys[seen]
    rows[pos[seen]] += chunk_rows[seen]  # positions are unique: no lost updates
    new = ~seen
    dest = pos[new] + np.arange(np.count_nonzero(new))  # where the new voxels land
    old = np.ones(len(keys) + len(dest), bool)
    old[dest] = False
    merged_keys = np.empty(len(old), np.int64)
    merged_keys[dest], merged_keys[old] = chunk_keys[new], keys
    merged_rows = np.empty((len(old), 4))
    merged_rows[dest], merged_rows[old] = chunk_rows[new], rows
    return merged_keys, merged_rows


def voxelize_chunks(
    chunks: Iterator[np.ndarray],
    voxel_m: float,
    source: Path,
    T_world_map: np.ndarray | None = None,
    advance=None,
) -> tuple[np.ndarray, int]:
    """Voxel centroids ``[M, 3]`` float32 of all chunks (in voxel order: x, then y, then z
    voxel index), and the number of finite input points. Each chunk is reduced to its voxels
    and merged into the running sorted sums as it comes (memory: the voxels plus a chunk)."""
    grid = (np.zeros(0, np.int64), np.zeros((0, 4)))
    n_points = 0
    for chunk in chunks:
        finite = np.isfinite(chunk).all(axis=1)
        if not finite.all():
            chunk = chunk[finite]
        if T_world_map is not None:
            chunk = transform_points(T_world_map, chunk)
        try:
            chunk_keys = voxel_keys(chunk, voxel_m)
        except ValueError as exc:
            raise DataError(f"{source}: {exc}; {_recentre_hint(chunk)}") from None
        if len(chunk):
            grid = _merge_sorted(grid, _reduce_voxels(chunk_keys, chunk))
        n_points += len(chunk)
        if advance is not None:
            advance(len(chunk))
    if not n_points:
        raise DataError(f"{source}: no finite points")
    centroids = grid[1][:, :3] / grid[1][:, 3:]
    step_m = float(np.spacing(np.float32(np.abs(centroids).max())))
    if step_m > FLOAT32_STEP_WARN_M:  # e.g. UTM coordinates: 0.5 m steps at 5e6 m
        log.warning(
            "%s: map.pcd stores float32: at %.0f m from the origin points keep only %.1f mm "
            "steps; %s",
            source,
            np.abs(centroids).max(),
            1e3 * step_m,
            _recentre_hint(centroids),
        )
    return centroids.astype(np.float32), n_points


def _recentre_hint(points: np.ndarray) -> str:
    """What to pass to bring ``points`` ``[n, 3]`` near the origin (a whole-km shift)."""
    shift_m = -np.round(np.median(points, axis=0), -3)
    return (
        "move the origin near the map with --transform: a 4x4 matrix with translation "
        + " ".join(f"{x:.0f}" for x in shift_m + 0.0)
    )


def import_map(
    map_file: Path,
    out_dir: Path,
    voxel_m: float = 0.1,
    transform: Path | None = None,
    lidar_poses: Path | None = None,
    chunk_points: int = DEFAULT_CHUNK_POINTS,
    progress: Progress | None = None,
) -> Path:
    """Import ``map_file`` as ``out_dir/map/map.pcd`` (voxel centroids of edge ``voxel_m``,
    moved by ``transform`` = ``T_world_map``) -> the written map path.

    ``lidar_poses`` (TUM, the file's frame) is the traversal map keyframes are rendered
    along; it is moved by the same transform into ``map/lidar_poses.tum``.
    """
    if voxel_m <= 0:
        raise ValueError(f"voxel_m must be positive, got {voxel_m}")
    map_file = Path(map_file)
    T_world_map = None if transform is None else read_transform(transform)
    traj = None if lidar_poses is None else read_tum(lidar_poses)
    advance = (progress or NoProgress()).task(f"import {map_file.name}", 0)
    points, n_points = voxelize_chunks(
        iter_point_chunks(map_file, chunk_points), voxel_m, map_file, T_world_map, advance
    )
    writer = DatasetWriter(out_dir)
    if traj is not None:
        if T_world_map is not None:
            traj.T_world_cam = T_world_map @ traj.T_world_cam
        path = writer.write_map(points, traj)
    else:
        path = write_map_pcd(Path(out_dir) / "map" / "map.pcd", points)
    log.info("map %s: %d points -> %d voxels of %.3f m", map_file, n_points, len(points), voxel_m)
    return path
