"""The gravity check on a synthetic walk, in a z-up map and in KITTI's y-down camera world."""

import numpy as np
import pytest
from helpers import R_YDOWN_ZUP, ape_rmse_m, drifting_vo, noisy_priors, route

from i3dslam.backend import BackendConfig, fuse
from i3dslam.backend.gravity import check_gravity, plane_normal, require_gravity
from i3dslam.errors import ConfigError
from i3dslam.geometry import Trajectory, make_pose

CAMERA_UP = (0.0, -1.0, 0.0)


@pytest.fixture(scope="module")
def walk():
    gt = route(150)
    gt_ydown = Trajectory(gt.t_sec, make_pose(R_YDOWN_ZUP, np.zeros(3)) @ gt.T_world_cam)
    return gt, gt_ydown, drifting_vo(gt)


def test_z_up_map_passes_and_y_down_map_is_named(walk, tmp_path):
    gt, gt_ydown, vo = walk
    ok = check_gravity(vo, noisy_priors(gt), CAMERA_UP)
    assert ok.problems == [] and ok.map_tilt_deg < 10 and ok.body_tilt_deg < 10
    bad = check_gravity(vo, noisy_priors(gt_ydown), CAMERA_UP)
    assert bad.map_tilt_deg > 80 and len(bad.problems) == 1 and "nearest axis: y" in bad.problems[0]
    with pytest.raises(ConfigError, match="not z-up.*up_axis_cam"):
        require_gravity(vo, noisy_priors(gt_ydown), CAMERA_UP, tmp_path / "priors.txt")
    assert require_gravity(vo, noisy_priors(gt_ydown), None, tmp_path / "priors.txt") is None


def test_wrong_body_up_axis_is_found(walk):
    gt, _, vo = walk
    result = check_gravity(vo, noisy_priors(gt), (0.0, 0.0, 1.0))  # camera z is forward
    assert result.body_tilt_deg > 80 and "body's up axis" in result.problems[0]


def test_a_straight_line_spans_no_plane():
    line = np.outer(np.linspace(0, 50, 40), [1.0, 2.0, 0.5])
    assert plane_normal(line, 2.0) is None
    flat = np.random.default_rng(0).normal(size=(200, 3)) * [20.0, 10.0, 0.3]
    assert abs(plane_normal(flat, 2.0)[2]) > 0.99


def test_without_the_gravity_assumption_a_y_down_map_fuses(walk):
    """What the error advises (up_axis_cam: null) works on the y-down data."""
    _, gt_ydown, vo = walk
    result = fuse(vo, noisy_priors(gt_ydown), BackendConfig(up_axis_cam=None))
    assert ape_rmse_m(gt_ydown, result.trajectory) < 2.0
