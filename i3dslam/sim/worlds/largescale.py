"""The "Large-scale" world: one long open route from a town street into wild hills.

The first ``_STREET_FRACTION`` of the route is a flat street (buildings on both sides, a road
with parked cars on the right, street lamps); after a transition the route becomes a dirt
trail through hilly terrain with meadows, forest patches, bushes and rocks. Headings stay
within +-60 degrees of world +x, so the route never crosses itself.

Only a corridor of ``_CORRIDOR_M`` either side of the route is meshed (height field cells of
``_CELL_M``), which keeps 2 km of route near 200k triangles. Near the trail the ground is
levelled across to the route height, so the route z follows the terrain and stays walkable.
"""

from __future__ import annotations

import logging

import numpy as np
from scipy.ndimage import gaussian_filter1d

from ..materials import Material
from ..mesh import MeshBuilder
from ..world import DynamicSlot, World, WorldStyle
from .objects import (
    add_bush,
    add_fence,
    add_lamp,
    add_ribbon,
    add_rock,
    add_sign,
    add_tree,
    place_buildings_along,
)
from .routes import (
    ROUTE_SPACING_M,
    Occupancy,
    Placer,
    Route,
    disc_samples,
    polyline_arclength,
    resample_polyline,
    smooth_noise_1d,
)

log = logging.getLogger(__name__)

WALK_HALF_WIDTH_M = 2.0
_STREET_FRACTION = 0.45
_CORRIDOR_M = 60.0
_CELL_M = 2.5
_MAX_HEADING_RAD = np.radians(60.0)


def _route_xy(rng: np.random.Generator, length_m: float) -> tuple[np.ndarray, float]:
    """Open route ``[N, 2]`` and the arc length where the street ends."""
    ds = 0.5
    n = int(np.ceil(length_m / ds)) + 1
    s = np.linspace(0.0, length_m, n)
    s_street = _STREET_FRACTION * length_m
    # Street: straight blocks joined by turns; trail: a smooth meander.
    heading = np.zeros(n)
    pos, h = 0.0, 0.0
    while pos < s_street:
        block = rng.uniform(50.0, 160.0)
        heading[(s >= pos) & (s < min(pos + block, s_street))] = h
        h = float(np.clip(h + rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 0.9), -0.9, 0.9))
        pos += block
    trail = s >= s_street
    heading[trail] = heading[~trail][-1] if (~trail).any() else 0.0
    heading[trail] += 0.85 * smooth_noise_1d(s[trail] - s_street, rng, 60.0, 300.0)
    heading = gaussian_filter1d(heading, sigma=8.0 / ds, mode="nearest")  # rounded corners
    heading = np.clip(heading, -_MAX_HEADING_RAD, _MAX_HEADING_RAD)
    step = np.stack([np.cos(heading[:-1]), np.sin(heading[:-1])], axis=1) * ds
    xy = np.concatenate([[[0.0, 0.0]], np.cumsum(step, axis=0)])
    return xy, s_street


class _Terrain:
    """Ground height: flat street, rolling hills on the trail, levelled near the route."""

    def __init__(self, rng: np.random.Generator, route_xy: np.ndarray, s_street: float) -> None:
        n_waves = 7
        wavelength = np.exp(rng.uniform(np.log(35.0), np.log(220.0), n_waves))
        direction = rng.uniform(0.0, np.pi, n_waves)
        self._k = (
            2.0 * np.pi / wavelength[:, None] * np.stack([np.cos(direction), np.sin(direction)], 1)
        )
        # Each wave's slope is at most 0.06, so the sum stays below ~25% and mostly < 12%.
        self._amp = 0.06 * wavelength / (2.0 * np.pi) * rng.uniform(0.5, 1.0, n_waves)
        self._phase = rng.uniform(0.0, 2.0 * np.pi, n_waves)
        i_street = min(int(s_street / ROUTE_SPACING_M), len(route_xy) - 1)
        self._x_blend = float(route_xy[i_street, 0])
        self.blend_m = max(min(60.0, 0.05 * s_street), 2.0)

    def wildness(self, xy: np.ndarray) -> np.ndarray:
        """0 on the street, 1 in the wild, ``[M]`` for points ``[M, 2]``."""
        t = np.clip((xy[:, 0] - self._x_blend) / self.blend_m, 0.0, 1.0)
        return t * t * (3.0 - 2.0 * t)

    def hills(self, xy: np.ndarray) -> np.ndarray:
        waves = np.sin(xy @ self._k.T + self._phase) * self._amp
        return waves.sum(axis=1) * self.wildness(xy)

    def attach_route(self, route_xy: np.ndarray) -> np.ndarray:
        """Route heights ``[N]`` (smoothed hills); afterwards ``height`` levels the path."""
        z = gaussian_filter1d(self.hills(route_xy), sigma=10.0 / ROUTE_SPACING_M, mode="nearest")
        self._route = Route(np.column_stack([route_xy, z]), closed=False)
        self._route_z = z
        self._tree = self._route._tree
        self._dense_z = np.interp(
            np.linspace(0.0, 1.0, self._tree.n), np.linspace(0.0, 1.0, len(z)), z
        )  # heights of the route's dense KD-tree samples (uniform in arc length)
        return z

    def height(self, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        d, i = self._tree.query(xy)
        t = np.clip((d - 3.0) / 9.0, 0.0, 1.0)
        blend = t * t * (3.0 - 2.0 * t)
        return (1.0 - blend) * self._dense_z[i] + blend * self.hills(xy)


def _terrain_mesh(
    builder: MeshBuilder, rng: np.random.Generator, terrain: _Terrain, route: Route
) -> None:
    """Height field over the route corridor only (cells whose centre is within the corridor)."""
    lo = route.xyz[:, :2].min(0) - _CORRIDOR_M - _CELL_M
    hi = route.xyz[:, :2].max(0) + _CORRIDOR_M + _CELL_M
    xs = np.arange(lo[0], hi[0] + _CELL_M, _CELL_M)
    ys = np.arange(lo[1], hi[1] + _CELL_M, _CELL_M)
    cx, cy = np.meshgrid(xs[:-1] + _CELL_M / 2, ys[:-1] + _CELL_M / 2)
    centres = np.stack([cx.ravel(), cy.ravel()], axis=1)
    used = route.distance_xy(centres) <= _CORRIDOR_M
    cell = np.flatnonzero(used)
    nx = len(xs)
    row, col = cell // (nx - 1), cell % (nx - 1)
    a = row * nx + col
    quads = np.stack([a, a + 1, a + nx + 1, a + nx], axis=1)  # [C, 4] grid-vertex indices
    vid, inverse = np.unique(quads, return_inverse=True)
    quads = inverse.reshape(-1, 4)
    vxy = np.stack([xs[vid % nx], ys[vid // nx]], axis=1)
    verts = np.column_stack([vxy, terrain.height(vxy)])
    tris = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    # Materials: grass on the street; grass/dirt/rock patches in the wild.
    c_xy = centres[cell]
    wild = terrain.wildness(c_xy)
    k = rng.normal(0.0, 2.0 * np.pi / 40.0, (3, 2))
    ph = rng.uniform(0.0, 2.0 * np.pi, 3)
    patch = np.sin(c_xy @ k.T + ph).sum(1) / 3.0
    mat = np.full(len(cell), Material.GRASS, dtype=np.int16)
    mat[(wild > 0.5) & (patch < -0.25)] = Material.DIRT
    mat[(wild > 0.5) & (patch > 0.55)] = Material.ROCK
    builder.add_triangles(verts, tris, np.concatenate([mat, mat]))


def _plan_route(seed: int, length_xy_m: float):
    """Random stream, route ``xy`` ``[N, 2]``, route heights ``[N]``, street end, terrain."""
    rng = np.random.default_rng([seed, 202])
    xy, s_street = _route_xy(rng, length_xy_m)
    xy = resample_polyline(xy, ROUTE_SPACING_M, closed=False)
    terrain = _Terrain(rng, xy, s_street)
    z = terrain.attach_route(xy)
    return rng, xy, z, s_street, terrain


def build_largescale(seed: int, route_length_m: float, style: WorldStyle = WorldStyle()) -> World:
    """The large-scale world with an open route of ``route_length_m`` (deterministic in
    ``seed`` and ``style``; the default style gives the preset worlds)."""
    # Hills lengthen the route in 3D: plan it once, then rescale its horizontal length.
    rng, xy, z, s_street, terrain = _plan_route(seed, route_length_m)
    length_3d = polyline_arclength(np.column_stack([xy, z]), closed=False)[-1]
    if abs(length_3d - route_length_m) > 0.01 * route_length_m:
        rng, xy, z, s_street, terrain = _plan_route(seed, route_length_m**2 / length_3d)
    route = Route(np.column_stack([xy, z]), closed=False)
    L = route.length_m
    s_street = min(s_street, L)
    lo, hi = xy.min(0) - _CORRIDOR_M, xy.max(0) + _CORRIDOR_M
    placer = Placer(route, Occupancy(lo, hi))
    builder = MeshBuilder()
    _terrain_mesh(builder, rng, terrain, route)

    def ground(p: np.ndarray) -> np.ndarray:
        return terrain.height(np.asarray(p).reshape(-1, 2))

    def ground3(p: np.ndarray) -> np.ndarray:
        return np.array([p[0], p[1], ground(p)[0]])

    lamps: list[np.ndarray] = []
    slots: list[DynamicSlot] = []
    s_wild = min(s_street + 2.0 * terrain.blend_m, L)

    # ---- street part: sidewalk, road on the right, far sidewalk, buildings both sides.
    if s_street > 1.0:
        add_ribbon(builder, route, -2.0, 2.0, 0.04, Material.SIDEWALK, (0.0, s_street))
        add_ribbon(builder, route, -3.0, -10.0, 0.02, Material.ASPHALT, (0.0, s_street))
        add_ribbon(builder, route, -10.0, -12.0, 0.05, Material.SIDEWALK, (0.0, s_street))
        s_band = np.arange(0.0, s_street, 0.5)
        for lat in np.arange(-3.3, -12.5, -0.5):
            placer.occupancy.mark(route.offset_xy(s_band, np.full(len(s_band), lat)))
        s = rng.uniform(0.0, 8.0)
        while s < s_street:
            p = route.offset_xy([s], [-2.5])[0]
            if placer.claim(disc_samples(p, 0.2), 2.2):
                lamps.append(
                    add_lamp(builder, ground3(p), route.left_xy([s])[0], rng.uniform(5, 7))
                )
            s += rng.uniform(18.0, 30.0)
        s = rng.uniform(0.0, 6.0)
        while s < s_street:
            if rng.random() < 0.7:
                p = route.offset_xy([s], [-8.9])[0]
                slots.append(DynamicSlot(ground3(p), float(route.yaw_rad([s])[0]), "car"))
            s += rng.uniform(5.6, 7.5)
        place_buildings_along(
            builder,
            rng,
            placer,
            (0.0, s_street),
            +1.0,
            (6.0, 18.0),
            (5.0, 22.0),
            ground,
            (1.0, 8.0),
            style.building_height_scale,
        )
        place_buildings_along(
            builder,
            rng,
            placer,
            (0.0, s_street),
            -1.0,
            (13.5, 20.0),
            (5.0, 22.0),
            ground,
            (1.0, 8.0),
            style.building_height_scale,
        )
        place_buildings_along(
            builder,
            rng,
            placer,
            (0.0, s_street),
            +1.0,
            (26.0, 36.0),
            (8.0, 30.0),
            ground,
            (2.0, 14.0),
            style.building_height_scale,
        )
        s = rng.uniform(0.0, 10.0)
        while s < s_street:
            lat = rng.uniform(3.0, 4.5) if rng.random() < 0.5 else rng.uniform(-11.6, -10.4)
            p = route.offset_xy([s], [lat])[0]
            if placer.claim(disc_samples(p, 0.4), 2.9):
                slots.append(DynamicSlot(ground3(p), float(route.yaw_rad([s])[0]), "person"))
            s += rng.uniform(8.0, 16.0)
        s = rng.uniform(0.0, 10.0)
        while s < s_street:
            p = route.offset_xy([s], [rng.choice([2.8, -12.6])])[0]
            if placer.claim(disc_samples(p, 0.7), 2.3):
                add_sign(builder, ground3(p), float(route.yaw_rad([s])[0]), rng)
            s += rng.uniform(15.0, 40.0) / style.furniture_density

    # ---- trail part: dirt path, forest patches, meadows, bushes, rocks, a few fences.
    if L - s_street > 1.0:
        add_ribbon(builder, route, -1.3, 1.3, 0.04, Material.DIRT, (s_street, L))
    s_all = np.arange(0.0, L + 1.0, 1.0)
    forest = 0.5 + 0.5 * smooth_noise_1d(s_all, rng, 80.0, 400.0)
    n_trees = 0
    n_attempts = int(max(L - s_wild, 0.0) * 2.0 * style.vegetation_density)
    for _ in range(n_attempts):
        s = rng.uniform(s_wild, L)
        dens = forest[int(s)]
        if rng.random() > 0.1 + 0.9 * dens:
            continue
        height = rng.uniform(4.0, 16.0)
        clearance = WALK_HALF_WIDTH_M + 0.3 + 0.42 * height
        side = rng.choice([-1.0, 1.0])
        lat = side * (clearance + rng.exponential(12.0))
        if abs(lat) > _CORRIDOR_M - 15.0:
            continue
        p = route.offset_xy([s], [lat])[0]
        if placer.claim(disc_samples(p, 1.0), clearance):
            add_tree(builder, rng, ground3(p), height, rng.random() < 0.5)
            n_trees += 1
    for _ in range(int(max(L - s_wild, 0.0) * 0.8 * style.vegetation_density)):
        s = rng.uniform(s_wild, L)
        r = rng.uniform(0.4, 1.4)
        clearance = WALK_HALF_WIDTH_M + 0.2 + 1.2 * r
        p = route.offset_xy([s], [rng.choice([-1.0, 1.0]) * (clearance + rng.exponential(6.0))])[0]
        if placer.claim(disc_samples(p, r), clearance):
            add_bush(builder, rng, ground3(p), r)
    for _ in range(int(max(L - s_wild, 0.0) * 0.3)):
        s = rng.uniform(s_wild, L)
        size = rng.uniform(0.4, 2.5)
        clearance = WALK_HALF_WIDTH_M + 0.3 + 0.6 * size
        p = route.offset_xy([s], [rng.choice([-1.0, 1.0]) * (clearance + rng.exponential(8.0))])[0]
        if placer.claim(disc_samples(p, 0.5 * size), clearance):
            add_rock(builder, rng, ground3(p), size)
    s = s_wild + rng.uniform(0.0, 60.0)
    while s < L - 10.0:  # pasture fences and way-marker signs now and then
        lat = rng.choice([-1.0, 1.0]) * rng.uniform(3.5, 6.0)
        run = rng.uniform(10.0, 40.0)
        s_posts = np.arange(s, min(s + run, L - 1.0), 2.5)
        pts = route.offset_xy(s_posts, np.full(len(s_posts), lat))
        ok = [placer.claim(disc_samples(q, 0.2), abs(lat) - 0.5) for q in pts]
        n_ok = ok.index(False) if False in ok else len(ok)
        if n_ok >= 2:
            add_fence(builder, np.array([ground3(q) for q in pts[:n_ok]]), Material.FENCE_WOOD, 1.1)
        p = route.offset_xy([s + run + 5.0], [-lat / abs(lat) * 2.7])[0]
        if placer.claim(disc_samples(p, 0.5), 2.3):
            add_sign(builder, ground3(p), float(route.yaw_rad([s])[0]), rng)
        s += run + rng.uniform(40.0, 150.0)
    s = s_wild + rng.uniform(0.0, 20.0)
    while s < L:
        p = route.offset_xy([s], [rng.choice([3.0, -3.0])])[0]
        if placer.claim(disc_samples(p, 0.4), 2.9):
            slots.append(DynamicSlot(ground3(p), float(route.yaw_rad([s])[0]), "person"))
        s += rng.uniform(20.0, 60.0)

    mesh = builder.build()
    log.debug(
        "largescale: street %.0f m, %d trees, %d triangles", s_street, n_trees, mesh.n_triangles
    )
    return World(
        name="largescale",
        seed=seed,
        static_mesh=mesh,
        route_xyz=route.xyz,
        route_closed=False,
        walk_half_width_m=WALK_HALF_WIDTH_M,
        lamps_xyz=np.asarray(lamps, dtype=np.float64).reshape(-1, 3),
        dynamic_slots=slots,
    )
