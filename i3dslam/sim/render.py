"""Equirectangular renderer of simulated worlds under an appearance ``Condition``.

One Embree ray per pixel centre (``open3d.t.geometry.RaycastingScene``) gives geometry;
pixels whose rays cannot reach any geometry (open sky above a conservative skyline,
``rays.PrimaryRays``) are not cast at all. Everything else is compiled per-pixel code
(numba) over the hit pixels only:

* per-triangle tables (built once): triplanar UV basis (horizontal surfaces: world x/y,
  walls: horizontal tangent and ``-z``), per-object UV offset and tint, seasonal / snowy /
  wet albedo, emission, gloss, texture id;
* ``shading.shade_rays``: texture lookup at a mip level from the pixel footprint
  (``distance * 2 pi / W / |cos incidence|``), Lambert sun with cached sun shadow maps,
  sky/ground ambient, night point lamps (the K nearest to the camera; indoors a lamp only
  lights its own storey), emission, glossy sky and sun reflections, distance fog;
* a sky (gradient, sun glow, clouds) computed at quarter resolution (``sky.SkyModel``);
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

import numpy as np

from ..geometry import equirect_bearing_grid
from . import shading as sh
from .camera_model import CameraModel
from .conditions import Condition
from .materials import MATERIALS, Material
from .mesh import TriangleMesh
from .rays import PrimaryRays
from .shading import NO_LAMPS, NO_SHADOW, Rays, shade
from .shadows import SunShadowMaps
from .sky import SkyModel
from .textures import N_LEVELS, TEXEL_SCALE, TEXTURE_NAMES, TextureAtlas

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
    """Per-triangle shading attributes: ``attrs`` ``[T, N_ATTRS]`` float32 (one cache line
    per triangle for the per-pixel kernel) and ``texture_id`` ``[T]`` int32."""

    attrs: np.ndarray
    texture_id: np.ndarray
    has_emission: bool
    has_gloss: bool


def _triangle_table(
    meshes: list[TriangleMesh],
    condition: Condition,
    atlas: TextureAtlas,
    width: int,
    material_tint: np.ndarray | None = None,
) -> _TriangleTable:
    """Shading attributes of all triangles of ``meshes`` in order (global triangle ids);
    ``material_tint`` ``[n_materials, 3]`` multiplies the albedo of each material."""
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
    if material_tint is not None:
        albedo = albedo * np.asarray(material_tint, np.float64).reshape(n_mat, 3)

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

    attrs = np.zeros((len(mats), sh.N_ATTRS), np.float32)
    attrs[:, sh.GX : sh.GZ + 1] = n
    attrs[:, sh.INV_TILE] = 1.0 / tile_m[mats]
    attrs[:, sh.U_OFF], attrs[:, sh.V_OFF] = r[0], r[1]
    attrs[:, sh.LEVEL_BIAS] = np.log2(atlas.size / tile_m[mats] * 2.0 * np.pi / width)
    attrs[:, sh.A0 : sh.A0 + 3] = alb * (1.0 - contrast[:, None])
    attrs[:, sh.A1 : sh.A1 + 3] = alb * contrast[:, None] * TEXEL_SCALE
    attrs[:, sh.EMISSION : sh.EMISSION + 3] = emission
    attrs[:, sh.GLOSS] = gloss
    return _TriangleTable(
        attrs=attrs,
        texture_id=tex_id[mats].astype(np.int32),
        has_emission=bool(emission.any()),
        has_gloss=bool(gloss.any()),
    )


class EquirectRenderer:
    """Renders ``[H, W, 3]`` uint8 RGB equirect images of one world under one condition.

    ``static_mesh`` and the optional ``dynamic_mesh`` (this traversal's cars, people) are
    ray-cast together; ``lamps_xyz`` ``[L, 3]`` (world, m) light the scene when the
    condition switches lamps on; indoors, ``floor_height_m`` > 0 confines each lamp to its
    storey. ``seed`` fixes textures, white balance, exposure drift and noise: the same
    inputs always give identical bytes. ``threads`` changes only speed: 0 casts rays on
    all cores and shades on two threads, 1 keeps a frame on one core (for several render
    processes sharing the cores). ``material_tint`` ``[n_materials, 3]`` (a world's
    ``World.material_tint``) multiplies material albedos; None keeps them as defined.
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
        threads: int = 0,
        material_tint: np.ndarray | None = None,
    ) -> None:
        import open3d as o3d

        self.condition, self.width, self.height, self.seed = condition, width, height, seed
        self.floor_height_m, self.threads = floor_height_m, threads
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
        self._table = None
        if meshes:
            self._table = _triangle_table(meshes, condition, self._atlas, width, material_tint)
        self._bearings = _bearings_f32(width, height)
        self._primary = PrimaryRays(meshes, self._bearings, width, height) if meshes else None
        self._sun = sun_direction(condition).astype(np.float32)
        sky_size = (max(width // 4, 8), max(height // 4, 4))
        self._sky = SkyModel(
            condition, seed, width, height, _bearings_f32(*sky_size), sky_size, self._sun
        )
        self._sun_on = max(condition.sun_rgb) > 0.0
        self._extinction = 3.0 / condition.fog_visibility_m  # 5 % contrast at visibility
        self._shadows = None
        if condition.shadows and self._sun_on and meshes:
            verts = np.concatenate([m.vertices for m in meshes]).astype(np.float64)
            top_m = float((verts @ self._sun).max()) + 1.0
            texel_m = float(np.clip(0.12 * 1024 / width, 0.12, 0.5))  # ~ pixel footprint
            self._shadows = SunShadowMaps(
                self._scene, self._tri_offsets, self._sun, top_m, texel_m=texel_m, threads=threads
            )
        amb, bounce = np.asarray(condition.ambient_rgb), np.asarray(condition.ground_bounce_rgb)
        amb_mid = 0.5 * (amb + bounce)
        gloss_sky = condition.sky_horizon_rgb if not condition.indoor else amb_mid
        self._colors = np.array(
            [
                amb_mid,
                0.5 * (amb - bounce),
                condition.sun_rgb,
                gloss_sky,
                condition.fog_rgb,
                condition.lamp_rgb,
            ],
            np.float32,
        )
        self._lamp_gain = np.float32(condition.lamp_intensity)
        self._per_storey = condition.indoor and floor_height_m > 0
        self._fog_on = bool(self._extinction > 0 and np.isfinite(self._extinction))
        self._camera = CameraModel(condition, seed, width, height)

    # ------------------------------------------------------------------ geometry

    def _cast(self, T_world_cam: np.ndarray) -> Rays:
        """Rays through the pixel centres that may hit geometry, and what they hit."""
        import open3d as o3d

        if self._primary is None:
            none = np.zeros(0, np.uint32)
            return Rays(np.zeros((0, 6), np.float32), none.astype(np.int32), none, none, none)
        rays, pix = self._primary.cast_set(T_world_cam)
        res = self._scene.cast_rays(o3d.core.Tensor.from_numpy(rays), nthreads=self.threads)
        hits = (res[k].numpy() for k in ("t_hit", "primitive_ids", "geometry_ids"))
        return Rays(rays, pix, *hits)

    def range_image(self, T_world_cam: np.ndarray) -> np.ndarray:
        """Distance (m) along each pixel-centre ray, ``[H, W]`` float32; ``inf`` = no hit."""
        cast = self._cast(T_world_cam)
        range_m = np.full(self.height * self.width, np.inf, np.float32)
        range_m[cast.pix] = cast.t_hit
        return range_m.reshape(self.height, self.width)

    # ------------------------------------------------------------------ rendering

    def render(self, T_world_cam: np.ndarray, frame_index: int) -> np.ndarray:
        """Image ``[H, W, 3]`` uint8 RGB seen from camera pose ``T_world_cam`` ``[4, 4]``."""
        T = np.asarray(T_world_cam, np.float64)
        cast = self._cast(T)
        planes = self._sky.radiance(T[:3, :3])  # [3, H * W] float32, overwritten at hits
        n = len(cast.t_hit)
        if n:
            args = self._frame_args(T[:3, 3])
            if self.threads == 1 or n < 40000:
                shade(cast, 0, n, *args, planes)
            else:  # the kernel releases the GIL: shade two halves of the rays in parallel
                spans = [(0, n // 2), (n // 2, n)]
                list(_pool().map(lambda span: shade(cast, *span, *args, planes), spans))
        return self._camera.expose(planes, frame_index, self.height, self.width)

    def _frame_args(self, cam_xyz: np.ndarray) -> tuple:
        """Per-frame arguments of ``shade`` after the ray span: geometry tables, lights,
        the nearest lamps and the sun shadow window."""
        tab = self._table
        shadow = NO_SHADOW
        if self._shadows is not None:
            shadow = self._shadows.lookup(self._shadows.window(cam_xyz))
        lamps = NO_LAMPS
        cond = self.condition
        if cond.lamps_on and cond.lamp_intensity > 0 and len(self.lamps_xyz):
            dist = np.linalg.norm(self.lamps_xyz - cam_xyz, axis=1)
            nearest = self.lamps_xyz[np.argsort(dist, kind="stable")[:_LAMPS_K]]
            storey = np.zeros(len(nearest))
            if self._per_storey:
                storey = np.floor(nearest[:, 2] / np.float32(self.floor_height_m))
            lamps = (nearest.astype(np.float64), storey.astype(np.float64))
        flags = (
            self._sun_on,
            self._shadows is not None,
            tab.has_emission,
            tab.has_gloss,
            lamps is not NO_LAMPS,
            self._per_storey,
            self._fog_on,
        )
        scalars = (self._lamp_gain, np.float32(-self._extinction), float(self.floor_height_m))
        return (
            cam_xyz.astype(np.float64),
            self._tri_offsets,
            tab.attrs,
            tab.texture_id,
            self._atlas.offsets_flat,
            self._atlas.texels_u32,
            self._sun,
            self._colors,
            flags,
            scalars,
            lamps,
            shadow,
        )


@lru_cache(maxsize=4)
def _shared_atlas(seed: int) -> TextureAtlas:
    """Texture atlases are immutable and ~8 MB: renderers with one seed share one."""
    return TextureAtlas(seed)


__all__ = ["EquirectRenderer", "sun_direction", "N_LEVELS"]
