"""VLP-16-like spinning LiDAR simulator and the prior map it accumulates.

Lidar frame
-----------
``x`` forward, ``y`` left, ``z`` up (the usual Velodyne/ROS convention; *not* the camera
frame). A pose ``T_world_lidar`` ``[4, 4]`` maps lidar-frame points to the world. Beam ``b``
points at elevation ``elevations_rad[b]`` (positive up) and azimuth ``azimuths_rad[k]``,
measured counter-clockwise from ``+x`` about ``+z``::

    d = (cos(el) cos(az), cos(el) sin(az), sin(el))

The map (``map/map.pcd``) is every scan of the mapping traversal transformed to the world,
voxel-downsampled (one centroid per occupied voxel) and sorted lexicographically, so that
one seed always gives the same bytes.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import numpy as np

from ..config import LidarConfig
from ..geometry import transform_points
from .mesh import TriangleMesh

logger = logging.getLogger(__name__)

# Voxel keys pack three signed 21-bit voxel indices into one int64.
_KEY_BITS = 21
_KEY_OFFSET = 1 << (_KEY_BITS - 1)
# Scans are merged into the running voxel sums in chunks of this many points (bounded memory).
_MERGE_CHUNK_POINTS = 2_000_000


def raycasting_scene(meshes: list[TriangleMesh]):
    """An ``open3d.t.geometry.RaycastingScene`` holding ``meshes`` (world frame).

    Empty meshes are skipped (open3d rejects them), so a hit's geometry id is the index of
    its mesh among the non-empty ones.
    """
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    for mesh in meshes:
        if mesh.n_triangles:
            scene.add_triangles(mesh.to_open3d())
    return scene


class SpinningLidar:
    """A multi-beam spinning LiDAR: one full revolution per ``scan``, first return per ray.

    Rays are precomputed once: ``directions_lidar`` ``[n_beams * n_azimuths, 3]`` float32
    unit vectors in the lidar frame, beam-major (ray ``b * n_azimuths + k`` is beam ``b``,
    azimuth ``k``). A ray returns a point when it hits geometry at a true range in
    ``[min_range_m, max_range_m]``; its measured range gets Gaussian noise of std
    ``range_noise_m`` along the ray. Rays into the sky or beyond ``max_range_m`` return
    nothing.
    """

    def __init__(
        self,
        n_beams: int = 16,
        min_elevation_deg: float = -15.0,
        max_elevation_deg: float = 15.0,
        azimuth_resolution_deg: float = 0.2,
        min_range_m: float = 0.5,
        max_range_m: float = 100.0,
        range_noise_m: float = 0.03,
    ) -> None:
        if n_beams < 1 or azimuth_resolution_deg <= 0.0:
            raise ValueError("need n_beams >= 1 and azimuth_resolution_deg > 0")
        if not 0.0 <= min_range_m < max_range_m:
            raise ValueError(
                f"need 0 <= min_range_m < max_range_m, got {min_range_m}, {max_range_m}"
            )
        if min_elevation_deg > max_elevation_deg or range_noise_m < 0.0:
            raise ValueError("need min_elevation_deg <= max_elevation_deg and range_noise_m >= 0")
        self.min_range_m = float(min_range_m)
        self.max_range_m = float(max_range_m)
        self.range_noise_m = float(range_noise_m)
        # Beams evenly spaced from the lowest to the highest elevation (one beam: their mean).
        if n_beams == 1:
            el_deg = np.array([0.5 * (min_elevation_deg + max_elevation_deg)])
        else:
            el_deg = np.linspace(min_elevation_deg, max_elevation_deg, n_beams)
        self.elevations_rad = np.radians(el_deg)
        # Whole revolutions only: the actual spacing is 360 / n_azimuths degrees.
        n_az = max(1, int(round(360.0 / azimuth_resolution_deg)))
        self.azimuths_rad = np.arange(n_az) * (2.0 * np.pi / n_az)
        el, az = np.meshgrid(self.elevations_rad, self.azimuths_rad, indexing="ij")
        dirs = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], -1)
        self.directions_lidar = np.ascontiguousarray(dirs.reshape(-1, 3), dtype=np.float32)

    @property
    def n_beams(self) -> int:
        return len(self.elevations_rad)

    @property
    def n_azimuths(self) -> int:
        return len(self.azimuths_rad)

    @property
    def n_rays(self) -> int:
        return len(self.directions_lidar)

    def cast(self, scene, T_world_lidar: np.ndarray) -> np.ndarray:
        """Noise-free first-hit range of every ray, ``[n_rays]`` float32 (``inf``: no hit).

        No range limits are applied here.
        """
        import open3d as o3d

        T = np.asarray(T_world_lidar, dtype=np.float64)
        dirs_world = self.directions_lidar.astype(np.float64) @ T[:3, :3].T
        rays = np.empty((self.n_rays, 6), dtype=np.float32)
        rays[:, :3] = T[:3, 3]
        rays[:, 3:] = dirs_world
        hits = scene.cast_rays(o3d.core.Tensor.from_numpy(rays))
        # The rotated unit directions stay unit length, so t_hit is the range in metres.
        return hits["t_hit"].numpy().copy()

    def scan(self, scene, T_world_lidar: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One revolution from pose ``T_world_lidar`` ``[4, 4]`` in ``scene``.

        Returns points ``[N, 3]`` float32 **in the lidar frame** (``N <= n_rays``), in ray
        order (beam-major). ``rng`` draws the range noise.
        """
        range_m = self.cast(scene, T_world_lidar)
        valid = np.isfinite(range_m) & (range_m >= self.min_range_m) & (range_m <= self.max_range_m)
        range_m = range_m[valid].astype(np.float64)
        if self.range_noise_m > 0.0:
            range_m = range_m + rng.normal(0.0, self.range_noise_m, size=len(range_m))
            range_m = np.maximum(range_m, 0.0)  # noise never flips a point behind the sensor
        points = self.directions_lidar[valid].astype(np.float64) * range_m[:, None]
        return points.astype(np.float32)


def get_lidar(config: LidarConfig) -> SpinningLidar:
    """The LiDAR described by ``config`` (mount height and scan spacing are the caller's)."""
    return SpinningLidar(
        n_beams=config.n_beams,
        min_elevation_deg=config.min_elevation_deg,
        max_elevation_deg=config.max_elevation_deg,
        azimuth_resolution_deg=config.azimuth_resolution_deg,
        min_range_m=config.min_range_m,
        max_range_m=config.max_range_m,
        range_noise_m=config.range_noise_m,
    )


# --------------------------------------------------------------------------- map


def voxel_keys(points_world: np.ndarray, voxel_size_m: float) -> np.ndarray:
    """Points ``[N, 3]`` -> packed int64 key of the voxel ``floor(p / voxel_size_m)``."""
    idx = np.floor(points_world / voxel_size_m).astype(np.int64)
    if len(idx) and np.abs(idx).max() >= _KEY_OFFSET:
        raise ValueError(
            f"map extends beyond {_KEY_OFFSET * voxel_size_m:.0f} m from the origin at voxel "
            f"size {voxel_size_m} m"
        )
    idx += _KEY_OFFSET
    return (idx[:, 0] << (2 * _KEY_BITS)) | (idx[:, 1] << _KEY_BITS) | idx[:, 2]


def _merge_voxels(
    keys: np.ndarray, sums: np.ndarray, counts: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Combine entries with equal keys: sorted unique ``keys`` ``[K]``, ``sums`` ``[K, 3]``,
    ``counts`` ``[K]``. Summation follows input order, so the result is deterministic."""
    uniq, inverse = np.unique(keys, return_inverse=True)
    merged = np.stack([np.bincount(inverse, sums[:, i], len(uniq)) for i in range(3)], axis=1)
    return uniq, merged, np.bincount(inverse, counts, len(uniq))


def accumulate_map(
    scene,
    T_world_lidar: np.ndarray,
    lidar: SpinningLidar,
    voxel_size_m: float,
    seed: int,
    progress: Callable[[int], None] | None = None,
) -> np.ndarray:
    """Scan from every pose ``T_world_lidar`` ``[S, 4, 4]`` and build the voxelized map.

    All scans are transformed to the world and reduced to one point per occupied voxel of
    edge ``voxel_size_m`` (the centroid of its points, like open3d's
    ``voxel_down_sample``); the result is sorted lexicographically by (x, y, z). Range noise
    comes from ``np.random.default_rng(seed)``, so equal inputs give identical bytes.
    ``progress(1)`` is called after each scan (an increment, as ``Progress.task``'s
    ``advance(n_steps)`` expects).

    Returns map points ``[M, 3]`` float32, world frame.
    """
    if voxel_size_m <= 0.0:
        raise ValueError(f"voxel_size_m must be positive, got {voxel_size_m}")
    T_world_lidar = np.asarray(T_world_lidar, dtype=np.float64).reshape(-1, 4, 4)
    rng = np.random.default_rng(seed)
    keys = np.zeros(0, dtype=np.int64)
    sums = np.zeros((0, 3), dtype=np.float64)
    counts = np.zeros(0, dtype=np.float64)
    pending: list[np.ndarray] = []
    n_pending = n_raw = 0
    for k, T in enumerate(T_world_lidar):
        points_world = transform_points(T, lidar.scan(scene, T, rng).astype(np.float64))
        pending.append(points_world)
        n_pending += len(points_world)
        n_raw += len(points_world)
        if n_pending >= _MERGE_CHUNK_POINTS or k == len(T_world_lidar) - 1:
            new = np.concatenate(pending)
            keys, sums, counts = _merge_voxels(
                np.concatenate([keys, voxel_keys(new, voxel_size_m)]),
                np.concatenate([sums, new]),
                np.concatenate([counts, np.ones(len(new))]),
            )
            pending, n_pending = [], 0
        if progress is not None:
            progress(1)
    points = (sums / np.maximum(counts, 1.0)[:, None]).astype(np.float32)
    points = points[np.lexsort((points[:, 2], points[:, 1], points[:, 0]))]
    logger.info(
        "accumulated %d scans: %d points -> %d voxels of %.3f m",
        len(T_world_lidar),
        n_raw,
        len(points),
        voxel_size_m,
    )
    return np.ascontiguousarray(points)
