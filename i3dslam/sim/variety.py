"""What differs between real places, drawn per world and per traversal for training samples.

The presets never use this: ``i3dslam sim`` builds every world with the default
``WorldStyle`` and the fixed camera of its preset, so seeds keep giving the same worlds.
Only the samples generator (``sim/samples.py``) turns it on, to train a model that has seen
many kinds of places:

* per world (``draw_style``): building heights, vegetation density, street furniture
  spacing (outdoor builders), a colour tint per material (facades, roofs, ground, paths,
  foliage, walls, floors ...), and sometimes other ground materials (grass -> dirt, paving
  -> concrete);
* per traversal (``draw_look``): camera height, a fixed camera tilt (roll and pitch, as
  the camera sits on a helmet or a pole) and an exposure offset.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydantic import Field

from ..config import StrictModel
from .materials import Material
from .world import WorldStyle

_STREAM_STYLE, _STREAM_LOOK = 0x57, 0x10


class VarietyConfig(StrictModel):
    """Ranges of the world and traversal randomization (``enabled: false``: presets' worlds)."""

    enabled: bool = Field(False, description="off: default style, preset camera")
    building_height_scale: tuple[float, float] = Field((0.6, 1.6), description="uniform range")
    vegetation_density: tuple[float, float] = Field((0.3, 1.6), description="uniform range")
    furniture_density: tuple[float, float] = Field((0.5, 2.0), description="uniform range")
    tint_hue_log_std: float = Field(0.12, ge=0, description="per material and channel")
    tint_brightness_log_std: float = Field(0.25, ge=0, description="per material")
    ground_swap_probability: float = Field(0.3, ge=0, le=1, description="grass -> dirt etc.")
    camera_height_m: tuple[float, float] = Field((1.2, 2.0), description="uniform range")
    camera_tilt_deg: float = Field(4.0, ge=0, description="roll and pitch uniform in +- this")
    exposure_log_std: float = Field(0.25, ge=0, description="exposure factor, log-normal")


_GROUND_SWAPS = (
    (Material.GRASS, Material.DIRT),
    (Material.SIDEWALK, Material.CONCRETE),
    (Material.FLOOR_TILE, Material.CONCRETE),
)


def _uniform(rng: np.random.Generator, low_high: tuple[float, float]) -> float:
    return float(rng.uniform(*low_high))


def draw_style(config: VarietyConfig, seed: int) -> WorldStyle | None:
    """The style of the world of ``seed`` (None when disabled: the presets' worlds)."""
    if not config.enabled:
        return None
    rng = np.random.default_rng([seed, _STREAM_STYLE])
    n_mat = max(int(m) for m in Material) + 1
    tint = np.exp(config.tint_hue_log_std * rng.standard_normal((n_mat, 3)))
    tint *= np.exp(config.tint_brightness_log_std * rng.standard_normal((n_mat, 1)))
    swaps = tuple(
        (int(a), int(b)) for a, b in _GROUND_SWAPS if rng.random() < config.ground_swap_probability
    )
    return WorldStyle(
        building_height_scale=_uniform(rng, config.building_height_scale),
        vegetation_density=_uniform(rng, config.vegetation_density),
        furniture_density=_uniform(rng, config.furniture_density),
        material_tint=tint.astype(np.float32),
        material_swap=swaps,
    )


@dataclass(frozen=True)
class TraversalLook:
    """How one traversal's camera differs: height above the path, a fixed tilt (camera
    frame: pitch about ``x``, roll about ``z``) and an exposure factor."""

    eye_height_m: float
    pitch_deg: float
    roll_deg: float
    exposure_factor: float


def draw_look(
    config: VarietyConfig, seed: int, traversal_index: int, default_eye_height_m: float
) -> TraversalLook:
    """The look of traversal ``traversal_index`` of the world of ``seed`` (disabled: the
    default height, level, unchanged exposure)."""
    if not config.enabled:
        return TraversalLook(default_eye_height_m, 0.0, 0.0, 1.0)
    rng = np.random.default_rng([seed, _STREAM_LOOK, traversal_index])
    tilt = config.camera_tilt_deg
    return TraversalLook(
        eye_height_m=_uniform(rng, config.camera_height_m),
        pitch_deg=float(rng.uniform(-tilt, tilt)),
        roll_deg=float(rng.uniform(-tilt, tilt)),
        exposure_factor=float(np.exp(config.exposure_log_std * rng.standard_normal())),
    )
