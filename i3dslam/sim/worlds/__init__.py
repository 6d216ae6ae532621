"""Procedural worlds mirroring the i3dLoc paper's three datasets.

* ``campus`` ("Long-term"): a closed loop through a campus of buildings, roads and trees.
* ``largescale`` ("Large-scale"): an open route from a street into hilly, vegetated terrain.
* ``multistory``: indoors, corridors on four floors joined by stairwells.

``build_world(name, seed, route_length_m, style)`` is deterministic in ``seed`` and
``style``; without a style (the presets) it gives the same worlds as it always has.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable

import numpy as np

from ...errors import SimulationError
from ..materials import Material
from ..world import World, WorldStyle
from .campus import build_campus
from .largescale import build_largescale
from .multistory import build_multistory

log = logging.getLogger(__name__)

_BUILDERS: dict[str, Callable[..., World]] = {
    "campus": build_campus,
    "largescale": build_largescale,
    "multistory": build_multistory,
}
WORLD_NAMES: tuple[str, ...] = tuple(_BUILDERS)
_STYLED_LAYOUT = ("campus", "largescale")  # builders that take building/vegetation factors


def _restyle(world: World, style: WorldStyle) -> World:
    """Apply the style's material swaps and tint to a built world."""
    mesh = world.static_mesh
    if style.material_swap:
        lookup = np.arange(max(int(m) for m in Material) + 1)
        for src, dst in style.material_swap:
            lookup[src] = dst
        mesh = dataclasses.replace(mesh, material_ids=lookup[mesh.material_ids].astype(np.int16))
    return dataclasses.replace(world, static_mesh=mesh, material_tint=style.material_tint)


def build_world(
    name: str, seed: int, route_length_m: float, style: WorldStyle | None = None
) -> World:
    """Build world ``name`` with a route of about ``route_length_m`` metres, varied by
    ``style`` if given (``sim/variety.py``; indoors only its materials apply).

    Raises ``SimulationError`` for an unknown name or a non-positive length.
    """
    if name not in _BUILDERS:
        raise SimulationError(f"unknown world '{name}' (valid: {', '.join(WORLD_NAMES)})")
    if not route_length_m > 0:
        raise SimulationError(f"route_length_m must be positive, got {route_length_m}")
    t0 = time.perf_counter()
    if style is None:
        world = _BUILDERS[name](int(seed), float(route_length_m))
    else:
        layout = (style,) if name in _STYLED_LAYOUT else ()
        world = _restyle(_BUILDERS[name](int(seed), float(route_length_m), *layout), style)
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
