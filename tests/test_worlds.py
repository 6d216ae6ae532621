"""Procedural worlds: determinism, route length, walkable clearance, materials, floors."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest

from i3dslam.config import WORLD_NAMES as CONFIG_WORLD_NAMES
from i3dslam.errors import SimulationError
from i3dslam.sim.materials import Material
from i3dslam.sim.world import World
from i3dslam.sim.worlds import WORLD_NAMES, build_world
from i3dslam.sim.worlds.multistory import N_FLOORS

# Small sizes; multistory needs ~60 m to climb three storeys.
LENGTHS_M = {"campus": 40.0, "largescale": 40.0, "multistory": 70.0}


@pytest.fixture(scope="module")
def worlds() -> dict[str, World]:
    return {name: build_world(name, 3, LENGTHS_M[name]) for name in WORLD_NAMES}


def _scene(world: World) -> o3d.t.geometry.RaycastingScene:
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(world.static_mesh.to_open3d())
    return scene


def _cast(scene, origins: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    rays = np.concatenate([origins, dirs], axis=1).astype(np.float32)
    return scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()


def test_names_match_config():
    assert set(WORLD_NAMES) == set(CONFIG_WORLD_NAMES)


def test_unknown_world_lists_valid_names():
    with pytest.raises(SimulationError, match="campus, largescale, multistory"):
        build_world("moon", 0, 10.0)


@pytest.mark.parametrize("name", WORLD_NAMES)
def test_deterministic_in_seed(name, worlds):
    a, b = worlds[name], build_world(name, 3, LENGTHS_M[name])
    for key in ("vertices", "triangles", "material_ids", "object_ids"):
        assert np.array_equal(getattr(a.static_mesh, key), getattr(b.static_mesh, key))
    assert np.array_equal(a.route_xyz, b.route_xyz)
    assert np.array_equal(a.lamps_xyz, b.lamps_xyz)
    assert [s.kind for s in a.dynamic_slots] == [s.kind for s in b.dynamic_slots]
    c = build_world(name, 4, LENGTHS_M[name])
    same = c.static_mesh.vertices.shape == a.static_mesh.vertices.shape and np.array_equal(
        c.static_mesh.vertices, a.static_mesh.vertices
    )
    assert not same


@pytest.mark.parametrize("name", WORLD_NAMES)
def test_route_and_contents(name, worlds):
    w = worlds[name]
    assert abs(w.route_length_m() - LENGTHS_M[name]) <= 0.1 * LENGTHS_M[name]
    assert np.linalg.norm(np.diff(w.route_xyz, axis=0), axis=1).max() <= 0.51
    assert w.route_closed == (name == "campus")
    assert w.indoor == (name == "multistory")
    valid = {int(m) for m in Material}
    assert set(np.unique(w.static_mesh.material_ids).tolist()) <= valid
    assert w.static_mesh.triangles.max() < len(w.static_mesh.vertices)
    assert len(w.lamps_xyz) > 0 and w.lamps_xyz.shape[1] == 3
    assert {s.kind for s in w.dynamic_slots} <= {"car", "person"}
    assert any(s.kind == "person" for s in w.dynamic_slots)


@pytest.mark.parametrize("name", WORLD_NAMES)
def test_route_is_walkable(name, worlds):
    """Horizontal rays at knee and eye height travel at least the walkable half width, the
    ground is right under the route and there is head room above it."""
    w = worlds[name]
    scene = _scene(w)
    pts = w.route_xyz[::4]
    ang = np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False)
    dirs = np.stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)], axis=1)
    for height in (1.0, 1.6):
        origins = np.repeat(pts + [0.0, 0.0, height], len(dirs), axis=0)
        t = _cast(scene, origins, np.tile(dirs, (len(pts), 1)))
        assert t.min() >= w.walk_half_width_m
    down = _cast(scene, pts + [0.0, 0.0, 1.0], np.tile([0.0, 0.0, -1.0], (len(pts), 1)))
    assert np.all(np.abs(down - 1.0) < 0.2)  # the route z is the walked surface
    up = _cast(scene, pts + [0.0, 0.0, 1.6], np.tile([0.0, 0.0, 1.0], (len(pts), 1)))
    assert up.min() > 0.4


def test_campus_has_street_furniture(worlds):
    w = worlds["campus"]
    mats = set(np.unique(w.static_mesh.material_ids).tolist())
    assert {Material.SIDEWALK, Material.ASPHALT, Material.GRASS, Material.METAL_POLE} <= mats
    assert any(s.kind == "car" for s in w.dynamic_slots)


def test_largescale_has_street_and_wild_parts(worlds):
    w = worlds["largescale"]
    mats = set(np.unique(w.static_mesh.material_ids).tolist())
    assert {Material.ASPHALT, Material.DIRT, Material.FOLIAGE} <= mats
    assert np.ptp(w.route_xyz[:, 2]) > 0.05  # the trail follows the hills


def test_multistory_route_visits_all_floors(worlds):
    w = worlds["multistory"]
    assert w.floor_height_m == pytest.approx(3.5)
    level = w.route_xyz[:, 2] / w.floor_height_m
    on_floor = np.abs(level - np.round(level)) < 1e-6
    floors, counts = np.unique(np.round(level[on_floor]).astype(int), return_counts=True)
    assert floors.tolist() == list(range(N_FLOORS))
    assert counts.min() * 0.5 > 3.0  # more than 3 m walked on every floor
    assert Material.STAIR in set(np.unique(w.static_mesh.material_ids).tolist())


def test_multistory_short_request_builds_minimum():
    w = build_world("multistory", 0, 20.0)
    assert w.route_xyz[:, 2].max() == pytest.approx((N_FLOORS - 1) * w.floor_height_m)
