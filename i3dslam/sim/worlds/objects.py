"""Low-poly objects of the procedural worlds: each ``add_*`` turns one object (building,
tree, lamp, fence, ...) into triangles on a ``MeshBuilder``."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..materials import Material
from ..mesh import MeshBuilder
from .routes import Placer, Route, rect_samples

# --------------------------------------------------------------------------- primitives


def _quads(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Quads ``[K, 4, 3]`` -> vertices ``[4K, 3]`` and triangles ``[2K, 3]``."""
    k = len(corners)
    base = 4 * np.arange(k)[:, None]
    tris = np.concatenate([base + [0, 1, 2], base + [0, 2, 3]])
    return corners.reshape(-1, 3), tris


def add_quads(
    builder: MeshBuilder, corners: np.ndarray, material: Material, object_id: int
) -> None:
    """Many planar quads ``[K, 4, 3]`` (corners in order) as one call."""
    if len(corners):
        verts, tris = _quads(np.asarray(corners, dtype=np.float64))
        builder.add_triangles(verts, tris, material, object_id)


def wall_quads(
    origin_xyz: np.ndarray,
    u_xy: np.ndarray,
    n_xy: np.ndarray,
    u_m: np.ndarray,
    z_m: np.ndarray,
    half_w_m: float | np.ndarray,
    half_h_m: float | np.ndarray,
    proud_m: float,
) -> np.ndarray:
    """Vertical rectangles ``[K, 4, 3]`` on a wall, e.g. windows, doors, posters.

    The wall passes through ``origin_xyz`` with horizontal direction ``u_xy`` and outward
    normal ``n_xy``; rectangle ``k`` is centred at ``u_m[k]`` along the wall and height
    ``z_m[k]`` above the origin, ``proud_m`` in front of the wall.
    """
    u_m, z_m = np.asarray(u_m, dtype=np.float64), np.asarray(z_m, dtype=np.float64)
    hw = np.broadcast_to(half_w_m, u_m.shape)
    hh = np.broadcast_to(half_h_m, u_m.shape)
    u3 = np.array([u_xy[0], u_xy[1], 0.0])
    n3 = np.array([n_xy[0], n_xy[1], 0.0])
    z3 = np.array([0.0, 0.0, 1.0])
    centres = np.asarray(origin_xyz) + proud_m * n3 + u_m[:, None] * u3 + z_m[:, None] * z3
    signs = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    offs = signs[None] * np.stack([hw, hh], axis=-1)[:, None, :]  # [K, 4, 2]
    return centres[:, None, :] + offs[..., :1] * u3 + offs[..., 1:] * z3


def _window_rows(
    rng: np.random.Generator, facade_len_m: float, n_storeys: int, storey_m: float, spacing_m: float
) -> tuple[np.ndarray, np.ndarray]:
    n_cols = int((facade_len_m - 1.5) // spacing_m)
    if n_cols < 1 or n_storeys < 1:
        return np.zeros(0), np.zeros(0)
    cols = (np.arange(n_cols) - (n_cols - 1) / 2.0) * spacing_m
    rows = (np.arange(n_storeys) + 0.55) * storey_m
    uu, zz = np.meshgrid(cols, rows)
    keep = rng.random(uu.shape) > 0.08  # a few blind windows break the regularity
    return uu[keep], zz[keep]


def add_building(
    builder: MeshBuilder,
    rng: np.random.Generator,
    center_xy: np.ndarray,
    base_z_m: float,
    length_m: float,
    depth_m: float,
    height_m: float,
    yaw_rad: float,
    facade: Material,
) -> int:
    """A box building with windows and a flat or gabled roof; returns its object id.

    ``length_m`` runs along ``yaw_rad``; the box extends 0.5 m below ``base_z_m`` so that it
    stands on uneven ground without gaps.
    """
    oid = builder.new_object_id()
    cx, cy = float(center_xy[0]), float(center_xy[1])
    builder.add_box(
        [cx, cy, base_z_m + (height_m - 0.5) / 2.0],
        [length_m, depth_m, height_m + 0.5],
        facade,
        yaw_rad,
        object_id=oid,
    )
    ex = np.array([np.cos(yaw_rad), np.sin(yaw_rad)])
    ey = np.array([-ex[1], ex[0]])
    storey_m = rng.uniform(2.9, 3.6)
    n_storeys = max(1, int(height_m / storey_m))
    spacing_m = rng.uniform(2.2, 4.0)
    win_hw, win_hh = rng.uniform(0.45, 0.9), rng.uniform(0.6, 0.95)
    glassy = facade == Material.FACADE_GLASS
    window_oid = builder.new_object_id()
    ground = np.array([cx, cy, base_z_m])
    faces = [
        (ey, ex, depth_m / 2, length_m),
        (-ey, -ex, depth_m / 2, length_m),
        (ex, -ey, length_m / 2, depth_m),
        (-ex, ey, length_m / 2, depth_m),
    ]
    for n_xy, u_xy, half_depth, facade_len in faces:
        origin = ground + half_depth * np.array([n_xy[0], n_xy[1], 0.0])
        if glassy:
            # Concrete floor bands and mullions give the glass tower visible structure.
            z_b = (np.arange(1, n_storeys + 1) * storey_m).clip(max=height_m - 0.2)
            bands = wall_quads(
                origin, u_xy, n_xy, np.zeros_like(z_b), z_b, facade_len / 2, 0.18, 0.04
            )
            add_quads(builder, bands, Material.CONCRETE, window_oid)
            u_m = np.arange(-facade_len / 2 + spacing_m, facade_len / 2, spacing_m)
            mull = wall_quads(
                origin, u_xy, n_xy, u_m, np.full_like(u_m, height_m / 2), 0.08, height_m / 2, 0.05
            )
            add_quads(builder, mull, Material.METAL_POLE, window_oid)
        else:
            u_m, z_m = _window_rows(rng, facade_len, n_storeys, storey_m, spacing_m)
            wins = wall_quads(origin, u_xy, n_xy, u_m, z_m, win_hw, win_hh, 0.04)
            add_quads(builder, wins, Material.FACADE_GLASS, window_oid)
            if facade_len > 6.0 and rng.random() < 0.6:
                door = wall_quads(
                    origin, u_xy, n_xy, [rng.uniform(-0.3, 0.3) * facade_len], [1.1], 0.8, 1.1, 0.05
                )
                add_quads(builder, door, Material.DOOR_WOOD, window_oid)
    top = base_z_m + height_m
    if height_m < 10.0 and rng.random() < 0.6:
        _add_gable_roof(builder, cx, cy, top, length_m, depth_m, yaw_rad, facade, oid)
    else:
        builder.add_box(
            [cx, cy, top + 0.2],
            [length_m + 0.4, depth_m + 0.4, 0.4],
            Material.ROOF,
            yaw_rad,
            object_id=oid,
        )
        if rng.random() < 0.5:  # rooftop plant room
            size = [rng.uniform(2, 0.4 * length_m + 2), rng.uniform(2, 0.4 * depth_m + 2), 2.2]
            off = rng.uniform(-0.2, 0.2, 2) * [length_m, depth_m]
            c = np.array([cx, cy]) + off[0] * ex + off[1] * ey
            builder.add_box([c[0], c[1], top + 1.4], size, Material.CONCRETE, yaw_rad)
    return oid


def _add_gable_roof(builder, cx, cy, top, length_m, depth_m, yaw_rad, facade, oid) -> None:
    rise = min(0.35 * depth_m, 4.0)
    hl, hd = length_m / 2 + 0.3, depth_m / 2 + 0.4
    local = np.array(
        [[-hl, -hd, 0], [hl, -hd, 0], [hl, 0, rise], [-hl, 0, rise], [-hl, hd, 0], [hl, hd, 0]],
        dtype=np.float64,
    )
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    verts = local @ R.T + [cx, cy, top]
    builder.add_triangles(verts, [[0, 1, 2], [0, 2, 3], [4, 3, 2], [4, 2, 5]], Material.ROOF, oid)
    gables = verts[[0, 3, 4, 1, 5, 2]]
    builder.add_triangles(gables, [[0, 1, 2], [3, 4, 5]], facade, oid)


def add_tree(
    builder: MeshBuilder,
    rng: np.random.Generator,
    base_xyz: np.ndarray,
    height_m: float,
    conifer: bool,
) -> float:
    """A tree standing at ``base_xyz``; returns the crown radius (m) for clearance checks."""
    oid = builder.new_object_id()
    base = np.asarray(base_xyz, dtype=np.float64) - [0.0, 0.0, 0.3]
    trunk_r = 0.08 + 0.02 * height_m * rng.uniform(0.7, 1.3)
    if conifer:
        crown_r = 0.22 * height_m * rng.uniform(0.8, 1.2)
        builder.add_cylinder(base, trunk_r, 0.4 * height_m + 0.3, Material.BARK, 6, object_id=oid)
        z0 = base[2] + 0.3 + 0.25 * height_m
        builder.add_cylinder(
            [base[0], base[1], z0],
            crown_r,
            0.5 * height_m,
            Material.FOLIAGE,
            7,
            top_radius=0.0,
            object_id=oid,
        )
        z1 = z0 + 0.35 * height_m
        builder.add_cylinder(
            [base[0], base[1], z1],
            0.7 * crown_r,
            0.4 * height_m,
            Material.FOLIAGE,
            7,
            top_radius=0.0,
            object_id=oid,
        )
        return crown_r
    crown_r = 0.28 * height_m * rng.uniform(0.8, 1.2)
    builder.add_cylinder(
        base,
        trunk_r,
        0.6 * height_m + 0.3,
        Material.BARK,
        6,
        top_radius=0.7 * trunk_r,
        object_id=oid,
    )
    centre = base + [0.0, 0.0, 0.3 + 0.68 * height_m]
    radii = crown_r * np.array([rng.uniform(0.85, 1.15), rng.uniform(0.85, 1.15), 0.0])
    radii[2] = min(0.32 * height_m, 1.2 * crown_r)
    builder.add_ellipsoid(centre, radii, Material.FOLIAGE, rings=4, segments=7, object_id=oid)
    if rng.random() < 0.4:  # a second, offset crown lump
        off = rng.uniform(-0.4, 0.4, 3) * crown_r
        builder.add_ellipsoid(
            centre + off + [0, 0, 0.3 * radii[2]],
            0.65 * radii,
            Material.FOLIAGE,
            rings=4,
            segments=6,
            object_id=oid,
        )
    return crown_r


def add_bush(
    builder: MeshBuilder, rng: np.random.Generator, base_xyz: np.ndarray, radius_m: float
) -> None:
    """A flattened ellipsoid bush of horizontal radius ``radius_m`` on the ground."""
    radii = radius_m * np.array(
        [rng.uniform(0.8, 1.2), rng.uniform(0.8, 1.2), rng.uniform(0.5, 0.8)]
    )
    centre = np.asarray(base_xyz, dtype=np.float64) + [0.0, 0.0, 0.6 * radii[2]]
    builder.add_ellipsoid(centre, radii, Material.BUSH, rings=4, segments=7)


def add_rock(
    builder: MeshBuilder, rng: np.random.Generator, base_xyz: np.ndarray, size_m: float
) -> None:
    """A rock of about ``size_m`` across: a tilted-looking box or a lumpy ellipsoid."""
    base = np.asarray(base_xyz, dtype=np.float64)
    if rng.random() < 0.5:
        dims = size_m * rng.uniform(0.6, 1.0, 3) * [1.0, 1.0, 0.7]
        builder.add_box(base + [0, 0, 0.3 * dims[2]], dims, Material.ROCK, rng.uniform(0, np.pi))
    else:
        radii = 0.5 * size_m * rng.uniform(0.6, 1.0, 3) * [1.0, 1.0, 0.7]
        builder.add_ellipsoid(
            base + [0, 0, 0.4 * radii[2]], radii, Material.ROCK, rings=4, segments=6
        )


def add_lamp(
    builder: MeshBuilder, base_xyz: np.ndarray, arm_dir_xy: np.ndarray, height_m: float = 5.0
) -> np.ndarray:
    """A street lamp whose arm points along ``arm_dir_xy``; returns the head position ``[3]``."""
    oid = builder.new_object_id()
    base = np.asarray(base_xyz, dtype=np.float64)
    d = np.asarray(arm_dir_xy, dtype=np.float64)
    d = d / np.linalg.norm(d)
    yaw = float(np.arctan2(d[1], d[0]))
    builder.add_cylinder(
        base - [0, 0, 0.2],
        0.08,
        height_m + 0.2,
        Material.METAL_POLE,
        6,
        top_radius=0.06,
        object_id=oid,
    )
    arm_c = base[:2] + 0.5 * d
    builder.add_box(
        [arm_c[0], arm_c[1], base[2] + height_m - 0.05],
        [1.1, 0.08, 0.08],
        Material.METAL_POLE,
        yaw,
        object_id=oid,
    )
    head = np.array([base[0] + 1.0 * d[0], base[1] + 1.0 * d[1], base[2] + height_m - 0.18])
    builder.add_box(head, [0.55, 0.28, 0.14], Material.LAMP_HEAD, yaw, object_id=oid)
    return head


def add_fence(
    builder: MeshBuilder, points_xyz: np.ndarray, material: Material, height_m: float = 1.2
) -> None:
    """A fence through ``points_xyz`` ``[P, 3]`` (ground points): posts plus panels."""
    oid = builder.new_object_id()
    pts = np.asarray(points_xyz, dtype=np.float64)
    for p in pts:
        builder.add_box(
            p + [0, 0, height_m / 2 - 0.1],
            [0.12, 0.12, height_m + 0.2],
            Material.FENCE_WOOD if material == Material.FENCE_WOOD else Material.METAL_POLE,
            object_id=oid,
        )
    a, b = pts[:-1], pts[1:]
    lo, hi = (0.25, height_m) if material == Material.FENCE_WOOD else (0.05, height_m - 0.05)
    corners = np.stack([a + [0, 0, lo], b + [0, 0, lo], b + [0, 0, hi], a + [0, 0, hi]], axis=1)
    add_quads(builder, corners, material, oid)


def add_bench(builder: MeshBuilder, base_xyz: np.ndarray, yaw_rad: float) -> None:
    """A concrete bench (seat along ``yaw_rad``) with a backrest."""
    oid = builder.new_object_id()
    base = np.asarray(base_xyz, dtype=np.float64)
    ex = np.array([np.cos(yaw_rad), np.sin(yaw_rad), 0.0])
    ey = np.array([-ex[1], ex[0], 0.0])
    builder.add_box(
        base + [0, 0, 0.43], [1.8, 0.5, 0.08], Material.CONCRETE, yaw_rad, object_id=oid
    )
    for sgn in (-1.0, 1.0):
        builder.add_box(
            base + 0.75 * sgn * ex + [0, 0, 0.2],
            [0.12, 0.45, 0.42],
            Material.CONCRETE,
            yaw_rad,
            object_id=oid,
        )
    builder.add_box(
        base + 0.25 * ey + [0, 0, 0.75],
        [1.8, 0.07, 0.5],
        Material.FENCE_WOOD,
        yaw_rad,
        object_id=oid,
    )


def add_bin(builder: MeshBuilder, base_xyz: np.ndarray) -> None:
    builder.add_cylinder(np.asarray(base_xyz, dtype=np.float64), 0.3, 0.95, Material.CONCRETE, 8)


def add_ribbon(
    builder: MeshBuilder,
    route: Route,
    lateral_a_m: float,
    lateral_b_m: float,
    z_offset_m: float,
    material: Material,
    s_range_m: tuple[float, float] | None = None,
    step_m: float = 2.0,
) -> None:
    """A strip between two lateral offsets along the route (roads, sidewalks, trails).

    It follows the route's height plus ``z_offset_m``; over the whole route when
    ``s_range_m`` is None (a closed route's strip closes on itself).
    """
    if s_range_m is None:
        s0, s1 = 0.0, route.length_m
    else:
        s0, s1 = s_range_m
    n = max(int(np.ceil((s1 - s0) / step_m)), 1)
    s = np.linspace(s0, s1, n + 1)
    if route.closed and s_range_m is None:
        s[-1] = s[0]  # the same ring of vertices closes the loop
    p = route.point(s)
    left = route.left_xy(s)
    z = p[:, 2] + z_offset_m
    va = np.column_stack([p[:, :2] + lateral_a_m * left, z])
    vb = np.column_stack([p[:, :2] + lateral_b_m * left, z])
    verts = np.stack([va, vb], axis=1).reshape(-1, 3)
    i = 2 * np.arange(n)[:, None]
    tris = np.concatenate([i + [0, 2, 3], i + [0, 3, 1]])
    builder.add_triangles(verts, tris, material)


def place_buildings_along(
    builder: MeshBuilder,
    rng: np.random.Generator,
    placer: Placer,
    s_range_m: tuple[float, float],
    side: float,
    setback_range_m: tuple[float, float],
    height_range_m: tuple[float, float],
    ground_z: Callable[[np.ndarray], np.ndarray],
    gap_range_m: tuple[float, float] = (2.0, 14.0),
    height_scale: float = 1.0,
) -> int:
    """A frontage of buildings on one ``side`` (+1 left, -1 right) of the route.

    Setback (path centre to the near facade), size, height, gaps and facade vary per
    building so that places look different. ``ground_z`` maps points ``[M, 2]`` to ground
    heights ``[M]``; ``height_scale`` multiplies every height. Returns how many buildings
    were placed.
    """
    route = placer.route
    s, s_end = s_range_m[0] + rng.uniform(0.0, 6.0), s_range_m[1]
    n_placed = 0
    while s < s_end:
        length, depth = rng.uniform(9.0, 32.0), rng.uniform(7.0, 18.0)
        setback = rng.uniform(*setback_range_m)
        tall = rng.random() < 0.15
        height = rng.uniform(*height_range_m) * (1.6 if tall else 1.0) * height_scale
        for _ in range(3):
            s_c = s + length / 2.0
            centre = route.offset_xy([s_c], [side * (setback + depth / 2.0)])[0]
            yaw = float(route.yaw_rad([s_c])[0])
            footprint = rect_samples(centre, length + 1.0, depth + 1.0, yaw)
            if placer.claim(footprint, setback_range_m[0]):
                base_z = float(ground_z(footprint).min())
                add_building(
                    builder, rng, centre, base_z, length, depth, height, yaw, pick_facade(rng)
                )
                n_placed += 1
                break
            length, depth = 0.7 * length, 0.8 * depth
            if length < 6.0:
                break
        s += length + rng.uniform(*gap_range_m)
    return n_placed


def add_hedge(
    builder: MeshBuilder,
    route: Route,
    s_range_m: tuple[float, float],
    lateral_m: float,
    height_m: float,
    width_m: float = 0.8,
) -> None:
    """A trimmed hedge (BUSH boxes, 2 m pieces) following the route at ``lateral_m``."""
    oid = builder.new_object_id()
    s = np.arange(s_range_m[0], s_range_m[1], 2.0) + 1.0
    pts = route.point(s)
    xy = route.offset_xy(s, np.full(len(s), lateral_m))
    for p, q, yaw in zip(pts, xy, route.yaw_rad(s), strict=True):
        builder.add_box(
            [q[0], q[1], p[2] + height_m / 2 - 0.1],
            [2.1, width_m, height_m + 0.2],
            Material.BUSH,
            float(yaw),
            object_id=oid,
        )


def add_bus_shelter(builder: MeshBuilder, base_xyz: np.ndarray, yaw_rad: float) -> None:
    """A glass bus shelter with an advertising panel, open towards ``-y`` of ``yaw_rad``."""
    oid = builder.new_object_id()
    base = np.asarray(base_xyz, dtype=np.float64)
    ex = np.array([np.cos(yaw_rad), np.sin(yaw_rad), 0.0])
    ey = np.array([-ex[1], ex[0], 0.0])
    builder.add_box(
        base + 0.7 * ey + [0, 0, 1.2],
        [3.6, 0.06, 2.2],
        Material.FACADE_GLASS,
        yaw_rad,
        object_id=oid,
    )
    builder.add_box(
        base + [0, 0, 2.4], [3.8, 1.6, 0.12], Material.METAL_POLE, yaw_rad, object_id=oid
    )
    for sgn in (-1.0, 1.0):
        builder.add_box(
            base + 1.8 * sgn * ex + [0, 0, 1.2],
            [0.06, 1.4, 2.3],
            Material.POSTER if sgn > 0 else Material.FACADE_GLASS,
            yaw_rad,
            object_id=oid,
        )


def add_sign(
    builder: MeshBuilder, base_xyz: np.ndarray, yaw_rad: float, rng: np.random.Generator
) -> None:
    """A sign post with a board (poster texture) facing along ``yaw_rad +- pi/2``."""
    oid = builder.new_object_id()
    base = np.asarray(base_xyz, dtype=np.float64)
    h = rng.uniform(2.0, 3.0)
    builder.add_cylinder(base - [0, 0, 0.2], 0.05, h + 0.2, Material.METAL_POLE, 6, object_id=oid)
    w, bh = rng.uniform(0.6, 1.4), rng.uniform(0.5, 1.0)
    builder.add_box(
        base + [0, 0, h - bh / 2], [w, 0.05, bh], Material.POSTER, yaw_rad, object_id=oid
    )


def pick_facade(rng: np.random.Generator) -> Material:
    """A facade material: brick and plaster mostly, some glass."""
    return [Material.FACADE_BRICK, Material.FACADE_PLASTER, Material.FACADE_GLASS][
        int(rng.choice(3, p=[0.4, 0.4, 0.2]))
    ]
