"""Equirectangular renderer of simulated worlds under an appearance ``Condition``.

One Embree ray per pixel centre (``open3d.t.geometry.RaycastingScene``) gives geometry;
everything else is vectorized numpy over the hit pixels only:

* per-triangle tables (built once): triplanar UV basis (horizontal surfaces: world x/y,
  walls: horizontal tangent and ``-z``), per-object UV offset and tint, seasonal / snowy /
  wet albedo, emission, gloss, texture id;
* texture lookup at a mip level from the pixel footprint
  (``distance * 2 pi / W / |cos incidence|``);
* Lambert sun with cached sun shadow maps, sky/ground ambient, night point lamps (the K
  nearest to the camera; indoors a lamp only lights its own storey), emission, glossy sky
  and sun reflections, distance fog;
* a sky (gradient, sun glow, clouds) computed at quarter resolution for missed rays;
* a camera: exposure with per-traversal white balance / exposure drift, tone curve and
  gamma, sensor noise and rain / snow particles from a per-frame RNG.

The condition never changes geometry: ``range_image`` depends only on pose and meshes.
"""

from __future__ import annotations

import logging
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from ..geometry import equirect_bearing_grid
from .camera_model import CameraModel
from .conditions import Condition
from .materials import MATERIALS, Material
from .mesh import TriangleMesh
from .shadows import SunShadowMaps
from .textures import N_LEVELS, TEXEL_SCALE, TEXTURE_NAMES, TextureAtlas, cloud_texture

logger = logging.getLogger(__name__)
_POOLS: dict[int, ThreadPoolExecutor] = {}


def _pool() -> ThreadPoolExecutor:
    """Two shading threads, created lazily per process (a forked worker must not inherit
    its parent's executor, whose threads do not exist in the child)."""
    pid = os.getpid()
    if pid not in _POOLS:
        _POOLS[pid] = ThreadPoolExecutor(max_workers=2, thread_name_prefix="render")
    return _POOLS[pid]


_EMISSION_GAIN = 0.35  # material emission values -> linear radiance
_LAMPS_K = 6  # nearest lamps that light a frame
_CLOUD_HEIGHT_M, _CLOUD_TILE_M = 1500.0, 4000.0


@lru_cache(maxsize=8)
def _bearings_f32(width: int, height: int) -> np.ndarray:
    """Pixel-centre bearings ``[H * W, 3]`` float32 (camera frame), read-only."""
    grid = np.ascontiguousarray(equirect_bearing_grid(width, height).reshape(-1, 3), np.float32)
    grid.setflags(write=False)
    return grid


def _hash_unit(ids: np.ndarray, salt: int) -> np.ndarray:
    """Deterministic pseudo-random floats in [0, 1) from integer ids (splitmix64)."""
    x = ids.astype(np.uint64) * np.uint64(0x9E3779B97F4A7C15) + np.uint64(salt * 0x632BE5AB)
    x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    x = x ^ (x >> np.uint64(31))
    return ((x >> np.uint64(40)).astype(np.float64) / float(1 << 24)).astype(np.float32)


def sun_direction(condition: Condition) -> np.ndarray:
    """Unit vector ``[3]`` (world) pointing towards the sun."""
    el, az = np.radians(condition.sun_elevation_deg), np.radians(condition.sun_azimuth_deg)
    return np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])


@dataclass(frozen=True)
class _TriangleTable:
    """Per-triangle shading attributes, one contiguous ``[T]`` float32 array each
    (structure of arrays: numpy gathers and arithmetic on 1-D arrays are far faster than on
    ``[N, k]`` rows). Albedo is split as ``a0 + a1 * texel`` (texel in uint8 units)."""

    normal: tuple[np.ndarray, np.ndarray, np.ndarray]  # geometric normal (world)
    inv_tile: np.ndarray  # 1 / tile edge (1/m)
    u_off: np.ndarray  # per-object texture offset (tiles)
    v_off: np.ndarray
    level_bias: np.ndarray  # log2(texels per metre * pixel angle)
    a0: tuple[np.ndarray, np.ndarray, np.ndarray]
    a1: tuple[np.ndarray, np.ndarray, np.ndarray]
    emission: tuple[np.ndarray, np.ndarray, np.ndarray] | None  # per unit mask (uint8 units)
    gloss: np.ndarray | None
    texture_id: np.ndarray  # int32


def _triangle_table(
    meshes: list[TriangleMesh], condition: Condition, atlas: TextureAtlas, width: int
) -> _TriangleTable:
    """Shading attributes of all triangles of ``meshes`` in order (global triangle ids)."""
    verts = np.concatenate([m.vertices[m.triangles] for m in meshes]).astype(np.float64)
    mats = np.concatenate([m.material_ids for m in meshes]).astype(np.int64)
    objs = np.concatenate([m.object_ids for m in meshes]).astype(np.int64)
    n = np.cross(verts[:, 1] - verts[:, 0], verts[:, 2] - verts[:, 0])
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.where(norm > 1e-12, n / np.maximum(norm, 1e-12), [0.0, 0.0, 1.0])

    n_mat = max(int(m) for m in Material) + 1
    tile_m, albedo, tex_id = np.ones(n_mat), np.full((n_mat, 3), 0.5), np.zeros(n_mat)
    snowy, emis_n, emis_d, spec, veg = (np.zeros(n_mat) for _ in range(5))
    for mat, ms in MATERIALS.items():
        alb = ms.albedo_summer
        if condition.season == "autumn" and ms.albedo_autumn is not None:
            alb = ms.albedo_autumn
        if condition.season == "winter" and ms.albedo_winter is not None:
            alb = ms.albedo_winter
        tile_m[mat], albedo[mat], tex_id[mat] = ms.tile_m, alb, TEXTURE_NAMES.index(ms.texture)
        snowy[mat], emis_n[mat], emis_d[mat] = ms.takes_snow, ms.emissive_night, ms.emissive_day
        spec[mat], veg[mat] = ms.specular, ms.vegetation
    mats = np.clip(mats, 0, n_mat - 1)

    r = [_hash_unit(objs, salt) for salt in range(6)]
    tint_amp = np.where(veg[mats] > 0, 0.25, 0.12)
    tint = 1.0 + tint_amp[:, None] * (np.stack([r[2], r[3], r[4]], 1) - 0.5) * 2.0
    tint *= (0.85 + 0.3 * r[5])[:, None]  # overall brightness per object
    alb = np.clip(albedo[mats] * tint, 0.01, 0.95)
    contrast = np.ones(len(mats))
    gloss = spec[mats].copy()
    up = n[:, 2] > 0.5
    if condition.snow_cover:
        cover = (snowy[mats] > 0) & up
        alb[cover] = np.array([0.86, 0.88, 0.92]) * (0.95 + 0.05 * r[5][cover, None])
        contrast[cover], gloss[cover] = 0.15, 0.0
    if condition.wetness > 0 and not condition.indoor:
        wet = up & (snowy[mats] > 0)
        alb[wet] *= 1.0 - 0.45 * condition.wetness
        gloss[wet] = np.maximum(gloss[wet], 0.6 * condition.wetness)

    if not condition.emissive_day:  # day-lit windows look black when it is dark outside
        dark = emis_d[mats] > 0
        alb[dark] *= 0.15 if condition.lamps_on else 0.6
    emission = np.zeros((len(mats), 3))
    if condition.emissive_night:
        warm = np.stack([np.ones_like(r[3]), 0.75 + 0.1 * r[3], 0.45 + 0.2 * r[4]], 1)
        emission += emis_n[mats][:, None] * warm
    if condition.emissive_day:
        emission += emis_d[mats][:, None] * np.array([0.92, 0.96, 1.0])
    emission *= _EMISSION_GAIN / 255.0  # multiplied by the uint8 mask channel

    def cols(x: np.ndarray) -> tuple[np.ndarray, ...]:
        return tuple(np.ascontiguousarray(x[:, k], np.float32) for k in range(x.shape[1]))

    f32 = lambda x: np.ascontiguousarray(x, np.float32)  # noqa: E731
    return _TriangleTable(
        normal=cols(n),
        inv_tile=f32(1.0 / tile_m[mats]),
        u_off=f32(r[0]),
        v_off=f32(r[1]),
        level_bias=f32(np.log2(atlas.size / tile_m[mats] * 2.0 * np.pi / width)),
        a0=cols(alb * (1.0 - contrast[:, None])),
        a1=cols(alb * contrast[:, None] * TEXEL_SCALE),
        emission=cols(emission) if emission.any() else None,
        gloss=f32(gloss) if gloss.any() else None,
        texture_id=tex_id[mats].astype(np.int32),
    )


class EquirectRenderer:
    """Renders ``[H, W, 3]`` uint8 RGB equirect images of one world under one condition.

    ``static_mesh`` and the optional ``dynamic_mesh`` (this traversal's cars, people) are
    ray-cast together; ``lamps_xyz`` ``[L, 3]`` (world, m) light the scene when the
    condition switches lamps on; indoors, ``floor_height_m`` > 0 confines each lamp to its
    storey. ``seed`` fixes textures, white balance, exposure drift and noise: the same
    inputs always give identical bytes.
    """

    def __init__(
        self,
        static_mesh: TriangleMesh,
        condition: Condition,
        width: int,
        height: int,
        seed: int,
        lamps_xyz: np.ndarray,
        dynamic_mesh: TriangleMesh | None = None,
        floor_height_m: float = 0.0,
    ) -> None:
        import open3d as o3d

        self.condition, self.width, self.height, self.seed = condition, width, height, seed
        self.floor_height_m = floor_height_m
        self.lamps_xyz = np.asarray(lamps_xyz, np.float32).reshape(-1, 3)
        self._scene = o3d.t.geometry.RaycastingScene()
        meshes, offsets = [], []
        for mesh in [static_mesh, dynamic_mesh]:
            if mesh is None or mesh.n_triangles == 0:
                continue
            geom_id = self._scene.add_triangles(mesh.to_open3d())
            offsets.append((geom_id, sum(m.n_triangles for m in meshes)))
            meshes.append(mesh)
        self._tri_offsets = np.zeros(max([g for g, _ in offsets], default=0) + 1, np.int64)
        for geom_id, off in offsets:
            self._tri_offsets[geom_id] = off
        self._atlas = _shared_atlas(seed)
        self._table = _triangle_table(meshes, condition, self._atlas, width) if meshes else None
        self._bearings = _bearings_f32(width, height)
        self._bearings_t = np.ascontiguousarray(self._bearings.T)  # [3, H * W]
        self._sky_size = (max(width // 4, 8), max(height // 4, 4))
        self._bearings_sky = _bearings_f32(*self._sky_size)
        self._clouds = cloud_texture(seed)
        self._sun = sun_direction(condition).astype(np.float32)
        self._sun_on = max(condition.sun_rgb) > 0.0
        self._extinction = 3.0 / condition.fog_visibility_m  # 5 % contrast at visibility
        self._shadows = None
        if condition.shadows and self._sun_on and meshes:
            verts = np.concatenate([m.vertices for m in meshes]).astype(np.float64)
            top_m = float((verts @ self._sun).max()) + 1.0
            texel_m = float(np.clip(0.12 * 1024 / width, 0.12, 0.5))  # ~ pixel footprint
            self._shadows = SunShadowMaps(
                self._scene, self._tri_offsets, self._sun, top_m, texel_m=texel_m
            )
        amb, bounce = np.asarray(condition.ambient_rgb), np.asarray(condition.ground_bounce_rgb)
        self._amb_mid = tuple(float(x) for x in 0.5 * (amb + bounce))
        self._amb_half = tuple(float(x) for x in 0.5 * (amb - bounce))
        self._camera = CameraModel(condition, seed, width, height)

    # ------------------------------------------------------------------ geometry

    def _cast(self, T_world_cam: np.ndarray) -> tuple[np.ndarray, dict]:
        """Rays through all pixel centres -> (directions ``[3, H * W]``, raycast results)."""
        import open3d as o3d

        T = np.asarray(T_world_cam, np.float64)
        # [3, 3] @ [3, N] and a transposed copy: ~5x faster here than [N, 3] @ [3, 3].
        dirs_t = T[:3, :3].astype(np.float32) @ self._bearings_t
        if self._table is None:
            return dirs_t, {"t_hit": np.full(dirs_t.shape[1], np.inf, np.float32)}
        rays_t = np.empty((6, dirs_t.shape[1]), np.float32)
        rays_t[:3] = T[:3, 3, None]
        rays_t[3:] = dirs_t
        res = self._scene.cast_rays(o3d.core.Tensor.from_numpy(np.ascontiguousarray(rays_t.T)))
        keys = ("t_hit", "primitive_ids", "geometry_ids")
        return dirs_t, {k: res[k].numpy() for k in keys}

    def range_image(self, T_world_cam: np.ndarray) -> np.ndarray:
        """Distance (m) along each pixel-centre ray, ``[H, W]`` float32; ``inf`` = no hit."""
        _, res = self._cast(T_world_cam)
        return res["t_hit"].reshape(self.height, self.width).astype(np.float32, copy=True)

    # ------------------------------------------------------------------ rendering

    def render(self, T_world_cam: np.ndarray, frame_index: int) -> np.ndarray:
        """Image ``[H, W, 3]`` uint8 RGB seen from camera pose ``T_world_cam`` ``[4, 4]``."""
        T = np.asarray(T_world_cam, np.float64)
        dirs_t, res = self._cast(T)
        planes = self._sky(T)  # 3 x [H * W] float32, overwritten at hits
        hit = np.flatnonzero(np.isfinite(res["t_hit"]))
        if hit.size:
            cam_xyz = T[:3, 3]
            window = self._shadows.window(cam_xyz) if self._shadows is not None else None
            # numpy releases the GIL in its loops: shade two halves of the hits in parallel.
            chunks = np.array_split(hit, 2) if hit.size > 20000 else [hit]
            shaded = _pool().map(lambda h: self._shade(cam_xyz, dirs_t, res, h, window), chunks)
            for h, rgb in zip(chunks, shaded, strict=False):
                for plane, value in zip(planes, rgb, strict=False):
                    plane[h] = value
        return self._camera.expose(planes, frame_index, self.height, self.width)

    def _shade(
        self, cam_xyz: np.ndarray, dirs_t: np.ndarray, res: dict, hit: np.ndarray, window
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Linear radiance (r, g, b), each ``[N]`` float32, of the hit pixels ``hit`` ``[N]``."""
        cond, tab = self.condition, self._table
        t = np.take(res["t_hit"], hit)
        tri = np.take(res["primitive_ids"], hit).astype(np.int32)
        if len(self._tri_offsets) > 1:
            tri += np.take(self._tri_offsets, np.take(res["geometry_ids"], hit)).astype(np.int32)
        dx, dy, dz = (np.take(row, hit) for row in dirs_t)
        gx, gy, gz = (np.take(c, tri) for c in tab.normal)
        d_dot_n = dx * gx + dy * gy + dz * gz
        sign = np.where(d_dot_n > 0.0, np.float32(-1.0), np.float32(1.0))
        nx, ny, nz = gx * sign, gy * sign, gz * sign  # facing the camera
        cos_inc = np.abs(d_dot_n)
        px, py, pz = cam_xyz[0] + t * dx, cam_xyz[1] + t * dy, cam_xyz[2] + t * dz

        # Triplanar UV: horizontal surfaces use world x/y, walls a horizontal tangent and -z.
        inv_tile = np.take(tab.inv_tile, tri)
        horizontal = np.abs(gz) > 0.7
        inv_len = 1.0 / np.sqrt(gx * gx + gy * gy + 1e-12)
        along = (px * -gy + py * gx) * inv_len
        u = np.where(horizontal, px, along) * inv_tile + np.take(tab.u_off, tri)
        v = np.where(horizontal, py, -pz) * inv_tile + np.take(tab.v_off, tri)
        level = np.take(tab.level_bias, tri) + np.log2(t / np.maximum(cos_inc, 0.1))
        texel = self._atlas.sample_raw(np.take(tab.texture_id, tri), u, v, level)
        tex = [c.reshape(-1) for c in cv2.split(texel.reshape(-1, 1, 4))]
        albedo = [
            np.take(a0, tri) + np.take(a1, tri) * tx
            for a0, a1, tx in zip(tab.a0, tab.a1, tex, strict=False)
        ]

        irr = [m + nz * h for m, h in zip(self._amb_mid, self._amb_half, strict=False)]
        sun_ndl = None
        if self._sun_on:
            sx, sy, sz = (float(c) for c in self._sun)
            sun_ndl = np.maximum(nx * sx + ny * sy + nz * sz, 0.0)
            if self._shadows is not None:
                f = np.flatnonzero(sun_ndl > 0.0)
                pts = (px[f], py[f], pz[f])
                sun_ndl[f] *= self._shadows.lit(window, pts, tri[f], sun_ndl[f])
            irr = [e + sun_ndl * c for e, c in zip(irr, cond.sun_rgb, strict=False)]
        if cond.lamps_on and cond.lamp_intensity > 0 and len(self.lamps_xyz):
            lamp = self._lamp_irradiance(cam_xyz, (px, py, pz), (nx, ny, nz))
            irr = [e + lamp * c for e, c in zip(irr, cond.lamp_rgb, strict=False)]
        rgb = [a * e for a, e in zip(albedo, irr, strict=False)]
        if tab.emission is not None:
            rgb = [c + np.take(em, tri) * tex[3] for c, em in zip(rgb, tab.emission, strict=False)]
        if tab.gloss is not None:
            self._add_gloss(
                rgb, np.take(tab.gloss, tri), (dx, dy, dz), (nx, ny, nz), cos_inc, sun_ndl
            )
        if self._extinction > 0 and np.isfinite(self._extinction):
            fog = np.exp(np.float32(-self._extinction) * t)
            rgb = [fc + (c - fc) * fog for c, fc in zip(rgb, cond.fog_rgb, strict=False)]
        return tuple(rgb)

    def _lamp_irradiance(self, cam_xyz: np.ndarray, p: tuple, n: tuple) -> np.ndarray:
        """``[N]`` irradiance from the ``_LAMPS_K`` lamps nearest to the camera (no shadows)."""
        dist = np.linalg.norm(self.lamps_xyz - cam_xyz, axis=1)
        nearest = np.argsort(dist, kind="stable")[:_LAMPS_K]
        storey = None
        if self.condition.indoor and self.floor_height_m > 0:
            storey = np.floor((p[2] + 0.05 * n[2]) / self.floor_height_m)
        irr = np.zeros(len(p[0]), np.float32)
        for lamp in self.lamps_xyz[nearest]:
            lx, ly, lz = float(lamp[0]) - p[0], float(lamp[1]) - p[1], float(lamp[2]) - p[2]
            d2 = lx * lx + ly * ly + lz * lz + 0.05
            r_m = np.sqrt(d2)
            # Lamps shine mostly downwards: ceilings and lamp posts stay dim.
            down = 0.15 + 0.85 * np.clip(lz / r_m, 0.0, 1.0)
            contrib = np.maximum(lx * n[0] + ly * n[1] + lz * n[2], 0.0) * down / (d2 * r_m)
            if storey is not None:
                contrib *= storey == np.floor(lamp[2] / self.floor_height_m)
            irr += contrib
        return irr * np.float32(self.condition.lamp_intensity)

    def _add_gloss(self, rgb: list, gloss, d: tuple, n: tuple, cos_inc, sun_ndl) -> None:
        """Fresnel sky reflection and sun highlight on glossy surfaces, in place."""
        cond = self.condition
        x = 1.0 - cos_inc
        x2 = x * x
        weight = gloss * (0.04 + 0.96 * (x2 * x2 * x))
        sky = cond.sky_horizon_rgb if not cond.indoor else self._amb_mid
        for c, k in zip(rgb, sky, strict=False):
            c += weight * k
        if sun_ndl is None:
            return
        idx = np.flatnonzero((gloss >= 0.5) & (sun_ndl > 0.0))
        if idx.size == 0:
            return
        ci = 2.0 * cos_inc[idx]
        hs = sum((d[k][idx] + ci * n[k][idx]) * float(self._sun[k]) for k in range(3))
        hs = np.maximum(hs, 0.0)
        for _ in range(6):
            hs *= hs  # hs ** 64
        hs *= gloss[idx] * 4.0
        for c, k in zip(rgb, cond.sun_rgb, strict=False):
            c[idx] += hs * k

    def _sky(self, T_world_cam: np.ndarray) -> list[np.ndarray]:
        """Sky radiance in world directions as 3 planes ``[H * W]`` float32 (r, g, b),
        computed at quarter resolution and upsampled."""
        cond = self.condition
        d = self._bearings_sky @ T_world_cam[:3, :3].T.astype(np.float32)
        z = d[:, 2]
        zenith, horizon = (
            np.asarray(c, np.float32) for c in (cond.sky_zenith_rgb, cond.sky_horizon_rgb)
        )
        h = np.sqrt(np.clip(z, 0.0, 1.0))[:, None]
        sky = horizon + (zenith - horizon) * h
        sky = np.where(z[:, None] < 0.0, horizon * 0.55, sky)
        if cond.cloud_cover > 0:
            scale = _CLOUD_HEIGHT_M / _CLOUD_TILE_M / np.maximum(z, 0.03)
            size = self._clouds.shape[0]
            x = np.floor(d[:, 0] * scale * size).astype(np.int64) % size
            y = np.floor(d[:, 1] * scale * size).astype(np.int64) % size
            density = self._clouds[y, x]
            threshold = 2.4 * (0.5 - cond.cloud_cover)
            alpha = np.clip((density - threshold) * 0.8, 0.0, 1.0) * np.clip(z * 8.0, 0.0, 1.0)
            cloud = np.asarray(cond.cloud_rgb, np.float32) * (0.85 + 0.05 * density)[:, None]
            sky += (cloud - sky) * alpha[:, None]
        if self._sun_on and not cond.indoor:
            mu = np.maximum(d @ self._sun, 0.0)
            glow = 0.08 * mu**8 + 0.5 * mu**200 + 20.0 * (mu > 0.9997)
            sky += glow[:, None] * np.asarray(cond.sun_rgb, np.float32)
        if np.isfinite(self._extinction):
            fog_rgb = np.asarray(cond.fog_rgb, np.float32)
            haze = np.exp(-self._extinction * 300.0 / np.maximum(z, 0.01))[:, None]
            sky = fog_rgb + (sky - fog_rgb) * haze
        small = np.ascontiguousarray(
            sky.reshape(self._sky_size[1], self._sky_size[0], 3), np.float32
        )
        full = cv2.resize(small, (self.width, self.height), interpolation=cv2.INTER_LINEAR)
        return [plane.reshape(-1) for plane in cv2.split(full)]


@lru_cache(maxsize=4)
def _shared_atlas(seed: int) -> TextureAtlas:
    """Texture atlases are immutable and ~8 MB: renderers with one seed share one."""
    return TextureAtlas(seed)


__all__ = ["EquirectRenderer", "sun_direction", "N_LEVELS"]
