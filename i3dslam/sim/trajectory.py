"""Traversals of a world's route: a handheld 360-degree camera and the mapping LiDAR.

``camera_trajectory`` walks the route like a person holding the camera: the speed varies a
little, the walker drifts smoothly sideways (never beyond the world's walkable half width),
looks around (casual yaw), and the hand adds smooth roll/pitch jitter and a slight vertical
bob. ``mapping_trajectory`` places level LiDAR poses at fixed spacing along the route.

All random signals are smooth (sums of a few sinusoids), never white noise, and
deterministic in the seed.
"""

from __future__ import annotations

import logging

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import SimulationError
from ..geometry import Trajectory
from .world import World
from .worlds.routes import Route, smooth_noise_1d

log = logging.getLogger(__name__)

MAPPING_SPEED_MPS = 1.0  # mapping poses are time-stamped as if walked at this speed
_BOB_AMPLITUDE_M = 0.015
_STEP_LENGTH_M = 0.7

# Level camera looking along world +x (see geometry.R_world_cam_from_yaw_pitch_roll).
_R_LEVEL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def _R_world_cam(yaw_rad: np.ndarray, pitch_rad: np.ndarray, roll_rad: np.ndarray) -> np.ndarray:
    """Vectorized ``geometry.R_world_cam_from_yaw_pitch_roll``: angles ``[N]`` -> ``[N, 3, 3]``."""
    R_yaw = Rotation.from_euler("z", np.asarray(yaw_rad)[:, None]).as_matrix()
    R_pitch_roll = Rotation.from_euler("XZ", np.stack([pitch_rad, roll_rad], axis=1)).as_matrix()
    return R_yaw @ _R_LEVEL @ R_pitch_roll


def _unit_std_noise(
    x: np.ndarray, rng: np.random.Generator, period_min: float, period_max: float
) -> np.ndarray:
    """Smooth noise with unit standard deviation (its peaks stay below ~2.9)."""
    n = 4
    periods = np.exp(rng.uniform(np.log(period_min), np.log(period_max), n))
    amps = rng.uniform(0.7, 1.0, n)
    phases = rng.uniform(0.0, 2.0 * np.pi, n)
    out = (amps * np.sin(2.0 * np.pi * x[:, None] / periods + phases)).sum(1)
    return out / np.sqrt((amps**2).sum() / 2.0)


def _walking_route(world: World, reverse: bool) -> Route:
    xyz = world.route_xyz
    if reverse:
        # A reversed loop starts at the same point; a reversed open route at its far end.
        xyz = np.concatenate([xyz[:1], xyz[:0:-1]]) if world.route_closed else xyz[::-1]
    return Route(xyz, world.route_closed)


def camera_trajectory(
    world: World,
    rate_hz: float,
    speed_mps: float,
    eye_height_m: float,
    roll_pitch_jitter_deg: float,
    casual_yaw_deg: float,
    lateral_offset_m: float,
    reverse: bool,
    seed: int,
    max_frames: int | None = None,
) -> Trajectory:
    """Handheld walk along the route -> ``Trajectory`` of ``T_world_cam`` at ``rate_hz``.

    * ``t_sec`` = ``0, 1/rate_hz, ...``; one traversal of the route (one full loop for closed
      routes), cut to ``max_frames`` if given.
    * Speed: ``speed_mps`` +-8%, varying smoothly.
    * Position: route centre + smooth lateral offset with ``|offset| <= min(lateral_offset_m,
      world.walk_half_width_m)``; height = route z + ``eye_height_m`` +- 1.5 cm bob.
    * Orientation: heading = smoothed route tangent + casual yaw (``|.| <= casual_yaw_deg``);
      roll and pitch are smooth with standard deviation ``roll_pitch_jitter_deg`` each.
    * ``reverse`` walks the route the other way.
    """
    if rate_hz <= 0 or speed_mps <= 0:
        raise SimulationError(f"rate_hz and speed_mps must be positive, got {rate_hz}, {speed_mps}")
    rng = np.random.default_rng([seed, 7])
    route = _walking_route(world, reverse)
    length = route.length_m
    dt = 1.0 / rate_hz
    n_max = int(np.ceil(length / (0.9 * speed_mps) * rate_hz)) + 2
    t = np.arange(n_max) * dt
    speed = speed_mps * (1.0 + 0.08 * smooth_noise_1d(t, rng, 5.0, 30.0))
    s = np.concatenate([[0.0], np.cumsum(speed[:-1] * dt)])
    n = int(np.searchsorted(s, length, side="left" if world.route_closed else "right"))
    if max_frames is not None:
        n = min(n, max_frames)
    t, s = t[:n], s[:n]

    max_lateral = min(lateral_offset_m, world.walk_half_width_m)
    lateral = max_lateral * smooth_noise_1d(s, rng, 8.0, 40.0)
    pos = route.point(s)
    pos[:, :2] += lateral[:, None] * route.left_xy(s)
    bob = _BOB_AMPLITUDE_M * np.sin(2.0 * np.pi * s / _STEP_LENGTH_M + rng.uniform(0, 2 * np.pi))
    pos[:, 2] += eye_height_m + bob

    yaw = route.yaw_rad(s) + np.radians(casual_yaw_deg) * smooth_noise_1d(t, rng, 6.0, 25.0)
    jitter = np.radians(roll_pitch_jitter_deg)
    pitch = jitter * _unit_std_noise(t, rng, 0.8, 5.0)
    roll = jitter * _unit_std_noise(t, rng, 0.8, 5.0)

    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = _R_world_cam(yaw, pitch, roll)
    T[:, :3, 3] = pos
    log.debug(
        "camera trajectory: %d frames over %.1f m (reverse=%s)", n, s[-1] if n else 0.0, reverse
    )
    return Trajectory(t, T)


def mapping_trajectory(
    world: World, mount_height_m: float, spacing_m: float, seed: int
) -> Trajectory:
    """LiDAR poses every ``spacing_m`` along the route -> ``Trajectory`` of ``T_world_lidar``.

    The poses are stored in the ``T_world_cam`` field but are LiDAR poses: lidar frame
    ``x`` forward (along the route), ``y`` left, ``z`` up, kept level. Positions are the
    route centre (+ a smooth lateral offset of at most 0.2 m) at ``mount_height_m`` above
    the route; ``t_sec`` = distance / ``MAPPING_SPEED_MPS``. A loop is covered once.
    """
    if spacing_m <= 0:
        raise SimulationError(f"spacing_m must be positive, got {spacing_m}")
    rng = np.random.default_rng([seed, 11])
    route = Route(world.route_xyz, world.route_closed)
    s = np.arange(0.0, route.length_m - (1e-6 if world.route_closed else -1e-6), spacing_m)
    pos = route.point(s)
    lateral = min(0.2, world.walk_half_width_m) * smooth_noise_1d(s, rng, 10.0, 50.0)
    pos[:, :2] += lateral[:, None] * route.left_xy(s)
    pos[:, 2] += mount_height_m
    T = np.tile(np.eye(4), (len(s), 1, 1))
    T[:, :3, :3] = Rotation.from_euler("z", route.yaw_rad(s)[:, None]).as_matrix()
    T[:, :3, 3] = pos
    return Trajectory(s / MAPPING_SPEED_MPS, T)
