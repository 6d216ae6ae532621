"""Procedural worlds mirroring the i3dLoc paper's three datasets.

* ``campus`` ("Long-term"): a closed loop through a campus of buildings, roads and trees.
* ``largescale`` ("Large-scale"): an open route from a street into hilly, vegetated terrain.
* ``multistory``: indoors, corridors on four floors joined by stairwells.

``build_world(name, seed, route_length_m)`` is deterministic in ``seed``.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

from ...errors import SimulationError
from ..world import World
from .campus import build_campus
from .largescale import build_largescale
from .multistory import build_multistory

log = logging.getLogger(__name__)

_BUILDERS: dict[str, Callable[[int, float], World]] = {
    "campus": build_campus,
    "largescale": build_largescale,
    "multistory": build_multistory,
}
WORLD_NAMES: tuple[str, ...] = tuple(_BUILDERS)


def build_world(name: str, seed: int, route_length_m: float) -> World:
    """Build world ``name`` with a route of about ``route_length_m`` metres.

    Raises ``SimulationError`` for an unknown name or a non-positive length.
    """
    if name not in _BUILDERS:
        raise SimulationError(f"unknown world '{name}' (valid: {', '.join(WORLD_NAMES)})")
    if not route_length_m > 0:
        raise SimulationError(f"route_length_m must be positive, got {route_length_m}")
    t0 = time.perf_counter()
    world = _BUILDERS[name](int(seed), float(route_length_m))
    log.info(
        "built %s (seed %d): %d triangles, route %.1f m in %.2f s",
        name,
        seed,
        world.static_mesh.n_triangles,
        world.route_length_m(),
        time.perf_counter() - t0,
    )
    return world


__all__ = ["WORLD_NAMES", "build_world"]
