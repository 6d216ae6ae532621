"""The description of one procedural world that the renderer and the LiDAR simulator share."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .mesh import TriangleMesh


@dataclass(frozen=True)
class DynamicSlot:
    """A place where a movable object (car, person) may stand in some traversals.

    ``position`` ``[3]`` is the footprint centre on the ground (world, m); ``yaw_rad`` its
    heading; ``kind`` is ``"car"`` or ``"person"``.
    """

    position: np.ndarray
    yaw_rad: float
    kind: str


@dataclass(frozen=True)
class WorldStyle:
    """What a world builder varies beyond its seed's layout (``sim/variety.py`` draws it).

    The defaults reproduce the worlds of the presets exactly (every factor is 1, nothing is
    re-tinted or swapped). ``material_tint`` ``[n_materials, 3]`` multiplies each material's
    albedo in the renderer; ``material_swap`` maps material ids to others (e.g. grass ground
    to dirt) after the world is built.
    """

    building_height_scale: float = 1.0
    vegetation_density: float = 1.0
    furniture_density: float = 1.0
    material_tint: np.ndarray | None = None
    material_swap: tuple[tuple[int, int], ...] = ()


@dataclass(frozen=True)
class World:
    """A static world plus what traversals need to move through it.

    * ``static_mesh``: all static geometry (identical under every condition).
    * ``route_xyz`` ``[N, 3]``: the walking path's centre line at ground/floor level (m),
      densely sampled (<= 1 m spacing); ``route_closed`` when it is a loop.
    * ``walk_half_width_m``: how far a traversal may deviate sideways from the centre line
      without hitting anything.
    * ``lamps_xyz`` ``[L, 3]``: point lights switched on at night (street or ceiling lamps).
    * ``dynamic_slots``: candidate places of movable objects; each traversal fills a random
      subset of them (cars, people), so they differ between traversals.
    * ``indoor``: indoor worlds use the indoor conditions (window light, ceiling lamps).
    * ``floor_height_m``: storey height for indoor worlds (lamps light only their storey).
    * ``material_tint``: per-material albedo factors ``[n_materials, 3]`` (None: as defined).
    """

    name: str
    seed: int
    static_mesh: TriangleMesh
    route_xyz: np.ndarray
    route_closed: bool
    walk_half_width_m: float
    lamps_xyz: np.ndarray
    dynamic_slots: list[DynamicSlot] = field(default_factory=list)
    indoor: bool = False
    floor_height_m: float = 0.0
    material_tint: np.ndarray | None = None

    def route_length_m(self) -> float:
        seg = np.linalg.norm(np.diff(self.route_xyz, axis=0), axis=1).sum()
        if self.route_closed:
            seg += np.linalg.norm(self.route_xyz[0] - self.route_xyz[-1])
        return float(seg)
