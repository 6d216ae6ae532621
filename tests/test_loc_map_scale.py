"""``scale_from_range_image``: the VO's metres per unit from its points against a map
keyframe's range image."""

from __future__ import annotations

import numpy as np
import pytest

from i3dslam.geometry import R_world_cam_from_yaw_pitch_roll, make_pose
from i3dslam.loc.map_scale import scale_from_range_image
from i3dslam.projection import range_projection


def _street(seed: int = 0) -> np.ndarray:
    """Points ``[N, 3]`` on the facades of a street 6 m wide (y = -2 and 4), its two
    ends 9 and 40 m away, and a few pillars: ranges depend much on direction."""
    rng = np.random.default_rng(seed)
    n = 60_000
    u, v = rng.uniform(size=(2, n))
    walls = [
        np.c_[-9 + 49 * u, np.full(n, -2.0), 6 * v],
        np.c_[-9 + 49 * u, np.full(n, 4.0), 6 * v],
        np.c_[np.full(n, -9.0), -2 + 6 * u, 6 * v],
        np.c_[np.full(n, 40.0), -2 + 6 * u, 6 * v],
    ]
    pillars = [
        np.c_[x + 0.3 * np.cos(6.28 * u), y + 0.3 * np.sin(6.28 * u), 4 * v]
        for x, y in [(4.0, 3.0), (-5.0, -1.0), (7.0, -1.5)]
    ]
    return np.concatenate(walls + pillars)


def _vo_points(points_world, T_world_cam, metres_per_unit, n=400, seed=1):
    """What the VO holds of the points a camera sees: unit bearings ``[n, 3]`` and depths
    ``[n]`` in VO units (nearest point per direction, as triangulated corners would be)."""
    rng = np.random.default_rng(seed)
    ranges = range_projection(points_world, T_world_cam, 30.0, 128, 256)
    rows, cols = np.nonzero(ranges > 0)
    pick = rng.choice(len(rows), n, replace=False)
    lon = ((cols[pick] + 0.5) / 256 - 0.5) * 2 * np.pi
    lat = (0.5 - (rows[pick] + 0.5) / 128) * np.pi
    bearings = np.c_[np.cos(lat) * np.sin(lon), -np.sin(lat), np.cos(lat) * np.cos(lon)]
    return bearings, ranges[rows[pick], cols[pick]].astype(np.float64) / metres_per_unit


@pytest.mark.parametrize("offset_m, yaw_deg", [((0.0, 0.0), 0.0), ((0.4, 0.3), 40.0)])
def test_the_map_range_image_gives_the_vo_scale(offset_m, yaw_deg):
    """A camera near a map keyframe, turned from it: the median ratio of the keyframe's
    ranges to the VO's depths along the same rays is the metres per VO unit."""
    points = _street()
    R_key = R_world_cam_from_yaw_pitch_roll(0.3, 0.0, 0.0)
    T_world_key = make_pose(R_key, [0.0, 0.0, 1.6])
    R_cam = R_world_cam_from_yaw_pitch_roll(0.3 + np.radians(yaw_deg), 0.0, 0.0)
    T_world_cam = make_pose(R_cam, [offset_m[0], offset_m[1], 1.6])
    bearings, depths_vo = _vo_points(points, T_world_cam, metres_per_unit=2.5)
    range_key_m = range_projection(points, T_world_key, 30.0, 64, 64)
    scale = scale_from_range_image(bearings, depths_vo, range_key_m, R_key.T @ R_cam)
    assert scale is not None and scale.n_points >= 300 and scale.spread_log < 0.1
    # each point's best-fitting range of its 3 x 3 pixels: the two sides of depth edges
    own_pixel = scale_from_range_image(
        bearings, depths_vo, range_key_m, R_key.T @ R_cam, window_px=0
    )
    assert own_pixel.spread_log > 2 * scale.spread_log
    # a 64 x 64 pixel keeps its nearest return: a few per cent short; off the keyframe
    # near facades look nearer or farther
    assert scale.metres_per_unit == pytest.approx(2.5, rel=0.05 if yaw_deg == 0 else 0.1)
    assert scale.sigma_log == 0.1  # the floor: n points do not average out an offset
    if yaw_deg:  # the keyframe's rays must be turned as the prior's yaw says
        unturned = scale_from_range_image(bearings, depths_vo, range_key_m, np.eye(3))
        assert unturned.spread_log > 2 * scale.spread_log


def test_points_that_do_not_fit_the_range_image_spread_widely():
    """Another place (the same street from 10 m along, off its middle, facing back): a wide
    spread; too few points or no returns: no scale at all."""
    points = _street()
    T_world_cam = make_pose(R_world_cam_from_yaw_pitch_roll(0.0, 0.0, 0.0), [0.0, 0.0, 1.6])
    bearings, depths_vo = _vo_points(points, T_world_cam, metres_per_unit=1.0)
    T_world_other = make_pose(R_world_cam_from_yaw_pitch_roll(np.pi, 0.0, 0.0), [10.0, -1.0, 1.6])
    other = range_projection(points, T_world_other, 30.0, 64, 64)
    range_key_m = range_projection(points, T_world_cam, 30.0, 64, 64)
    right = scale_from_range_image(bearings, depths_vo, range_key_m, np.eye(3))
    wrong = scale_from_range_image(bearings, depths_vo, other, np.eye(3))
    assert right.spread_log < 0.05 and wrong.spread_log > 0.4
    few = scale_from_range_image(bearings[:10], depths_vo[:10], range_key_m, np.eye(3))
    assert few is None  # below min_points
    assert scale_from_range_image(bearings, depths_vo, np.zeros((64, 64)), np.eye(3)) is None
