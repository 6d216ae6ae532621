"""The indoor "Multi-story" world: four floors of an office building joined by stairwells.

Layout (x along the corridor, which runs from x = 0 to x = ``Lc``, y across it)::

    +------+-----------------------------------+------+   y = +6.05  exterior wall, windows
    |  W   |  rooms (doors, some open)         |  E   |
    | stair|===================================| stair|   y = +-1.4  corridor walls
    | well |  corridor: posters, ceiling lamps | well |
    |      |===================================|      |
    |      |  rooms                            |      |
    +------+-----------------------------------+------+   y = -6.05

Each stairwell holds switch-back stairs (two half flights of 10 steps, 0.175 m rise and
0.28 m tread, with a landing between them). The east well climbs from floors 0 and 2, the
west well from floor 1, so the route is: floor 0 west -> east, up, floor 1 east -> west,
up, floor 2 west -> east, up, floor 3 east -> west. Route z is the walked surface height.
Four floors need three climbs (~14 m each), so routes shorter than ``MIN_ROUTE_LENGTH_M``
are built at that minimum length.
"""

from __future__ import annotations

import logging

import numpy as np

from ..materials import Material
from ..mesh import MeshBuilder
from ..world import DynamicSlot, World
from .objects import add_quads
from .routes import ROUTE_SPACING_M, polyline_arclength, resample_polyline

log = logging.getLogger(__name__)

N_FLOORS = 4
FLOOR_HEIGHT_M = 3.5
WALK_HALF_WIDTH_M = 0.55
_CEIL_M = 3.2  # ceiling height above the floor (slabs are 0.3 m thick)
_WALL_T = 0.15
_CORR_HALF_M = 1.4  # corridor inner half width
_ROOM_DEPTH_M = 4.5
_EXT_Y_M = _CORR_HALF_M + _WALL_T + _ROOM_DEPTH_M  # inner face of the exterior walls
_SHAFT_HALF_M = 1.7  # stairwell inner half width
_LANE_Y_M = 0.9  # centre of each stair lane
_LANDING_M, _RUN_M, _MID_M = 1.6, 2.8, 2.0  # floor landing, half-flight run, mid landing
_SHAFT_LEN_M = _LANDING_M + _RUN_M + _MID_M
_N_STEPS, _RISE_M, _TREAD_M = 10, 0.175, 0.28
_MIN_CORRIDOR_M = 5.0


def _climb_local(z0: float) -> np.ndarray:
    """Route vertices ``[K, 3]`` of one climb in shaft-local (a along the shaft, b lateral)."""
    half = FLOOR_HEIGHT_M / 2.0
    theta = np.linspace(0.0, np.pi, 9)[1:-1]
    arc = np.stack(
        [
            4.6 + _LANE_Y_M * np.sin(theta),
            _LANE_Y_M * np.cos(theta),
            np.full(len(theta), z0 + half),
        ],
        axis=1,
    )
    before = [
        [-0.8, 0, z0],
        [0.6, _LANE_Y_M, z0],
        [_LANDING_M, _LANE_Y_M, z0],
        [_LANDING_M + _RUN_M, _LANE_Y_M, z0 + half],
        [4.6, _LANE_Y_M, z0 + half],
    ]
    z1 = z0 + FLOOR_HEIGHT_M
    after = [
        [4.6, -_LANE_Y_M, z0 + half],
        [_LANDING_M + _RUN_M, -_LANE_Y_M, z0 + half],
        [_LANDING_M, -_LANE_Y_M, z1],
        [0.6, -_LANE_Y_M, z1],
        [-0.8, 0, z1],
    ]
    return np.concatenate([before, arc, after])


def _shaft(k: int, corridor_m: float) -> tuple[float, float]:
    """Entry x and direction (+1 east, -1 west) of the stairwell climbing from floor ``k``."""
    return (corridor_m, 1.0) if k % 2 == 0 else (0.0, -1.0)


def _route_xyz(corridor_m: float) -> np.ndarray:
    pts = [np.array([[0.3, 0.0, 0.0]])]
    for k in range(N_FLOORS - 1):
        x_e, d = _shaft(k, corridor_m)
        local = _climb_local(k * FLOOR_HEIGHT_M)
        pts.append(np.column_stack([x_e + d * local[:, 0], local[:, 1], local[:, 2]]))
    x_end = corridor_m - 0.3 if (N_FLOORS - 1) % 2 == 0 else 0.3
    pts.append(np.array([[x_end, 0.0, (N_FLOORS - 1) * FLOOR_HEIGHT_M]]))
    return np.concatenate(pts)


def _rect_minus_holes(rect: tuple, holes: list[tuple]) -> list[tuple]:
    """Axis-aligned ``(x0, x1, y0, y1)`` minus holes, as a list of rectangles."""
    xs = sorted({rect[0], rect[1], *[h[i] for h in holes for i in (0, 1)]})
    ys = sorted({rect[2], rect[3], *[h[i] for h in holes for i in (2, 3)]})
    out = []
    for x0, x1 in zip(xs[:-1], xs[1:], strict=True):
        for y0, y1 in zip(ys[:-1], ys[1:], strict=True):
            cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
            inside = rect[0] <= cx <= rect[1] and rect[2] <= cy <= rect[3]
            if inside and not any(h[0] < cx < h[1] and h[2] < cy < h[3] for h in holes):
                out.append((x0, x1, y0, y1))
    return out


def _hquads(rects: list[tuple], z: float) -> np.ndarray:
    return np.array(
        [[[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]] for x0, x1, y0, y1 in rects]
    )


def _box(builder: MeshBuilder, x0, x1, y0, y1, z0, z1, material, object_id=None) -> None:
    """Axis-aligned box from its extents."""
    builder.add_box(
        [(x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2],
        [abs(x1 - x0), abs(y1 - y0), abs(z1 - z0)],
        material,
        object_id=object_id,
    )


class _Storey:
    """Rooms, corridor walls, doors, posters, furniture and lamps of one floor."""

    def __init__(self, builder: MeshBuilder, rng: np.random.Generator, corridor_m: float, k: int):
        self.b, self.rng, self.L, self.z = builder, rng, corridor_m, k * FLOOR_HEIGHT_M
        self.lamps: list[np.ndarray] = []
        self.pilasters_x: list[float] = []

    def build(self) -> None:
        for side in (+1.0, -1.0):
            self._side(side)
        z_l = self.z + _CEIL_M - 0.02
        for x in np.arange(1.5, self.L - 1.0, 3.0):
            self._lamp(x, 0.0, z_l, 1.2, 0.3)

    def _lamp(self, x, y, z, lx, ly) -> None:
        add_quads(
            self.b,
            _hquads([(x - lx / 2, x + lx / 2, y - ly / 2, y + ly / 2)], z),
            Material.CEILING_LAMP,
            self.b.new_object_id(),
        )
        self.lamps.append(np.array([x, y, z]))

    def _side(self, side: float) -> None:
        rng, b, z0, z1 = self.rng, self.b, self.z, self.z + _CEIL_M
        bounds = [0.0]
        while bounds[-1] < self.L - 1e-6:
            w = rng.uniform(3.0, 5.5)
            if self.L - (bounds[-1] + w) < 2.5:
                w = self.L - bounds[-1]
            bounds.append(bounds[-1] + w)
        y_wall = side * (_CORR_HALF_M + _WALL_T / 2)
        y_face = side * (_CORR_HALF_M - 0.01)
        y_in = side * (_CORR_HALF_M + _WALL_T + 0.01)
        y_ext = side * (_EXT_Y_M - 0.01)
        wall_oid = b.new_object_id()
        gaps, posters = [], []
        for x in bounds:  # partitions (the outer ones close the rooms beside the stairwells)
            _box(
                b,
                x - _WALL_T / 2,
                x + _WALL_T / 2,
                side * _CORR_HALF_M,
                side * _EXT_Y_M,
                z0,
                z1,
                Material.WALL_PAINT,
                wall_oid,
            )
            if 0.0 < x < self.L:
                _box(
                    b,
                    x - 0.15,
                    x + 0.15,
                    side * (_CORR_HALF_M - 0.2),
                    side * _CORR_HALF_M,
                    z0,
                    z1,
                    Material.WALL_PAINT,
                    wall_oid,
                )  # pilaster
                self.pilasters_x.append(x)
        for x0, x1 in zip(bounds[:-1], bounds[1:], strict=True):
            door = rng.uniform(x0 + 0.9, x1 - 0.9)
            if rng.random() < 0.35:  # open doorway: a gap with a lintel
                gaps.append((door - 0.45, door + 0.45))
                self._furnish(x0, x1, side)
            else:
                for y in (y_face, y_in):
                    quad = [
                        [door - 0.45, y, z0],
                        [door + 0.45, y, z0],
                        [door + 0.45, y, z0 + 2.1],
                        [door - 0.45, y, z0 + 2.1],
                    ]
                    add_quads(b, np.array([quad]), Material.DOOR_WOOD, b.new_object_id())
            for _ in range(int(rng.integers(0, 3))):  # posters beside the door
                u = rng.uniform(x0 + 0.6, x1 - 0.6)
                if abs(u - door) > 1.0:
                    hw, hh = rng.uniform(0.25, 0.5), rng.uniform(0.35, 0.55)
                    zc = z0 + rng.uniform(1.3, 1.7)
                    posters.append(
                        [
                            [u - hw, y_face, zc - hh],
                            [u + hw, y_face, zc - hh],
                            [u + hw, y_face, zc + hh],
                            [u - hw, y_face, zc + hh],
                        ]
                    )
            for _ in range(int(rng.integers(1, 3))):  # windows in the exterior wall
                u, hw = rng.uniform(x0 + 1.0, x1 - 1.0), rng.uniform(0.4, 0.9)
                quad = [
                    [u - hw, y_ext, z0 + 0.9],
                    [u + hw, y_ext, z0 + 0.9],
                    [u + hw, y_ext, z0 + 2.4],
                    [u - hw, y_ext, z0 + 2.4],
                ]
                add_quads(b, np.array([quad]), Material.WINDOW_INDOOR, b.new_object_id())
            self._lamp(
                (x0 + x1) / 2,
                side * (_CORR_HALF_M + _WALL_T + _ROOM_DEPTH_M / 2),
                z1 - 0.02,
                1.2,
                0.6,
            )
        add_quads(b, np.array(posters).reshape(-1, 4, 3), Material.POSTER, b.new_object_id())
        # Corridor wall: solid between open doorways, lintels above them.
        edges = [0.0] + [e for g in sorted(gaps) for e in g] + [self.L]
        for xa, xb in zip(edges[0::2], edges[1::2], strict=True):
            _box(
                b,
                xa,
                xb,
                y_wall - _WALL_T / 2,
                y_wall + _WALL_T / 2,
                z0,
                z1,
                Material.WALL_PAINT,
                wall_oid,
            )
        for xa, xb in gaps:
            _box(
                b,
                xa,
                xb,
                y_wall - _WALL_T / 2,
                y_wall + _WALL_T / 2,
                z0 + 2.1,
                z1,
                Material.WALL_PAINT,
                wall_oid,
            )

    def _furnish(self, x0: float, x1: float, side: float) -> None:
        """Tables and cabinets in a room seen through an open door."""
        rng = self.rng
        for _ in range(int(rng.integers(1, 4))):
            lx, ly = rng.uniform(0.5, 1.6), rng.uniform(0.5, 1.0)
            h = rng.choice([0.75, 1.1, 1.9])
            cx = rng.uniform(x0 + 0.3 + lx / 2, max(x1 - 0.3 - lx / 2, x0 + 0.3 + lx / 2))
            cy = side * rng.uniform(_CORR_HALF_M + 1.2, _EXT_Y_M - 0.2 - ly / 2)
            mat = Material.DOOR_WOOD if rng.random() < 0.6 else Material.CONCRETE
            _box(
                self.b, cx - lx / 2, cx + lx / 2, cy - ly / 2, cy + ly / 2, self.z, self.z + h, mat
            )


def _stairwell(builder: MeshBuilder, k: int, corridor_m: float) -> list[np.ndarray]:
    """Switch-back stairs climbing from floor ``k``; returns its lamp positions."""
    x_e, d = _shaft(k, corridor_m)
    z0 = k * FLOOR_HEIGHT_M
    oid = builder.new_object_id()
    X = lambda a: x_e + d * a  # noqa: E731  shaft-local -> world x
    for i in range(_N_STEPS):  # first half flight, lane +y
        a0 = _LANDING_M + i * _TREAD_M
        _box(
            builder,
            X(a0),
            X(a0 + _TREAD_M),
            0.1,
            _SHAFT_HALF_M,
            z0,
            z0 + (i + 1) * _RISE_M,
            Material.STAIR,
            oid,
        )
    a_mid = _LANDING_M + _RUN_M
    _box(
        builder,
        X(a_mid),
        X(_SHAFT_LEN_M),
        -_SHAFT_HALF_M,
        _SHAFT_HALF_M,
        z0,
        z0 + _N_STEPS * _RISE_M,
        Material.STAIR,
        oid,
    )
    for j in range(_N_STEPS):  # second half flight, lane -y, back towards the corridor
        a1 = a_mid - j * _TREAD_M
        _box(
            builder,
            X(a1 - _TREAD_M),
            X(a1),
            -_SHAFT_HALF_M,
            -0.1,
            z0,
            z0 + (_N_STEPS + j + 1) * _RISE_M,
            Material.STAIR,
            oid,
        )
    z1 = z0 + FLOOR_HEIGHT_M  # railing where the upper floor's opening meets its landing
    rail = [
        [X(_LANDING_M), 0.1, z1],
        [X(_LANDING_M), _SHAFT_HALF_M, z1],
        [X(_LANDING_M), _SHAFT_HALF_M, z1 + 1.0],
        [X(_LANDING_M), 0.1, z1 + 1.0],
    ]
    add_quads(builder, np.array([rail]), Material.FENCE_METAL, oid)
    _box(
        builder,
        X(_LANDING_M - 0.03),
        X(_LANDING_M + 0.03),
        0.1,
        _SHAFT_HALF_M,
        z1 + 1.0,
        z1 + 1.06,
        Material.METAL_POLE,
        oid,
    )
    x_end = X(_SHAFT_LEN_M - 0.01)
    window = [
        [x_end, -0.8, z0 + 2.6],
        [x_end, 0.8, z0 + 2.6],
        [x_end, 0.8, z0 + 3.9],
        [x_end, -0.8, z0 + 3.9],
    ]
    add_quads(builder, np.array([window]), Material.WINDOW_INDOOR, builder.new_object_id())
    z_lamp = z0 + 2 * FLOOR_HEIGHT_M - 0.32  # above the mid landing: the next-but-one ceiling
    x_l = X(a_mid + _MID_M / 2)
    add_quads(
        builder, _hquads([(x_l - 0.3, x_l + 0.3, -0.6, 0.6)], z_lamp), Material.CEILING_LAMP, oid
    )
    return [np.array([x_l, 0.0, z_lamp])]


def build_multistory(seed: int, route_length_m: float) -> World:
    """Four-storey indoor world with a route of ``route_length_m`` (at least the minimum)."""
    rng = np.random.default_rng([seed, 303])
    # The route length grows by N_FLOORS metres per metre of corridor.
    base = polyline_arclength(_route_xyz(10.0), closed=False)[-1] - N_FLOORS * 10.0
    corridor_m = (route_length_m - base) / N_FLOORS
    if corridor_m < _MIN_CORRIDOR_M:
        log.warning(
            "multistory: a %.0f m route cannot reach 4 floors; building %.0f m",
            route_length_m,
            base + N_FLOORS * _MIN_CORRIDOR_M,
        )
        corridor_m = _MIN_CORRIDOR_M
    H, L = FLOOR_HEIGHT_M, corridor_m
    builder = MeshBuilder()
    x_lo, x_hi = -_SHAFT_LEN_M, L + _SHAFT_LEN_M
    footprint = (x_lo, x_hi, -_EXT_Y_M, _EXT_Y_M)
    top = N_FLOORS * H

    # Shell: exterior walls, stairwell side walls and centre walls, slabs with stair openings.
    shell = builder.new_object_id()
    t = _WALL_T
    for sgn in (-1.0, 1.0):
        _box(
            builder,
            x_lo - t,
            x_hi + t,
            sgn * _EXT_Y_M,
            sgn * (_EXT_Y_M + t),
            0.0,
            top,
            Material.WALL_PAINT,
            shell,
        )
    for x in (x_lo - t / 2, x_hi + t / 2):
        _box(
            builder, x - t / 2, x + t / 2, -_EXT_Y_M, _EXT_Y_M, 0.0, top, Material.WALL_PAINT, shell
        )
    for xa, xb in ((x_lo, 0.0), (L, x_hi)):
        for sgn in (-1.0, 1.0):
            _box(
                builder,
                xa,
                xb,
                sgn * _SHAFT_HALF_M,
                sgn * (_SHAFT_HALF_M + t),
                0.0,
                top - 0.3,
                Material.WALL_PAINT,
                shell,
            )
        a0, a1 = (
            (L + _LANDING_M, L + _LANDING_M + _RUN_M)
            if xa == L
            else (-_LANDING_M - _RUN_M, -_LANDING_M)
        )
        _box(builder, a0, a1, -0.1, 0.1, 0.0, top - 0.3, Material.WALL_PAINT, shell)
    holes_by_level: dict[int, list[tuple]] = {j: [] for j in range(1, N_FLOORS)}
    for k in range(N_FLOORS - 1):
        x_e, d = _shaft(k, L)
        xa, xb = sorted((x_e + d * _LANDING_M, x_e + d * _SHAFT_LEN_M))
        holes_by_level[k + 1].append((xa, xb, -_SHAFT_HALF_M, _SHAFT_HALF_M))
    slab = builder.new_object_id()
    add_quads(builder, _hquads([footprint], 0.0), Material.FLOOR_TILE, slab)
    add_quads(builder, _hquads([footprint], top - 0.3), Material.CEILING, slab)
    for j, holes in holes_by_level.items():
        rects = _rect_minus_holes(footprint, holes)
        add_quads(builder, _hquads(rects, j * H), Material.FLOOR_TILE, slab)
        add_quads(builder, _hquads(rects, j * H - 0.3), Material.CEILING, slab)
        for xa, xb, ya, yb in holes:  # slab edge facing the stairs
            x_edge = xa if xa > 0 else xb
            edge = [
                [x_edge, ya, j * H - 0.3],
                [x_edge, yb, j * H - 0.3],
                [x_edge, yb, j * H],
                [x_edge, ya, j * H],
            ]
            add_quads(builder, np.array([edge]), Material.CONCRETE, slab)

    lamps: list[np.ndarray] = []
    slots: list[DynamicSlot] = []
    for k in range(N_FLOORS):
        storey = _Storey(builder, rng, L, k)
        storey.build()
        lamps += storey.lamps
        for x_e, d in ((0.0, -1.0), (L, 1.0)):  # lamps over the stairwell landings
            x_l = x_e + d * _LANDING_M / 2
            z_l = k * H + _CEIL_M - 0.02
            add_quads(
                builder,
                _hquads([(x_l - 0.3, x_l + 0.3, -0.6, 0.6)], z_l),
                Material.CEILING_LAMP,
                builder.new_object_id(),
            )
            lamps.append(np.array([x_l, 0.0, z_l]))
        for x in np.arange(rng.uniform(1.0, 3.0), L - 1.0, rng.uniform(3.0, 5.0)):
            if (
                min((abs(x - p) for p in storey.pilasters_x), default=9.0) > 0.6
                and rng.random() < 0.7
            ):
                y = rng.choice([-1.0, 1.0]) * 0.95
                slots.append(DynamicSlot(np.array([x, y, k * H]), 0.0, "person"))
    for k in range(N_FLOORS - 1):
        lamps += _stairwell(builder, k, L)

    route = resample_polyline(_route_xyz(L), ROUTE_SPACING_M, closed=False)
    return World(
        name="multistory",
        seed=seed,
        static_mesh=builder.build(),
        route_xyz=route,
        route_closed=False,
        walk_half_width_m=WALK_HALF_WIDTH_M,
        lamps_xyz=np.asarray(lamps, dtype=np.float64).reshape(-1, 3),
        dynamic_slots=slots,
        indoor=True,
        floor_height_m=H,
    )
