"""Map keyframes: where range projections of the offline map are rendered for the database.

Two sources:

* ``trajectory``: on the mapping traversal (the places the map is known to be observed
  from), about every ``spacing_m`` metres, each looking along the LiDAR's forward axis, raised
  or lowered to the height the query camera is carried at (``camera_height_offset_m``): a
  projection from 20 cm higher sees the ground and kerbs at other rows than the camera does.
* ``grid`` (a surveyed map without a trajectory, ``grid_keyframe_poses``): on the map's
  walkable ground about every ``spacing_m`` in x and y, at the camera's carrying height,
  yaw 0 (the descriptor is yaw-invariant; re-ranking finds the yaw)::

      points --cell keys--> lowest dense z per cell (ground) --free column above?--> walkable
      cells --one per spacing bin--> T_world_key at ground + camera_height_m
"""

from __future__ import annotations

import logging

import numpy as np
from pydantic import Field

from ..config import StrictModel
from ..errors import ConfigError, DataError
from ..geometry import T_LIDAR_CAM, Trajectory

logger = logging.getLogger(__name__)


class GridKeyframeConfig(StrictModel):
    """Map keyframes on the map's walkable ground (``grid_keyframe_poses``)."""

    spacing_m: float = Field(1.0, gt=0, description="keyframe spacing in x and y")
    camera_height_m: float = Field(1.6, gt=0, description="carrying height above the ground")
    cell_m: float = Field(0.5, gt=0, description="ground analysis cell edge")
    min_ground_points: int = Field(3, ge=1, description="points within ground_band_m: ground")
    ground_band_m: float = Field(0.15, gt=0, description="thickness of the ground layer")
    clearance_margin_m: float = Field(0.3, ge=0, description="free space above the camera")
    max_from_ground_m: float | None = Field(
        None, gt=0, description="only ground at most this far above the map's lowest ground"
    )
    wall_clearance_m: float = Field(0.5, ge=0, description="away from blocked cells")
    max_step_m: float = Field(0.3, gt=0, description="ground step between walkable neighbours")
    max_keyframes: int = Field(20000, ge=1, description="more keyframes than this: an error")


def spaced_frame_indices(positions_xyz: np.ndarray, spacing_m: float) -> np.ndarray:
    """Indices ``[K]`` of frames about every ``spacing_m`` of travelled distance (first
    frame always included) along positions ``[N, 3]`` (world, m)."""
    if len(positions_xyz) == 0:
        return np.zeros(0, dtype=np.int64)
    step = np.linalg.norm(np.diff(positions_xyz, axis=0), axis=1)
    travelled = np.concatenate([[0.0], np.cumsum(step)])
    keep, last = [0], 0.0
    for i in range(1, len(travelled)):
        if travelled[i] - last >= spacing_m - 1e-9:
            keep.append(i)
            last = travelled[i]
    return np.asarray(keep, dtype=np.int64)


def map_keyframe_poses(
    lidar_poses: Trajectory, spacing_m: float = 1.0, height_offset_m: float = 0.0
) -> np.ndarray:
    """``T_world_key`` ``[K, 4, 4]`` (camera convention) every ``spacing_m`` along the mapping
    traversal ``lidar_poses`` (``T_world_lidar``), ``height_offset_m`` above it (world z);
    always includes the first pose."""
    keep = spaced_frame_indices(lidar_poses.positions_xyz, spacing_m)
    T_world_key = lidar_poses.T_world_cam[keep] @ T_LIDAR_CAM
    T_world_key[:, 2, 3] += height_offset_m
    return T_world_key


def camera_height_offset_m(
    lidar_poses: Trajectory, camera_trajectories: list[Trajectory], max_horizontal_m: float = 2.0
) -> float:
    """Median height (world z, m) of the camera poses ``camera_trajectories`` (``T_world_cam``,
    e.g. the train traversals' ground truth) above the mapping traversal pose nearest each
    of them horizontally, within ``max_horizontal_m``; 0 when none is that near."""
    from scipy.spatial import cKDTree

    tree = cKDTree(lidar_poses.positions_xyz[:, :2])
    dz = []
    for traj in camera_trajectories:
        p = traj.positions_xyz
        dist, nearest = tree.query(p[:, :2], distance_upper_bound=max_horizontal_m)
        near = np.isfinite(dist)
        dz.append(p[near, 2] - lidar_poses.positions_xyz[nearest[near], 2])
    dz = np.concatenate(dz) if dz else np.zeros(0)
    return float(np.median(dz)) if len(dz) else 0.0


def ground_cells(
    points_xyz: np.ndarray, config: GridKeyframeConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Walkable ground of a map ``points_xyz`` ``[M, 3]`` (world, m) on cells of ``cell_m``.

    Ground of a cell: the lowest z with at least ``min_ground_points`` points within
    ``ground_band_m`` above it (isolated low outliers are skipped). Walkable: no point of the
    cell between the ground layer and ``camera_height_m + clearance_margin_m`` above the
    ground (not inside a building or under a tree), no such blocked cell within
    ``wall_clearance_m`` (a camera is not carried against a wall), and, with
    ``max_from_ground_m``, ground at most that far above the lowest ground found. Only the
    largest region of walkable cells joined by steps of at most ``max_step_m`` is kept: a
    roof or a canopy seen from above is free too, but no step leads onto it.
    Returns ``(cell_ij [C, 2] int64, ground_z [C], walkable [C] bool)`` for every cell with
    ground.
    """
    xyz = np.asarray(points_xyz, dtype=np.float64)
    ij = np.floor(xyz[:, :2] / config.cell_m).astype(np.int64)
    cells, cell_of = np.unique(ij, axis=0, return_inverse=True)
    cell_of = cell_of.ravel()
    order = np.lexsort((xyz[:, 2], cell_of))  # by cell, then z
    cell_sorted, z_sorted = cell_of[order], xyz[order, 2]
    k = config.min_ground_points - 1
    dense = np.zeros(len(order), dtype=bool)
    if len(order) > k:  # the k-th point above is in the same cell and within the band
        dense[: len(order) - k] = (cell_sorted[k:] == cell_sorted[: len(order) - k]) & (
            z_sorted[k:] - z_sorted[: len(order) - k] <= config.ground_band_m
        )
    ground_z = np.full(len(cells), np.inf)
    np.minimum.at(ground_z, cell_sorted[dense], z_sorted[dense])
    has_ground = np.isfinite(ground_z)
    above_m = xyz[:, 2] - ground_z[cell_of]
    ceiling_m = config.camera_height_m + config.clearance_margin_m
    blocked = np.zeros(len(cells), dtype=bool)
    in_column = (above_m > config.ground_band_m) & (above_m <= ceiling_m)
    blocked[cell_of[in_column]] = True
    walkable = has_ground & ~_near(cells, blocked, config.wall_clearance_m / config.cell_m)
    if config.max_from_ground_m is not None and has_ground.any():
        walkable &= ground_z <= ground_z[has_ground].min() + config.max_from_ground_m
    cells, ground_z, walkable = cells[has_ground], ground_z[has_ground], walkable[has_ground]
    walkable[walkable] = _largest_region(cells[walkable], ground_z[walkable], config.max_step_m)
    return cells, ground_z, walkable


def _near(cells: np.ndarray, mask: np.ndarray, radius_cells: float) -> np.ndarray:
    """``[C]``: whether a cell of ``cells`` ``[C, 2]`` is within ``radius_cells`` (centre to
    centre) of a cell where ``mask`` ``[C]`` holds."""
    from scipy.ndimage import binary_dilation

    r = int(np.floor(radius_cells))
    if r == 0 or not mask.any():
        return mask.copy()
    ij = cells - cells.min(axis=0)
    raster = np.zeros(ij.max(axis=0) + 1, dtype=bool)
    raster[ij[mask, 0], ij[mask, 1]] = True
    di, dj = np.mgrid[-r : r + 1, -r : r + 1]
    raster = binary_dilation(raster, structure=di**2 + dj**2 <= radius_cells**2)
    return raster[ij[:, 0], ij[:, 1]]


def _largest_region(cells: np.ndarray, ground_z: np.ndarray, max_step_m: float) -> np.ndarray:
    """Mask ``[C]`` of the largest 4-connected region of ``cells`` ``[C, 2]`` whose neighbours'
    ``ground_z`` differ by at most ``max_step_m``."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    if len(cells) == 0:
        return np.zeros(0, dtype=bool)
    lo = cells.min(axis=0)
    ij = cells - lo
    width = int(ij[:, 1].max()) + 2
    key = ij[:, 0] * width + ij[:, 1]  # np.unique sorted cells by (i, j): keys ascend
    edges = []
    for step in (width, 1):  # the neighbour at i + 1, then at j + 1
        at = np.minimum(np.searchsorted(key, key + step), len(key) - 1)
        ok = (key[at] == key + step) & (np.abs(ground_z[at] - ground_z) <= max_step_m)
        edges.append(np.stack([np.flatnonzero(ok), at[ok]]))
    a, b = np.concatenate(edges, axis=1)
    graph = coo_matrix((np.ones(len(a)), (a, b)), shape=(len(key), len(key)))
    _, label = connected_components(graph, directed=False)
    return label == np.bincount(label).argmax()


def grid_keyframe_poses(points_xyz: np.ndarray, config: GridKeyframeConfig) -> np.ndarray:
    """``T_world_key`` ``[K, 4, 4]`` (camera convention, yaw 0: looking along world x) on the
    walkable ground of the map ``points_xyz`` ``[M, 3]``: per ``spacing_m`` bin in x and y
    the walkable cell nearest the bin centre, ``camera_height_m`` above its ground.
    ``DataError`` when no walkable ground is found, ``ConfigError`` past ``max_keyframes``."""
    cells, ground_z, walkable = ground_cells(points_xyz, config)
    if not walkable.any():
        raise DataError(
            f"no walkable ground in the map ({len(cells)} cells with ground, none with "
            f"{config.camera_height_m + config.clearance_margin_m:.2f} m free above it)"
        )
    centre_xy = (cells[walkable] + 0.5) * config.cell_m
    z = ground_z[walkable]
    bins = np.floor(centre_xy / config.spacing_m).astype(np.int64)
    off_m = np.linalg.norm(centre_xy - (bins + 0.5) * config.spacing_m, axis=1)
    order = np.lexsort((off_m, bins[:, 1], bins[:, 0]))  # per bin, nearest its centre first
    b = bins[order]
    first = np.ones(len(b), dtype=bool)
    first[1:] = np.any(b[1:] != b[:-1], axis=1)
    keep = order[first]
    if len(keep) > config.max_keyframes:
        raise ConfigError(
            f"{len(keep)} grid keyframes at --spacing {config.spacing_m} m exceed "
            f"--max-keyframes {config.max_keyframes}: raise either"
        )
    T_world_key = np.repeat(T_LIDAR_CAM[None], len(keep), axis=0)
    T_world_key[:, :2, 3] = centre_xy[keep]
    T_world_key[:, 2, 3] = z[keep] + config.camera_height_m
    logger.info(
        "grid keyframes: %d of %d ground cells walkable, %d keyframes every %.2f m",
        int(walkable.sum()),
        len(cells),
        len(keep),
        config.spacing_m,
    )
    return T_world_key
