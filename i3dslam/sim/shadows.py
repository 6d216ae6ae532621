"""Sun shadows for the renderer: orthographic sun depth maps cached around the camera.

The per-pixel test is part of the shading kernel (``shading.shade_rays``).
"""

from __future__ import annotations

import logging

import numpy as np

logger = logging.getLogger(__name__)


class SunShadowMaps:
    """Orthographic sun depth maps around the camera, cached per snapped window.

    A window covers ``+-half_m`` around the camera's projection on the plane normal to the
    sun, snapped to a ``step_m`` grid, so that which map a frame uses depends only on its
    pose (deterministic whatever the call order). Points outside the window count as lit.
    ``threads`` is the number of Embree threads that build a map (0: all cores).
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
        threads: int = 0,
    ) -> None:
        self._scene, self._tri_offsets, self._threads = scene, tri_offsets, threads
        s = sun_dir / np.linalg.norm(sun_dir)
        e1 = np.cross(s, [0.0, 0.0, 1.0])
        e1 = np.array([1.0, 0.0, 0.0]) if np.linalg.norm(e1) < 1e-6 else e1 / np.linalg.norm(e1)
        self._basis = np.stack([e1, np.cross(s, e1), s], axis=1).astype(np.float32)  # [3, 3]
        self._top_m, self._texel_m, self._half_m, self._step_m = top_m, texel_m, half_m, step_m
        self._n = int(np.ceil(2.0 * half_m / texel_m))
        self._cache: dict[tuple[int, int], np.ndarray] = {}

    def _build(self, key: tuple[int, int]) -> np.ndarray:
        """Depth map of window ``key``: ``[n * n, 2]`` float32 (depth below the top plane,
        the hit triangle's global id as int32 bits, -1 where nothing was hit); the two
        columns of a texel share a cache line in the per-pixel lookup."""
        import open3d as o3d

        n, e1, e2, s = self._n, self._basis[:, 0], self._basis[:, 1], self._basis[:, 2]
        a0, b0 = key[0] * self._step_m - self._half_m, key[1] * self._step_m - self._half_m
        c = (np.arange(n, dtype=np.float32) + 0.5) * self._texel_m
        bb, aa = np.meshgrid(b0 + c, a0 + c, indexing="ij")
        rays = np.empty((n * n, 6), np.float32)
        rays[:, :3] = aa.reshape(-1, 1) * e1 + bb.reshape(-1, 1) * e2 + self._top_m * s
        rays[:, 3:] = -s
        res = self._scene.cast_rays(o3d.core.Tensor.from_numpy(rays), nthreads=self._threads)
        texels = np.empty((n * n, 2), np.float32)
        texels[:, 0] = self._top_m - res["t_hit"].numpy()
        geom = res["geometry_ids"].numpy()
        hit = np.isfinite(texels[:, 0])
        tri = texels[:, 1].view(np.int32)
        tri[:] = -1
        tri[hit] = res["primitive_ids"].numpy()[hit] + self._tri_offsets[geom[hit]]
        logger.debug("sun shadow map %s: %d x %d texels", key, n, n)
        return texels

    def window(self, cam_xyz: np.ndarray) -> tuple[int, int]:
        """Key of the window used for a camera at ``cam_xyz`` ``[3]``; builds it if needed."""
        cam_ab = cam_xyz @ self._basis[:, :2]
        key = (int(np.rint(cam_ab[0] / self._step_m)), int(np.rint(cam_ab[1] / self._step_m)))
        if key not in self._cache:
            if len(self._cache) >= 3:
                self._cache.pop(next(iter(self._cache)))
            self._cache[key] = self._build(key)
        return key

    def lookup(self, key: tuple[int, int]) -> tuple:
        """Window ``key`` for the shading kernel: (map ``[n * n, 2]`` float32 and the same
        memory as int32, basis ``[3, 3]`` float64 (columns: plane axes a, b and the sun),
        window origin a0 and b0 (m), 1 / texel (1/m), texels per side n, texel edge (m)).

        A point p is in texel (j, i) = floor(((p . b - b0), (p . a - a0)) / texel) and in the
        shadow when its height p . sun is below the map's depth (minus a bias) and the map's
        triangle is not its own; points outside the window are lit.
        """
        texels = self._cache[key]
        a0, b0 = key[0] * self._step_m - self._half_m, key[1] * self._step_m - self._half_m
        basis = self._basis.astype(np.float64)
        inv = 1.0 / self._texel_m
        return texels, texels.view(np.int32), basis, a0, b0, inv, self._n, self._texel_m
