"""Surface materials of simulated worlds: every triangle carries one ``Material`` id.

A material fixes what a surface looks like under each condition (base albedo per season,
which procedural texture modulates it, how big one texture tile is in metres) and how it
behaves (vegetation changes colour with the season, horizontal surfaces take snow, some
surfaces glow at night). Geometry never depends on the material, so every condition sees
exactly the same world.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum


class Material(IntEnum):
    ASPHALT = 0
    SIDEWALK = 1
    GRASS = 2
    DIRT = 3
    ROCK = 4
    FACADE_BRICK = 5
    FACADE_PLASTER = 6
    FACADE_GLASS = 7
    ROOF = 8
    CONCRETE = 9
    BARK = 10
    FOLIAGE = 11
    BUSH = 12
    METAL_POLE = 13
    LAMP_HEAD = 14
    CAR_PAINT = 15
    CAR_GLASS = 16
    TYRE = 17
    FENCE_WOOD = 18
    FENCE_METAL = 19
    PERSON_CLOTH = 20
    PERSON_SKIN = 21
    WALL_PAINT = 22
    FLOOR_TILE = 23
    CEILING = 24
    DOOR_WOOD = 25
    STAIR = 26
    WINDOW_INDOOR = 27
    CEILING_LAMP = 28
    POSTER = 29


@dataclass(frozen=True)
class MaterialSpec:
    """Appearance of one material.

    ``albedo_*`` are linear RGB in [0, 1]; ``texture`` names a pattern of
    ``i3dslam.sim.textures``; ``tile_m`` is the edge length of one texture tile in metres.
    """

    albedo_summer: tuple[float, float, float]
    texture: str
    tile_m: float
    albedo_autumn: tuple[float, float, float] | None = None  # None: same as summer
    albedo_winter: tuple[float, float, float] | None = None
    vegetation: bool = False  # colour follows the season
    takes_snow: bool = True  # upward-facing parts turn white under snow
    emissive_night: float = 0.0  # radiance added when lights are on (lamps, lit windows)
    emissive_day: float = 0.0  # radiance added by day (indoor windows)
    specular: float = 0.0  # glossiness used for wet / glass highlights


MATERIALS: dict[Material, MaterialSpec] = {
    Material.ASPHALT: MaterialSpec((0.16, 0.16, 0.17), "asphalt", 4.0, specular=0.2),
    Material.SIDEWALK: MaterialSpec((0.45, 0.43, 0.40), "paving", 2.0),
    Material.GRASS: MaterialSpec(
        (0.16, 0.36, 0.10), "grass", 3.0, (0.42, 0.36, 0.14), (0.38, 0.34, 0.26), vegetation=True
    ),
    Material.DIRT: MaterialSpec((0.36, 0.27, 0.18), "dirt", 3.0),
    Material.ROCK: MaterialSpec((0.40, 0.38, 0.35), "rock", 2.0),
    Material.FACADE_BRICK: MaterialSpec((0.50, 0.24, 0.16), "brick", 2.0, takes_snow=False),
    Material.FACADE_PLASTER: MaterialSpec(
        (0.70, 0.66, 0.56), "facade", 6.0, takes_snow=False, emissive_night=0.6
    ),
    Material.FACADE_GLASS: MaterialSpec(
        (0.20, 0.28, 0.34), "glass", 6.0, takes_snow=False, emissive_night=0.8, specular=0.8
    ),
    Material.ROOF: MaterialSpec((0.30, 0.22, 0.20), "tiles", 2.0),
    Material.CONCRETE: MaterialSpec((0.55, 0.55, 0.53), "concrete", 3.0),
    Material.BARK: MaterialSpec((0.25, 0.18, 0.12), "bark", 1.0, takes_snow=False),
    Material.FOLIAGE: MaterialSpec(
        (0.12, 0.32, 0.08), "foliage", 1.5, (0.62, 0.30, 0.06), (0.30, 0.25, 0.20), vegetation=True
    ),
    Material.BUSH: MaterialSpec(
        (0.10, 0.26, 0.07), "foliage", 1.0, (0.48, 0.30, 0.08), (0.28, 0.24, 0.18), vegetation=True
    ),
    Material.METAL_POLE: MaterialSpec((0.35, 0.36, 0.38), "metal", 1.0, takes_snow=False),
    Material.LAMP_HEAD: MaterialSpec(
        (0.80, 0.80, 0.75), "plain", 1.0, takes_snow=False, emissive_night=4.0
    ),
    Material.CAR_PAINT: MaterialSpec((0.55, 0.08, 0.08), "plain", 2.0, specular=0.6),
    Material.CAR_GLASS: MaterialSpec((0.08, 0.10, 0.12), "glass", 2.0, specular=0.9),
    Material.TYRE: MaterialSpec((0.05, 0.05, 0.05), "plain", 1.0, takes_snow=False),
    Material.FENCE_WOOD: MaterialSpec((0.42, 0.30, 0.18), "planks", 2.0),
    Material.FENCE_METAL: MaterialSpec((0.30, 0.32, 0.30), "grid", 1.0),
    Material.PERSON_CLOTH: MaterialSpec((0.15, 0.20, 0.40), "cloth", 0.5, takes_snow=False),
    Material.PERSON_SKIN: MaterialSpec((0.65, 0.48, 0.38), "plain", 0.5, takes_snow=False),
    Material.WALL_PAINT: MaterialSpec((0.72, 0.70, 0.64), "wallpaper", 2.0, takes_snow=False),
    Material.FLOOR_TILE: MaterialSpec((0.50, 0.46, 0.40), "floor_tiles", 2.0, takes_snow=False),
    Material.CEILING: MaterialSpec((0.82, 0.82, 0.80), "ceiling_panels", 2.4, takes_snow=False),
    Material.DOOR_WOOD: MaterialSpec((0.45, 0.30, 0.18), "planks", 2.0, takes_snow=False),
    Material.STAIR: MaterialSpec((0.48, 0.48, 0.46), "concrete", 1.0, takes_snow=False),
    Material.WINDOW_INDOOR: MaterialSpec(
        (0.60, 0.66, 0.72), "window_panes", 2.0, takes_snow=False, emissive_day=2.5
    ),
    Material.CEILING_LAMP: MaterialSpec(
        (0.90, 0.90, 0.86), "plain", 1.0, takes_snow=False, emissive_night=5.0
    ),
    Material.POSTER: MaterialSpec((0.60, 0.55, 0.50), "poster", 1.0, takes_snow=False),
}
