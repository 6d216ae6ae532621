"""Movable objects of one traversal: cars and people filling some of a world's slots.

Each traversal draws its own layout from its seed: which ``DynamicSlot``s are occupied
(each with probability ``occupancy``), plus small shifts along the slot's heading, so parked
cars and standing people differ between traversals while the static world stays the same.
"""

from __future__ import annotations

import numpy as np

from ..errors import SimulationError
from .materials import Material
from .mesh import MeshBuilder, TriangleMesh
from .world import DynamicSlot, World


def _add_wheel(
    builder: MeshBuilder, centre: np.ndarray, yaw_rad: float, radius: float, width: float, oid: int
) -> None:
    """A tyre: a cylinder whose axis is horizontal, across heading ``yaw_rad``."""
    seg = 8
    ang = np.linspace(0.0, 2.0 * np.pi, seg, endpoint=False)
    fwd = np.array([np.cos(yaw_rad), np.sin(yaw_rad), 0.0])
    axis = np.array([-fwd[1], fwd[0], 0.0])
    ring = radius * (np.cos(ang)[:, None] * fwd + np.sin(ang)[:, None] * [0.0, 0.0, 1.0])
    a, b = centre + ring - 0.5 * width * axis, centre + ring + 0.5 * width * axis
    verts = np.concatenate([a, b, [centre - 0.5 * width * axis, centre + 0.5 * width * axis]])
    i = np.arange(seg)
    j = (i + 1) % seg
    tris = np.concatenate(
        [
            np.stack([i, j, j + seg], 1),
            np.stack([i, j + seg, i + seg], 1),
            np.stack([np.full(seg, 2 * seg), j, i], 1),
            np.stack([np.full(seg, 2 * seg + 1), i + seg, j + seg], 1),
        ]
    )
    builder.add_triangles(verts, tris, Material.TYRE, oid)


def _add_car(builder: MeshBuilder, rng: np.random.Generator, slot: DynamicSlot) -> None:
    yaw = slot.yaw_rad + rng.uniform(-0.05, 0.05) + (np.pi if rng.random() < 0.1 else 0.0)
    fwd = np.array([np.cos(slot.yaw_rad), np.sin(slot.yaw_rad), 0.0])
    left = np.array([-fwd[1], fwd[0], 0.0])
    base = np.asarray(slot.position, dtype=np.float64) + rng.uniform(-0.6, 0.6) * fwd
    base = base + rng.uniform(-0.15, 0.15) * left
    length, width = rng.uniform(3.8, 4.9), rng.uniform(1.65, 1.9)
    body_h, cabin_h = rng.uniform(0.6, 0.8), rng.uniform(0.45, 0.65)
    oid = builder.new_object_id()
    ex = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    ey = np.array([-ex[1], ex[0], 0.0])
    builder.add_box(
        base + [0, 0, 0.3 + body_h / 2],
        [length, width, body_h],
        Material.CAR_PAINT,
        yaw,
        object_id=oid,
    )
    cabin_len = rng.uniform(0.45, 0.6) * length
    cabin_c = base - rng.uniform(0.0, 0.12) * length * ex + [0, 0, 0.3 + body_h + cabin_h / 2]
    builder.add_box(
        cabin_c, [cabin_len, 0.9 * width, cabin_h], Material.CAR_GLASS, yaw, object_id=oid
    )
    r = 0.32
    for u in (-1.0, 1.0):
        for v in (-1.0, 1.0):
            c = base + u * (length / 2 - 0.8) * ex + v * (width / 2 - 0.1) * ey + [0, 0, r]
            _add_wheel(builder, c, yaw, r, 0.22, oid)


def _add_person(builder: MeshBuilder, rng: np.random.Generator, slot: DynamicSlot) -> None:
    fwd = np.array([np.cos(slot.yaw_rad), np.sin(slot.yaw_rad), 0.0])
    base = np.asarray(slot.position, dtype=np.float64) + rng.uniform(-0.5, 0.5) * fwd
    height = rng.uniform(1.55, 1.9)
    oid = builder.new_object_id()
    legs_h = 0.47 * height
    builder.add_cylinder(
        base, 0.16, legs_h, Material.PERSON_CLOTH, 7, top_radius=0.18, object_id=oid
    )
    torso_h = height - 0.25 - legs_h
    builder.add_cylinder(
        base + [0, 0, legs_h],
        rng.uniform(0.18, 0.22),
        torso_h,
        Material.PERSON_CLOTH,
        7,
        top_radius=0.17,
        object_id=oid,
    )
    builder.add_ellipsoid(
        base + [0, 0, height - 0.12],
        [0.1, 0.1, 0.125],
        Material.PERSON_SKIN,
        rings=4,
        segments=6,
        object_id=oid,
    )


def dynamic_objects_mesh(
    world: World, seed: int, occupancy: float = 0.5, first_object_id: int = 1_000_000
) -> TriangleMesh:
    """Cars and people of one traversal as one mesh (object ids from ``first_object_id``).

    Each slot is filled with probability ``occupancy``; different seeds give different
    layouts, the same seed the same one. An empty layout is an empty mesh.
    """
    if not 0.0 <= occupancy <= 1.0:
        raise SimulationError(f"occupancy must be in [0, 1], got {occupancy}")
    rng = np.random.default_rng([seed, 13])
    builder = MeshBuilder(first_object_id)
    filled = rng.random(len(world.dynamic_slots)) < occupancy
    for slot, keep in zip(world.dynamic_slots, filled, strict=True):
        if not keep:
            continue
        if slot.kind == "car":
            _add_car(builder, rng, slot)
        elif slot.kind == "person":
            _add_person(builder, rng, slot)
        else:
            raise SimulationError(f"unknown dynamic slot kind '{slot.kind}' (car, person)")
    return builder.build()
