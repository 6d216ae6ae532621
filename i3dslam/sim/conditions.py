"""Appearance conditions (time of day, weather, season) under which a world is rendered.

A ``Condition`` changes only how the world looks (light, sky, fog, particles, sensor),
never its geometry. Colours are linear RGB; ``sun_rgb`` and ``ambient_rgb`` are
irradiances (a white surface facing the sun / the open sky reflects that much), sky colours
are radiances. Sun azimuth is counter-clockwise from world ``+x``, elevation above the
horizon.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import SimulationError

RGB = tuple[float, float, float]


@dataclass(frozen=True)
class Condition:
    name: str
    description: str
    indoor: bool
    season: str = "summer"  # "summer" | "autumn" | "winter": which albedo vegetation uses
    sun_elevation_deg: float = 60.0
    sun_azimuth_deg: float = 150.0
    sun_rgb: RGB = (2.4, 2.3, 2.1)
    ambient_rgb: RGB = (0.55, 0.62, 0.75)  # sky light on an upward-facing surface
    ground_bounce_rgb: RGB = (0.12, 0.11, 0.10)  # light on a downward-facing surface
    sky_zenith_rgb: RGB = (0.25, 0.45, 0.95)
    sky_horizon_rgb: RGB = (0.75, 0.85, 1.0)
    cloud_cover: float = 0.25  # 0 clear .. 1 overcast
    cloud_rgb: RGB = (1.1, 1.1, 1.1)
    shadows: bool = True
    fog_visibility_m: float = 3000.0  # contrast falls to 5 % at this distance (inf: none)
    fog_rgb: RGB = (0.7, 0.78, 0.9)
    lamps_on: bool = False  # point lamps at the world's lamp positions
    lamp_rgb: RGB = (1.0, 0.78, 0.5)
    lamp_intensity: float = 0.0  # irradiance at 1 m
    emissive_night: bool = False  # lit windows, lamp heads glow
    emissive_day: bool = False  # indoor windows glow with daylight
    particles: str = "none"  # "none" | "rain" | "snow"
    snow_cover: bool = False
    wetness: float = 0.0  # 0..1: darker, glossier upward-facing surfaces
    noise_sigma: float = 0.8  # sensor noise std in 8-bit levels
    exposure: float = 0.55  # linear radiance -> sensor value multiplier


_OUTDOOR = [
    Condition("sunny_noon", "clear summer day, high sun, hard shadows", False),
    Condition(
        "sunny_morning",
        "clear summer morning, low warm sun from the east, long shadows",
        False,
        sun_elevation_deg=18.0,
        sun_azimuth_deg=80.0,
        sun_rgb=(2.2, 1.7, 1.1),
        ambient_rgb=(0.40, 0.45, 0.60),
        sky_zenith_rgb=(0.22, 0.38, 0.80),
        sky_horizon_rgb=(0.95, 0.80, 0.65),
        cloud_cover=0.15,
        cloud_rgb=(1.2, 1.0, 0.85),
        fog_visibility_m=1500.0,
        fog_rgb=(0.85, 0.78, 0.70),
        exposure=0.7,
    ),
    Condition(
        "overcast",
        "grey overcast sky, soft light, no shadows",
        False,
        sun_rgb=(0.0, 0.0, 0.0),
        ambient_rgb=(1.05, 1.05, 1.08),
        shadows=False,
        ground_bounce_rgb=(0.2, 0.2, 0.2),
        sky_zenith_rgb=(0.75, 0.76, 0.8),
        sky_horizon_rgb=(0.9, 0.9, 0.92),
        cloud_cover=1.0,
        cloud_rgb=(0.6, 0.6, 0.64),
        fog_visibility_m=800.0,
        fog_rgb=(0.8, 0.8, 0.82),
        exposure=0.8,
    ),
    Condition(
        "dusk",
        "sunset, orange sun grazing the horizon, purple sky, a few lights on",
        False,
        sun_elevation_deg=4.0,
        sun_azimuth_deg=260.0,
        sun_rgb=(1.6, 0.7, 0.25),
        ambient_rgb=(0.22, 0.18, 0.30),
        ground_bounce_rgb=(0.05, 0.04, 0.04),
        sky_zenith_rgb=(0.12, 0.10, 0.30),
        sky_horizon_rgb=(1.0, 0.45, 0.2),
        cloud_cover=0.35,
        cloud_rgb=(0.9, 0.45, 0.35),
        fog_visibility_m=1200.0,
        fog_rgb=(0.5, 0.3, 0.3),
        lamps_on=True,
        lamp_intensity=5.0,
        emissive_night=True,
        noise_sigma=1.5,
        exposure=1.0,
    ),
    Condition(
        "night",
        "night: street lamps and lit windows, dark sky, noisy sensor",
        False,
        sun_rgb=(0.0, 0.0, 0.0),
        ambient_rgb=(0.012, 0.014, 0.022),
        shadows=False,
        ground_bounce_rgb=(0.004, 0.004, 0.004),
        sky_zenith_rgb=(0.004, 0.005, 0.012),
        sky_horizon_rgb=(0.03, 0.025, 0.03),
        cloud_cover=0.3,
        cloud_rgb=(0.035, 0.03, 0.03),
        fog_visibility_m=1500.0,
        fog_rgb=(0.02, 0.02, 0.025),
        lamps_on=True,
        lamp_intensity=10.0,
        emissive_night=True,
        noise_sigma=4.0,
        exposure=1.3,
    ),
    Condition(
        "fog",
        "dense fog, 60 m visibility, flat grey light",
        False,
        sun_rgb=(0.0, 0.0, 0.0),
        ambient_rgb=(0.9, 0.9, 0.92),
        shadows=False,
        ground_bounce_rgb=(0.3, 0.3, 0.3),
        sky_zenith_rgb=(0.8, 0.8, 0.82),
        sky_horizon_rgb=(0.8, 0.8, 0.82),
        cloud_cover=0.0,
        fog_visibility_m=60.0,
        fog_rgb=(0.78, 0.79, 0.8),
        exposure=0.75,
        noise_sigma=1.0,
    ),
    Condition(
        "rain",
        "heavy rain: dark sky, wet dark glossy ground, rain streaks, haze",
        False,
        sun_rgb=(0.0, 0.0, 0.0),
        ambient_rgb=(0.45, 0.47, 0.52),
        shadows=False,
        ground_bounce_rgb=(0.08, 0.08, 0.09),
        sky_zenith_rgb=(0.30, 0.31, 0.34),
        sky_horizon_rgb=(0.42, 0.43, 0.46),
        cloud_cover=1.0,
        cloud_rgb=(0.25, 0.25, 0.27),
        fog_visibility_m=180.0,
        fog_rgb=(0.40, 0.41, 0.44),
        particles="rain",
        wetness=1.0,
        noise_sigma=1.5,
        exposure=1.3,
    ),
    Condition(
        "snow",
        "snowfall: white ground and roofs, falling flakes, low contrast",
        False,
        season="winter",
        sun_rgb=(0.0, 0.0, 0.0),
        ambient_rgb=(0.85, 0.88, 0.95),
        shadows=False,
        ground_bounce_rgb=(0.45, 0.46, 0.5),
        sky_zenith_rgb=(0.70, 0.72, 0.78),
        sky_horizon_rgb=(0.82, 0.84, 0.88),
        cloud_cover=1.0,
        cloud_rgb=(0.7, 0.72, 0.76),
        fog_visibility_m=250.0,
        fog_rgb=(0.80, 0.82, 0.87),
        particles="snow",
        snow_cover=True,
        noise_sigma=1.2,
        exposure=0.75,
    ),
    Condition(
        "autumn",
        "autumn afternoon: orange-brown foliage and grass, mild sun",
        False,
        season="autumn",
        sun_elevation_deg=32.0,
        sun_azimuth_deg=210.0,
        sun_rgb=(2.0, 1.75, 1.35),
        ambient_rgb=(0.45, 0.48, 0.58),
        sky_zenith_rgb=(0.30, 0.45, 0.80),
        sky_horizon_rgb=(0.85, 0.82, 0.78),
        cloud_cover=0.5,
        fog_visibility_m=1500.0,
        fog_rgb=(0.75, 0.72, 0.68),
        exposure=0.65,
    ),
    Condition(
        "winter",
        "clear winter day without snow: bare grey-brown vegetation, low cold sun",
        False,
        season="winter",
        sun_elevation_deg=12.0,
        sun_azimuth_deg=180.0,
        sun_rgb=(1.9, 1.85, 1.9),
        ambient_rgb=(0.45, 0.52, 0.70),
        sky_zenith_rgb=(0.30, 0.50, 0.90),
        sky_horizon_rgb=(0.80, 0.86, 0.95),
        cloud_cover=0.1,
        fog_visibility_m=2500.0,
        fog_rgb=(0.8, 0.85, 0.95),
        exposure=0.7,
    ),
]

_INDOOR = [
    Condition(
        "indoor_day",
        "indoors by day: glowing windows, soft diffuse daylight",
        True,
        sun_rgb=(0.0, 0.0, 0.0),
        ambient_rgb=(0.75, 0.75, 0.78),
        shadows=False,
        ground_bounce_rgb=(0.35, 0.34, 0.32),
        fog_visibility_m=float("inf"),
        emissive_day=True,
        noise_sigma=1.0,
        exposure=0.8,
    ),
    Condition(
        "indoor_night",
        "indoors at night: warm ceiling lamps per storey, black windows",
        True,
        sun_rgb=(0.0, 0.0, 0.0),
        ambient_rgb=(0.02, 0.02, 0.02),
        shadows=False,
        ground_bounce_rgb=(0.01, 0.01, 0.01),
        fog_visibility_m=float("inf"),
        lamps_on=True,
        lamp_rgb=(1.0, 0.85, 0.65),
        lamp_intensity=6.0,
        emissive_night=True,
        noise_sigma=3.0,
        exposure=1.2,
    ),
    Condition(
        "indoor_evening",
        "indoors in the evening: cool fluorescent ceiling lamps, dim dusk at the windows",
        True,
        sun_rgb=(0.0, 0.0, 0.0),
        ambient_rgb=(0.12, 0.12, 0.15),
        shadows=False,
        ground_bounce_rgb=(0.05, 0.05, 0.06),
        fog_visibility_m=float("inf"),
        lamps_on=True,
        lamp_rgb=(0.85, 0.92, 1.0),
        lamp_intensity=4.0,
        emissive_night=True,
        noise_sigma=2.0,
        exposure=1.0,
    ),
]

CONDITIONS: dict[str, Condition] = {c.name: c for c in _OUTDOOR + _INDOOR}


def get_condition(name: str) -> Condition:
    """The registered condition called ``name``; ``SimulationError`` lists valid names."""
    try:
        return CONDITIONS[name]
    except KeyError:
        valid = ", ".join(CONDITIONS)
        raise SimulationError(f"unknown condition '{name}' (valid: {valid})") from None


def outdoor_conditions() -> list[str]:
    """Names of the outdoor conditions, in registry order."""
    return [n for n, c in CONDITIONS.items() if not c.indoor]


def indoor_conditions() -> list[str]:
    """Names of the indoor conditions, in registry order."""
    return [n for n, c in CONDITIONS.items() if c.indoor]
