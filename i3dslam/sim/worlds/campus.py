"""The "Long-term" world: a university campus walked as one closed loop.

Cross-section of the loop (signed lateral offsets, positive = left = inside the loop, which
runs counter-clockwise)::

    inside  +25 .. +6   buildings, trees, bushes, fences, benches and bins near the path
            +2 .. -2    paved walking path (SIDEWALK), the route runs along its centre
            -2 .. -3    grass verge with the street lamps
            -3 .. -10   road (ASPHALT); cars park along its outer edge
           -10 .. -12   far sidewalk (people stand there)
    outside -13 .. -26  trees, metal fences, buildings

Nothing static comes closer than ``WALK_HALF_WIDTH_M`` to the centre line above the ground.
"""

from __future__ import annotations

import logging

import numpy as np

from ..materials import Material
from ..mesh import MeshBuilder
from ..world import DynamicSlot, World, WorldStyle
from .objects import (
    add_bench,
    add_bin,
    add_bus_shelter,
    add_bush,
    add_fence,
    add_hedge,
    add_lamp,
    add_ribbon,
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
    rect_samples,
    resample_polyline,
    smooth_noise_1d,
)

log = logging.getLogger(__name__)

WALK_HALF_WIDTH_M = 2.0
_ROAD = (-3.0, -10.0)
_CAR_LATERAL_M = -8.9
_FAR_WALK = (-10.0, -12.0)


def _loop_xy(rng: np.random.Generator, length_m: float) -> np.ndarray:
    """A perturbed polygon with rounded corners, counter-clockwise, of perimeter ``length_m``."""
    n = int(rng.integers(5, 8))
    ang = 2.0 * np.pi * (np.arange(n) + rng.uniform(-0.2, 0.2, n)) / n
    radius = rng.uniform(0.8, 1.2, n)
    poly = np.stack([radius * np.cos(ang), radius * np.sin(ang)], axis=1)
    # Extra control points near each corner keep edges straight under Chaikin smoothing.
    nxt = np.roll(poly, -1, axis=0)
    ctrl = np.stack([poly, 0.8 * poly + 0.2 * nxt, 0.2 * poly + 0.8 * nxt], axis=1).reshape(-1, 2)
    for _ in range(4):
        q = np.roll(ctrl, -1, axis=0)
        ctrl = np.stack([0.75 * ctrl + 0.25 * q, 0.25 * ctrl + 0.75 * q], axis=1).reshape(-1, 2)
    perimeter = np.linalg.norm(np.diff(np.concatenate([ctrl, ctrl[:1]]), axis=0), axis=1).sum()
    return ctrl * (length_m / perimeter)


def build_campus(seed: int, route_length_m: float, style: WorldStyle = WorldStyle()) -> World:
    """The campus world with a closed route of ``route_length_m`` (deterministic in ``seed``
    and ``style``; the default style gives the preset worlds)."""
    rng = np.random.default_rng([seed, 101])
    xy = resample_polyline(_loop_xy(rng, route_length_m), ROUTE_SPACING_M, closed=True)
    route = Route(np.column_stack([xy, np.zeros(len(xy))]), closed=True)
    L = route.length_m
    margin = 45.0
    lo, hi = xy.min(0) - margin, xy.max(0) + margin
    placer = Placer(route, Occupancy(lo, hi))
    flat = lambda pts: np.zeros(len(np.atleast_2d(pts)))  # noqa: E731
    builder = MeshBuilder()

    # Ground, path, road, far sidewalk.
    xs = np.linspace(lo[0], hi[0], max(int((hi[0] - lo[0]) / 5.0), 1) + 1)
    ys = np.linspace(lo[1], hi[1], max(int((hi[1] - lo[1]) / 5.0), 1) + 1)
    builder.add_heightfield(xs, ys, np.zeros((len(ys), len(xs))), Material.GRASS)
    add_ribbon(builder, route, -WALK_HALF_WIDTH_M, WALK_HALF_WIDTH_M, 0.04, Material.SIDEWALK)
    add_ribbon(builder, route, *_ROAD, 0.02, Material.ASPHALT)
    add_ribbon(builder, route, *_FAR_WALK, 0.05, Material.SIDEWALK)
    s_band = np.arange(0.0, L, 0.5)
    for lat in np.arange(_ROAD[0] - 0.3, _FAR_WALK[1] - 0.5, -0.5):
        placer.occupancy.mark(route.offset_xy(s_band, np.full(len(s_band), lat)))

    lamps: list[np.ndarray] = []
    slots: list[DynamicSlot] = []

    # Street lamps on the verge between path and road, arms over the path.
    s = rng.uniform(0.0, 10.0)
    while s < L - 5.0:
        p = route.offset_xy([s], [-2.5])[0]
        if placer.claim(disc_samples(p, 0.2), 2.2):
            lamps.append(
                add_lamp(builder, [p[0], p[1], 0.0], route.left_xy([s])[0], rng.uniform(4.5, 6))
            )
        s += rng.uniform(16.0, 28.0)

    # Parked cars along the outer road edge.
    s = rng.uniform(0.0, 6.0)
    while s < L - 3.0:
        if rng.random() < 0.75:
            p = route.offset_xy([s], [_CAR_LATERAL_M])[0]
            slots.append(
                DynamicSlot(np.array([p[0], p[1], 0.0]), float(route.yaw_rad([s])[0]), "car")
            )
        s += rng.uniform(5.6, 7.5)

    # Buildings on both sides; heights drift along the loop so districts differ.
    k = style.building_height_scale
    n_bld = place_buildings_along(
        builder, rng, placer, (0.0, L), +1.0, (6.0, 20.0), (4.0, 16.0), flat, (1.0, 10.0), k
    )
    n_bld += place_buildings_along(
        builder, rng, placer, (0.0, L), -1.0, (13.5, 22.0), (5.0, 20.0), flat, (1.0, 8.0), k
    )
    n_bld += place_buildings_along(
        builder, rng, placer, (0.0, L), -1.0, (30.0, 40.0), (8.0, 30.0), flat, (2.0, 14.0), k
    )

    # Fences: wooden inside, metal along the far sidewalk.
    for lateral, mat in (((4.0, 6.0), Material.FENCE_WOOD), ((-12.6, -12.6), Material.FENCE_METAL)):
        s = rng.uniform(0.0, 30.0)
        while s < L - 10.0:
            run = rng.uniform(8.0, 30.0)
            lat = rng.uniform(*sorted(lateral))
            s_posts = np.arange(s, min(s + run, L - 1.0), 2.5)
            pts = route.offset_xy(s_posts, np.full(len(s_posts), lat))
            ok = [placer.claim(disc_samples(q, 0.2), abs(lat) - 0.5) for q in pts]
            first_bad = ok.index(False) if False in ok else len(ok)
            if first_bad >= 2:
                add_fence(
                    builder,
                    np.column_stack([pts[:first_bad], np.zeros(first_bad)]),
                    mat,
                    rng.uniform(1.0, 1.6),
                )
            s += run + rng.uniform(20.0, 70.0)

    # Benches and bins by the path (inside).
    s = rng.uniform(5.0, 20.0)
    while s < L - 3.0:
        p = route.offset_xy([s], [2.9])[0]
        yaw = float(route.yaw_rad([s])[0])
        if placer.claim(rect_samples(p, 2.0, 0.8, yaw), 2.4):
            add_bench(builder, [p[0], p[1], 0.0], yaw)
            q = route.offset_xy([s + 1.6], [2.7])[0]
            if placer.claim(disc_samples(q, 0.35), 2.3):
                add_bin(builder, [q[0], q[1], 0.0])
        s += rng.uniform(25.0, 55.0) / style.furniture_density

    # People standing by the path and on the far sidewalk.
    s = rng.uniform(0.0, 5.0)
    while s < L - 1.0:
        lat = rng.uniform(3.0, 4.5) if rng.random() < 0.5 else rng.uniform(-11.6, -10.4)
        p = route.offset_xy([s], [lat])[0]
        if placer.claim(disc_samples(p, 0.4), 2.9):
            slots.append(
                DynamicSlot(np.array([p[0], p[1], 0.0]), float(route.yaw_rad([s])[0]), "person")
            )
        s += rng.uniform(6.0, 14.0)

    # Street furniture with character: hedges, bus shelters, signs, low walls.
    s = rng.uniform(0.0, 20.0)
    while s < L - 8.0:
        kind = rng.choice(4)
        yaw = float(route.yaw_rad([s])[0])
        if kind == 0:  # hedge along the inner path edge
            run = rng.uniform(6.0, 24.0)
            lat = rng.uniform(3.0, 3.8)
            s_pts = np.arange(s, min(s + run, L - 2.0), 0.5)
            band = np.concatenate(
                [route.offset_xy(s_pts, np.full(len(s_pts), lat + d)) for d in (-0.5, 0, 0.5)]
            )
            if len(s_pts) > 4 and placer.claim(band, lat - 0.6):
                add_hedge(builder, route, (s, s_pts[-1]), lat, rng.uniform(0.8, 1.5))
            s += run
        elif kind == 1:  # bus shelter on the far sidewalk, facing the road
            p = route.offset_xy([s], [-11.3])[0]
            add_bus_shelter(builder, [p[0], p[1], 0.05], yaw + np.pi)
        elif kind == 2:
            lat = rng.choice([2.8, -12.5])
            p = route.offset_xy([s], [lat])[0]
            if placer.claim(disc_samples(p, 0.7), 2.3):
                add_sign(builder, [p[0], p[1], 0.0], yaw + rng.uniform(-0.3, 0.3), rng)
        else:  # low concrete wall / planter
            lat, run = rng.uniform(4.0, 7.0), rng.uniform(3.0, 8.0)
            s_c = s + run / 2
            p = route.offset_xy([s_c], [lat])[0]
            yaw_c = float(route.yaw_rad([s_c])[0])
            if placer.claim(rect_samples(p, run, 0.6, yaw_c), 3.0):
                builder.add_box(
                    [p[0], p[1], 0.3], [run, 0.4, rng.uniform(0.5, 1.0)], Material.CONCRETE, yaw_c
                )
        s += rng.uniform(8.0, 22.0) / style.furniture_density

    # Vegetation: an avenue outside, groves and lawns inside (density drifts along the loop).
    density = 0.5 + 0.5 * smooth_noise_1d(np.arange(0.0, L + 1.0, 1.0), rng, 40.0, 160.0)
    n_trees = 0
    s = rng.uniform(0.0, 5.0)
    while s < L - 2.0:
        p = route.offset_xy([s], [-13.6])[0]
        if density[int(s)] > 0.35 and placer.claim(disc_samples(p, 0.6), 12.8):
            add_tree(builder, rng, [p[0], p[1], 0.0], rng.uniform(7.0, 11.0), False)
            n_trees += 1
        s += rng.uniform(7.0, 10.0)
    for _ in range(int(L / 0.6 * style.vegetation_density)):
        s = rng.uniform(0.0, L)
        if rng.random() > 0.2 + 0.8 * density[int(s)]:
            continue
        height = rng.uniform(3.5, 12.0)
        clearance = WALK_HALF_WIDTH_M + 0.3 + 0.42 * height
        if rng.random() < 0.7:
            lat = clearance + rng.uniform(0.0, 14.0)
        else:
            lat = -max(clearance, 14.5) - rng.uniform(0.0, 10.0)
        p = route.offset_xy([s], [lat])[0]
        if placer.claim(disc_samples(p, 0.8), clearance):
            add_tree(builder, rng, [p[0], p[1], 0.0], height, rng.random() < 0.3)
            n_trees += 1
    for _ in range(int(L / 2.0 * style.vegetation_density)):
        s = rng.uniform(0.0, L)
        r = rng.uniform(0.5, 1.3)
        clearance = WALK_HALF_WIDTH_M + 0.3 + 1.2 * r
        p = route.offset_xy([s], [clearance + rng.uniform(0.0, 8.0)])[0]
        if placer.claim(disc_samples(p, r), clearance):
            add_bush(builder, rng, [p[0], p[1], 0.0], r)

    mesh = builder.build()
    log.debug(
        "campus: %d buildings, %d trees, %d lamps, %d slots, %d triangles",
        n_bld,
        n_trees,
        len(lamps),
        len(slots),
        mesh.n_triangles,
    )
    return World(
        name="campus",
        seed=seed,
        static_mesh=mesh,
        route_xyz=route.xyz,
        route_closed=True,
        walk_half_width_m=WALK_HALF_WIDTH_M,
        lamps_xyz=np.asarray(lamps, dtype=np.float64).reshape(-1, 3),
        dynamic_slots=slots,
    )
