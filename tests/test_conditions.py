"""Conditions: registry, errors, and that each one changes appearance but never geometry."""

from __future__ import annotations

import numpy as np
import pytest

from i3dslam.errors import SimulationError
from i3dslam.geometry import R_world_cam_from_yaw_pitch_roll, make_pose
from i3dslam.sim.conditions import (
    CONDITIONS,
    Condition,
    get_condition,
    indoor_conditions,
    outdoor_conditions,
)
from i3dslam.sim.materials import Material
from i3dslam.sim.mesh import MeshBuilder, TriangleMesh
from i3dslam.sim.render import EquirectRenderer

W, H = 128, 64
REQUIRED_OUTDOOR = {
    "sunny_noon",
    "sunny_morning",
    "overcast",
    "dusk",
    "night",
    "fog",
    "rain",
    "snow",
    "autumn",
    "winter",
}


def tiny_town() -> tuple[TriangleMesh, np.ndarray]:
    """A street with two buildings, a tree, a lamp post: every kind of material behaviour."""
    b = MeshBuilder()
    xs = np.linspace(-40.0, 40.0, 9)
    mats = np.where(np.abs(np.linspace(-35, 35, 8))[:, None] < 10, Material.ASPHALT, Material.GRASS)
    b.add_heightfield(xs, xs, np.zeros((9, 9)), np.repeat(mats, 8, axis=1).astype(np.int16))
    b.add_box([8.0, 12.0, 5.0], [10.0, 6.0, 10.0], Material.FACADE_PLASTER)
    b.add_box([-6.0, -12.0, 6.0], [8.0, 6.0, 12.0], Material.FACADE_GLASS)
    b.add_cylinder([3.0, -6.0, 0.0], 0.2, 3.0, Material.BARK)
    b.add_ellipsoid([3.0, -6.0, 4.5], [2.0, 2.0, 2.0], Material.FOLIAGE)
    b.add_cylinder([-3.0, 5.0, 0.0], 0.1, 5.0, Material.METAL_POLE)
    b.add_box([-3.0, 5.0, 5.1], [0.6, 0.6, 0.2], Material.LAMP_HEAD)
    return b.build(), np.array([[-3.0, 5.0, 4.8], [15.0, -5.0, 4.8]])


POSE = make_pose(R_world_cam_from_yaw_pitch_roll(0.4, 0.0, 0.0), [0.0, 0.0, 1.6])


def test_registry_has_required_conditions():
    assert REQUIRED_OUTDOOR <= set(outdoor_conditions())
    assert set(indoor_conditions()) >= {"indoor_day", "indoor_night"}
    assert set(outdoor_conditions()).isdisjoint(indoor_conditions())
    assert set(outdoor_conditions()) | set(indoor_conditions()) == set(CONDITIONS)
    for name, cond in CONDITIONS.items():
        assert isinstance(cond, Condition) and cond.name == name
        assert cond.description and "\n" not in cond.description
        assert cond.indoor == (name in indoor_conditions())


def test_unknown_condition_names_valid_ones():
    with pytest.raises(SimulationError) as err:
        get_condition("sunny_midnight")
    assert "sunny_midnight" in str(err.value) and "overcast" in str(err.value)


def test_condition_is_frozen():
    with pytest.raises(AttributeError):
        get_condition("fog").exposure = 2.0  # type: ignore[misc]


@pytest.fixture(scope="module")
def town():
    return tiny_town()


@pytest.fixture(scope="module")
def reference(town):
    mesh, lamps = town
    renderer = EquirectRenderer(mesh, get_condition("sunny_noon"), W, H, 3, lamps)
    return renderer.render(POSE, 0), renderer.range_image(POSE)


@pytest.mark.parametrize("name", sorted(CONDITIONS))
def test_condition_changes_pixels_not_geometry(town, reference, name):
    mesh, lamps = town
    image_ref, range_ref = reference
    renderer = EquirectRenderer(mesh, get_condition(name), W, H, 3, lamps, floor_height_m=3.0)
    image = renderer.render(POSE, 0)
    assert image.shape == (H, W, 3) and image.dtype == np.uint8
    np.testing.assert_array_equal(renderer.range_image(POSE), range_ref)
    if name != "sunny_noon":
        diff = np.abs(image.astype(np.int16) - image_ref.astype(np.int16)).mean()
        assert diff > 3.0, f"{name} looks like sunny_noon (mean abs diff {diff:.2f})"
    assert 5.0 < image.mean() < 250.0


def test_night_is_darker_than_day(town):
    mesh, lamps = town
    day = EquirectRenderer(mesh, get_condition("sunny_noon"), W, H, 0, lamps).render(POSE, 0)
    night = EquirectRenderer(mesh, get_condition("night"), W, H, 0, lamps).render(POSE, 0)
    assert night.mean() < 0.5 * day.mean()


def test_snow_whitens_ground(town):
    mesh, lamps = town
    below = slice(H * 3 // 4, H)  # rows looking down at the ground
    summer = EquirectRenderer(mesh, get_condition("overcast"), W, H, 0, lamps).render(POSE, 0)
    snow = EquirectRenderer(mesh, get_condition("snow"), W, H, 0, lamps).render(POSE, 0)
    assert snow[below].mean() > summer[below].mean() + 40
