"""Per-pixel shading kernel of the equirect renderer, compiled with numba.

One loop over the rays that hit does what used to be ~100 numpy passes over the hit
pixels: it reads the packed per-triangle attributes, the texture atlas and the sun shadow
map once per pixel and keeps every intermediate in registers. The arithmetic mirrors the
former numpy code operation by operation and in the same precision (float32 light,
float64 world positions), so the images are the same up to a few rounding flips.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from .textures import texel_index

# Columns of the packed per-triangle attribute table (``attrs`` of ``shade_rays``).
GX, GY, GZ = 0, 1, 2  # geometric normal (world)
INV_TILE = 3  # 1 / tile edge (1/m)
U_OFF, V_OFF = 4, 5  # per-object texture offset (tiles)
LEVEL_BIAS = 6  # log2(texels per metre * pixel angle)
A0, A1 = 7, 10  # albedo = a0 + a1 * texel (texel in uint8 units), 3 columns each
EMISSION = 13  # per unit mask (uint8 units), 3 columns
GLOSS = 16
N_ATTRS = 17


# Rows of ``colors`` of ``shade_rays`` (linear RGB, float32).
AMB_MID, AMB_HALF, SUN_RGB, GLOSS_SKY, FOG_RGB, LAMP_RGB = range(6)
# ``lamps`` and ``shadow`` arguments of ``shade_rays`` when there are none (same types).
NO_LAMPS = (np.zeros((0, 3)), np.zeros(0))
NO_SHADOW = (
    np.zeros((0, 2), np.float32),
    np.zeros((0, 2), np.int32),
    np.eye(3),
    0.0,
    0.0,
    1.0,
    0,
    1.0,
)


@dataclass(frozen=True)
class Rays:
    """One frame's cast: ``rays`` ``[M, 6]`` float32 (origin, direction; world), the pixel of
    each ray ``pix`` ``[M]`` int32 and Embree's ``t_hit``, ``prim`` and ``geom`` ``[M]``
    (``t_hit`` is inf where a ray hits nothing; pixels without a ray are sky)."""

    rays: np.ndarray
    pix: np.ndarray
    t_hit: np.ndarray
    prim: np.ndarray
    geom: np.ndarray


def shade(cast: Rays, lo: int, hi: int, *args) -> None:
    """``shade_rays`` on the rays ``lo:hi`` of ``cast``; ``args`` are its arguments after
    ``hi`` (see ``EquirectRenderer._frame_args``)."""
    shade_rays(cast.rays, cast.t_hit, cast.prim, cast.geom, cast.pix, lo, hi, *args)


@njit(cache=True, nogil=True, error_model="numpy")
def shade_rays(
    rays,
    t_hit,
    prim,
    geom,
    pix,
    lo,
    hi,
    cam,
    tri_offsets,
    attrs,
    tex_id,
    tex_offsets,
    texels,
    sun,
    colors,
    flags,
    scalars,
    lamps,
    shadow,
    out,
):
    """Linear radiance of the rays ``lo:hi`` that hit, written to ``out`` ``[3, H * W]``
    float32 at their pixels ``pix``.

    ``cam`` ``[3]`` float64 ray origin; ``tri_offsets`` ``[G]`` first global triangle id of
    each Embree geometry; ``attrs`` ``[T, N_ATTRS]`` float32 and ``tex_id`` ``[T]`` int32
    per triangle; ``tex_offsets``, ``texels`` the atlas (``TextureAtlas.offsets_flat``,
    ``texels_u32``); ``sun`` ``[3]`` float32 towards the sun; ``colors`` ``[6, 3]`` float32;
    ``flags`` (sun, shadows, emission, gloss, lamps, lamps per storey, fog); ``scalars``
    (lamp gain, -fog extinction (1/m), storey height (m)); ``lamps`` (xyz ``[K, 3]``,
    storey ``[K]``) float64; ``shadow`` as ``SunShadowMaps.lookup`` returns it.

    Per hit: facing normal, triplanar texture lookup at the footprint's mip level, sky /
    ground ambient, Lambert sun (shadow-mapped), the nearest point lamps, emission, glossy
    sky and sun reflections, distance fog. Float32 where the light is computed, float64 for
    world positions (texture coordinates, shadow and lamp geometry).
    """
    sun_on, shadows_on, emissive, glossy, lamps_on, per_storey, fog_on = flags
    lamp_gain, neg_extinction, floor_height_m = scalars
    lamp_xyz, lamp_storey = lamps
    depth_map, tri_map, basis, a0, b0, inv_texel, n_texels, texel_m = shadow
    one, zero = np.float32(1.0), np.float32(0.0)
    bias_slope, min_ndl = np.float32(1.5 * texel_m), np.float32(1e-3)
    for i in range(lo, hi):
        t = t_hit[i]
        if not np.isfinite(t):
            continue
        tri = np.int32(prim[i])
        if tri_offsets.size > 1:
            tri += np.int32(tri_offsets[geom[i]])
        dx, dy, dz = rays[i, 3], rays[i, 4], rays[i, 5]
        gx, gy, gz = attrs[tri, GX], attrs[tri, GY], attrs[tri, GZ]
        d_dot_n = dx * gx + dy * gy + dz * gz
        sign = -one if d_dot_n > zero else one
        nx, ny, nz = gx * sign, gy * sign, gz * sign  # facing the camera
        cos_inc = abs(d_dot_n)
        px = cam[0] + np.float64(t * dx)
        py = cam[1] + np.float64(t * dy)
        pz = cam[2] + np.float64(t * dz)

        # Triplanar UV: horizontal surfaces use world x/y, walls a horizontal tangent and -z.
        if abs(gz) > np.float32(0.7):
            su, sv = px, py
        else:
            inv_len = one / np.sqrt(gx * gx + gy * gy + np.float32(1e-12))
            su, sv = (px * -gy + py * gx) * inv_len, -pz
        u = su * attrs[tri, INV_TILE] + attrs[tri, U_OFF]
        v = sv * attrs[tri, INV_TILE] + attrs[tri, V_OFF]
        level = attrs[tri, LEVEL_BIAS] + np.float32(np.log2(t / max(cos_inc, np.float32(0.1))))
        texel = texels[texel_index(tex_offsets, tex_id[tri], u, v, level)]

        sun_ndl = zero
        if sun_on:
            sun_ndl = max(nx * sun[0] + ny * sun[1] + nz * sun[2], zero)
            if shadows_on and sun_ndl > zero:
                # Sun shadow map (``SunShadowMaps.lookup``): plane coordinates, height
                # towards the sun; a slope-scaled depth bias avoids shadow acne.
                sa = px * basis[0, 0] + py * basis[1, 0] + pz * basis[2, 0]
                sb = px * basis[0, 1] + py * basis[1, 1] + pz * basis[2, 1]
                height = px * basis[0, 2] + py * basis[1, 2] + pz * basis[2, 2]
                si = np.int32(np.floor((sa - a0) * inv_texel))
                sj = np.int32(np.floor((sb - b0) * inv_texel))
                if si >= 0 and si < n_texels and sj >= 0 and sj < n_texels:  # else lit
                    idx = sj * n_texels + si
                    tan = np.sqrt(max(one - sun_ndl * sun_ndl, zero)) / max(sun_ndl, min_ndl)
                    bias = np.float32(0.03) + bias_slope * min(tan, np.float32(6.0))
                    if height < depth_map[idx, 0] - bias and tri_map[idx, 1] != tri:
                        sun_ndl = zero
        lamp = zero
        if lamps_on:
            storey = 0.0
            if per_storey:
                storey = np.floor((pz + np.float64(np.float32(0.05) * nz)) / floor_height_m)
            for k in range(lamp_xyz.shape[0]):
                if per_storey and storey != lamp_storey[k]:
                    continue
                lx, ly, lz = lamp_xyz[k, 0] - px, lamp_xyz[k, 1] - py, lamp_xyz[k, 2] - pz
                facing = lx * nx + ly * ny + lz * nz
                if facing <= 0.0:  # adds exactly nothing
                    continue
                d2 = lx * lx + ly * ly + lz * lz + 0.05
                r_m = np.sqrt(d2)
                # Lamps shine mostly downwards: ceilings and lamp posts stay dim.
                down = 0.15 + 0.85 * min(max(lz / r_m, 0.0), 1.0)
                lamp = np.float32(lamp + facing * down / (d2 * r_m))
            lamp *= lamp_gain

        # Fresnel sky reflection and sun highlight of glossy surfaces.
        gloss = attrs[tri, GLOSS] if glossy else zero
        weight = highlight = zero
        if gloss != zero:
            x = one - cos_inc
            x2 = x * x
            weight = gloss * (np.float32(0.04) + np.float32(0.96) * (x2 * x2 * x))
            if sun_on and gloss >= np.float32(0.5) and sun_ndl > zero:
                ci = np.float32(2.0) * cos_inc
                hs = (dx + ci * nx) * sun[0] + (dy + ci * ny) * sun[1] + (dz + ci * nz) * sun[2]
                hs = max(hs, zero)
                for _ in range(6):
                    hs *= hs  # hs ** 64
                highlight = hs * (gloss * np.float32(4.0))
        fog = np.exp(neg_extinction * t) if fog_on else one

        p = pix[i]
        for k in range(3):
            albedo = attrs[tri, A0 + k] + attrs[tri, A1 + k] * np.float32((texel >> (8 * k)) & 0xFF)
            irr = colors[AMB_MID, k] + nz * colors[AMB_HALF, k]
            if sun_on:
                irr += sun_ndl * colors[SUN_RGB, k]
            if lamps_on:
                irr += lamp * colors[LAMP_RGB, k]
            c = albedo * irr
            if emissive:
                c += attrs[tri, EMISSION + k] * np.float32(texel >> 24)
            if gloss != zero:
                c += weight * colors[GLOSS_SKY, k]
                if highlight != zero:
                    c += highlight * colors[SUN_RGB, k]
            if fog_on:
                c = colors[FOG_RGB, k] + (c - colors[FOG_RGB, k]) * fog
            out[k, p] = c
