"""Is the gravity assumption of the back end met? The map frame z-up, the body's up axis known.

With ``up_axis_cam`` set, the back end assumes that the odometry body's up axis (camera
``-y``) points along map ``+z``: it aligns VO to the map by yaw, translation and scale only
and keeps a weak tilt prior. Fed a map frame that is not z-up (KITTI's camera world is
y-down) it fits the wrong rotation and returns a trajectory far off, with no error. Two
checks, each on a path that spans a plane (a walker or a car moves mostly horizontally):

* the priors' plane: the normal of the plane their positions spread in should be map ``z``;
* the odometry's plane: its normal should be the body's mean up axis in the odometry frame.

A check on a path that spans no clear plane (a straight line, a multi-floor climb) says
nothing; ``check_gravity`` then reports None for it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..geometry import Trajectory
from .priors import PriorSet

MAX_TILT_DEG = 30.0  # a plane normal further than this from the expected up axis fails
MIN_SPREAD_M = 2.0  # in odometry units for the odometry path (scale-free shape test)


@dataclass(frozen=True)
class GravityCheck:
    """``map_tilt_deg``: angle of the priors' plane normal from map ``z``; ``body_tilt_deg``:
    angle of the odometry path's plane normal from the body's mean up axis (odometry frame);
    each None when its path spans no clear plane. ``problems``: one sentence per failure."""

    map_tilt_deg: float | None
    body_tilt_deg: float | None
    problems: list[str] = field(default_factory=list)


def plane_normal(points_xyz: np.ndarray, min_spread: float = 0.0) -> np.ndarray | None:
    """Unit normal ``[3]`` of the plane points ``[N, 3]`` spread in, or None unless they
    span one: second principal spread above ``min_spread`` and a tenth of the first, third
    below a third of the second."""
    if len(points_xyz) < 3:
        return None
    centred = points_xyz - points_xyz.mean(axis=0)
    _, s, vt = np.linalg.svd(centred / np.sqrt(len(points_xyz)), full_matrices=False)
    if s[1] < max(min_spread, 0.1 * s[0]) or s[2] > s[1] / 3.0:
        return None
    return vt[2]


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two axes (sign ignored: a plane normal has no direction)."""
    cos = abs(float(a @ b)) / max(np.linalg.norm(a) * np.linalg.norm(b), 1e-12)
    return float(np.degrees(np.arccos(np.clip(cos, 0.0, 1.0))))


def check_gravity(
    odometry: Trajectory, priors: PriorSet, up_axis_cam: tuple[float, float, float]
) -> GravityCheck:
    """Both checks of the module docstring on odometry ``T_odom_cam`` and map-frame priors."""
    problems = []
    map_tilt = None
    normal = plane_normal(priors.position_world_m, MIN_SPREAD_M)
    if normal is not None:
        map_tilt = _angle_deg(normal, np.array([0.0, 0.0, 1.0]))
        if map_tilt > MAX_TILT_DEG:
            axis = "xyz"[int(np.argmax(np.abs(normal)))]
            problems.append(
                f"the priors spread in a plane whose normal is {map_tilt:.0f} deg from map z "
                f"(nearest axis: {axis}): the map frame is not z-up"
            )
    body_tilt = None
    positions = odometry.positions_xyz
    extent = float(np.linalg.norm(np.ptp(positions, axis=0))) if len(positions) else 0.0
    normal = plane_normal(positions, 0.05 * extent)
    if normal is not None:
        up_odom = (odometry.T_world_cam[:, :3, :3] @ np.asarray(up_axis_cam, float)).mean(axis=0)
        body_tilt = _angle_deg(normal, up_odom)
        if body_tilt > MAX_TILT_DEG:
            problems.append(
                f"the odometry moves in a plane whose normal is {body_tilt:.0f} deg from the "
                f"body's up axis {tuple(up_axis_cam)}"
            )
    return GravityCheck(map_tilt, body_tilt, problems)


def require_gravity(
    odometry: Trajectory,
    priors: PriorSet,
    up_axis_cam: tuple[float, float, float] | None,
    priors_path: str | Path,
) -> GravityCheck | None:
    """``check_gravity`` as a precondition: a ``ConfigError`` naming the option when it
    fails; nothing to check without a gravity assumption (``up_axis_cam`` None)."""
    if up_axis_cam is None:
        return None
    result = check_gravity(odometry, priors, up_axis_cam)
    if result.problems:
        raise ConfigError(
            f"{priors_path}: {'; '.join(result.problems)}; the back end assumes "
            "a z-up map while up_axis_cam is set: rotate the data to z-up, set "
            "up_axis_cam to the body's up axis, or up_axis_cam: null in the "
            "back-end config (no gravity assumption)"
        )
    return result
