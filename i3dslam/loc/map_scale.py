"""The monocular VO's metric scale from the map: its points against a map range image.

A confident retrieval names the map keyframe the camera stands near and, through the range
match, how the camera is turned from it. The VO's triangulated points seen by the keyframe
are rays (``bearings_cam``) with depths in VO units; the map keyframe's range image gives the
metric range along the same rays. Their ratio is the VO's metres per unit, from every point
the VO sees -- walls, trees, parked cars -- not only the ground below the horizon, which at
low resolution or on snow has too few corners to give the camera height early.

A camera a metre or two from the map keyframe sees near things nearer or farther; over rays
all around it those errors spread on both sides, so the median log ratio holds. VO points
are corners, mostly on depth edges, and a coarse range image's pixel holds one side of the
edge: each point takes the range of its pixel neighbourhood that fits the current scale
best (``window_px``), so a right place's ratios agree closely. A wrong place has no common
structure with the VO's points: its log ratios still spread widely, and the localizer takes
neither the scale nor the prior's yaw (a range match at the wrong place).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import pixel_index

MAD_TO_SIGMA = 1.4826  # median absolute deviation of a normal variable -> its sigma


@dataclass(frozen=True)
class MapScale:
    """``metres_per_unit`` of a VO segment, its ``sigma_log`` (log-scale sigma), from
    ``n_points`` VO points whose log ratios spread by ``spread_log`` (robust sigma)."""

    metres_per_unit: float
    sigma_log: float
    n_points: int
    spread_log: float


def scale_from_range_image(
    bearings_cam: np.ndarray,
    depths_vo: np.ndarray,
    range_key_m: np.ndarray,
    R_key_cam: np.ndarray,
    min_points: int = 20,
    sigma_min_log: float = 0.1,
    window_px: int = 1,
    rounds: int = 2,
) -> MapScale | None:
    """Metres per VO unit of points at unit ``bearings_cam`` ``[N, 3]`` (camera frame) and
    ``depths_vo`` ``[N]`` (VO units), against the equirect ``range_key_m`` ``[H, W]`` (metres,
    0 = no return) of a map keyframe turned ``R_key_cam`` ``[3, 3]`` from the camera (both
    centred nearly at the same place).

    The median of ``log(range / depth)`` over the points whose pixel has a return; then,
    ``rounds`` times, each point's range is the one of the ``(2 window_px + 1)^2`` pixels
    around its own closest to the current scale, and the median is taken again. The spread
    is the robust sigma (``MAD_TO_SIGMA`` x MAD) of the last round: a wide one says the
    points do not share the range image's structure (another place). None with fewer than
    ``min_points``. The sigma is the spread over ``sqrt(n)``, at least ``sigma_min_log``:
    the offset between the camera and the map keyframe biases all points alike.
    """
    bearings_cam = np.asarray(bearings_cam, dtype=np.float64).reshape(-1, 3)
    depths_vo = np.asarray(depths_vo, dtype=np.float64).reshape(-1)
    range_key_m = np.asarray(range_key_m, dtype=np.float64)
    height, width = range_key_m.shape
    row, col = pixel_index(bearings_cam @ np.asarray(R_key_cam, dtype=np.float64).T, width, height)
    has = (range_key_m[row, col] > 0) & (depths_vo > 0)
    n = int(has.sum())
    if n < min_points:
        return None
    row, col, log_depth = row[has], col[has], np.log(depths_vo[has])
    log_ratio = np.log(range_key_m[row, col]) - log_depth
    centre = float(np.median(log_ratio))
    offsets = np.arange(-window_px, window_px + 1)
    rows = np.clip(row[:, None, None] + offsets[None, :, None], 0, height - 1)
    cols = (col[:, None, None] + offsets[None, None, :]) % width  # the longitude wraps
    window_m = range_key_m[rows, cols].reshape(n, -1)  # [n, (2 window_px + 1)^2]
    with np.errstate(divide="ignore"):
        window_log_ratio = np.where(window_m > 0, np.log(window_m), np.inf) - log_depth[:, None]
    for _ in range(rounds):  # window_px 0: the own pixel again
        best = np.argmin(np.abs(window_log_ratio - centre), axis=1)
        log_ratio = window_log_ratio[np.arange(n), best]
        centre = float(np.median(log_ratio))
    spread = MAD_TO_SIGMA * float(np.median(np.abs(log_ratio - centre)))
    sigma_log = max(spread / np.sqrt(n), sigma_min_log)
    return MapScale(float(np.exp(centre)), float(sigma_log), n, spread)
