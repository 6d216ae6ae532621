"""Sun shadows for the renderer: orthographic sun depth maps cached around the camera."""

from __future__ import annotations

import logging

import numpy as np

logger = logging.getLogger(__name__)


class SunShadowMaps:
    """Orthographic sun depth maps around the camera, cached per snapped window.

    A window covers ``+-half_m`` around the camera's projection on the plane normal to the
    sun, snapped to a ``step_m`` grid, so that which map a frame uses depends only on its
    pose (deterministic whatever the call order). Points outside the window count as lit.
    """

    def __init__(
        self,
        scene,
        tri_offsets: np.ndarray,
        sun_dir: np.ndarray,
        top_m: float,
        texel_m: float = 0.12,
        half_m: float = 72.0,
        step_m: float = 16.0,
    ) -> None:
        self._scene, self._tri_offsets = scene, tri_offsets
        s = sun_dir / np.linalg.norm(sun_dir)
        e1 = np.cross(s, [0.0, 0.0, 1.0])
        e1 = np.array([1.0, 0.0, 0.0]) if np.linalg.norm(e1) < 1e-6 else e1 / np.linalg.norm(e1)
        self._basis = np.stack([e1, np.cross(s, e1), s], axis=1).astype(np.float32)  # [3, 3]
        self._top_m, self._texel_m, self._half_m, self._step_m = top_m, texel_m, half_m, step_m
        self._n = int(np.ceil(2.0 * half_m / texel_m))
        self._cache: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}

    def _build(self, key: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        import open3d as o3d

        n, e1, e2, s = self._n, self._basis[:, 0], self._basis[:, 1], self._basis[:, 2]
        a0, b0 = key[0] * self._step_m - self._half_m, key[1] * self._step_m - self._half_m
        c = (np.arange(n, dtype=np.float32) + 0.5) * self._texel_m
        bb, aa = np.meshgrid(b0 + c, a0 + c, indexing="ij")
        rays = np.empty((n * n, 6), np.float32)
        rays[:, :3] = aa.reshape(-1, 1) * e1 + bb.reshape(-1, 1) * e2 + self._top_m * s
        rays[:, 3:] = -s
        res = self._scene.cast_rays(o3d.core.Tensor.from_numpy(rays))
        depth = (self._top_m - res["t_hit"].numpy()).astype(np.float32)
        geom = res["geometry_ids"].numpy()
        hit = np.isfinite(depth)
        tri = np.full(n * n, -1, np.int32)
        tri[hit] = res["primitive_ids"].numpy()[hit] + self._tri_offsets[geom[hit]]
        logger.debug("sun shadow map %s: %d x %d texels", key, n, n)
        return depth, tri

    def window(self, cam_xyz: np.ndarray) -> tuple[int, int]:
        """Key of the window used for a camera at ``cam_xyz`` ``[3]``; builds it if needed."""
        cam_ab = cam_xyz @ self._basis[:, :2]
        key = (int(np.rint(cam_ab[0] / self._step_m)), int(np.rint(cam_ab[1] / self._step_m)))
        if key not in self._cache:
            if len(self._cache) >= 3:
                self._cache.pop(next(iter(self._cache)))
            self._cache[key] = self._build(key)
        return key

    def lit(
        self, key: tuple[int, int], points: np.ndarray, tri: np.ndarray, ndl: np.ndarray
    ) -> np.ndarray:
        """``[N]`` bool: True where ``points`` (x, y, z), each ``[N]`` (on triangles ``tri``, with
        ``ndl`` = cos of the sun incidence > 0) see the sun, using window ``key``."""
        depth_map, tri_map = self._cache[key]
        B = self._basis.astype(np.float64)
        a, b, height = (
            points[0] * B[0, k] + points[1] * B[1, k] + points[2] * B[2, k] for k in range(3)
        )  # plane coordinates and height towards the sun
        inv = 1.0 / self._texel_m
        i = np.floor((a - (key[0] * self._step_m - self._half_m)) * inv).astype(np.int32)
        j = np.floor((b - (key[1] * self._step_m - self._half_m)) * inv).astype(np.int32)
        inside = (i >= 0) & (i < self._n) & (j >= 0) & (j < self._n)
        idx = np.where(inside, j * self._n + i, 0)
        tan = np.sqrt(np.maximum(1.0 - ndl * ndl, 0.0)) / np.maximum(ndl, 1e-3)
        bias = 0.03 + 1.5 * self._texel_m * np.minimum(tan, 6.0)
        lit = height >= np.take(depth_map, idx) - bias
        return lit | (np.take(tri_map, idx) == tri) | ~inside
