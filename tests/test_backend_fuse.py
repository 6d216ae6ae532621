"""Standalone fusion on synthetic routes: drift, unknown scale, outliers, segment breaks.

The synthetic routes come from ``helpers.py``. Fused results are scored with evo's APE and NO
alignment.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers import VO_SCALE, ape_rmse_m, drifting_vo, noisy_priors, route
from scipy.spatial.transform import Rotation

from i3dslam.backend import BackendConfig, PriorSet, fuse, get_backend
from i3dslam.geometry import (
    Trajectory,
    invert_pose,
    make_pose,
    wrap_angle_rad,
    yaw_of_R_world_cam,
)


@pytest.fixture(scope="module")
def gt() -> Trajectory:
    return route()


@pytest.fixture(scope="module")
def vo(gt) -> Trajectory:
    return drifting_vo(gt)


def test_drift_and_scale_recovered(gt, vo):
    result = fuse(vo, noisy_priors(gt), BackendConfig(), odometry_scale="unknown")
    assert gt.path_length_m() > 290
    assert ape_rmse_m(gt, vo) > 50.0  # VO alone is nowhere near the map frame
    assert result.localized_mask.all()
    assert ape_rmse_m(gt, result.trajectory) < 1.5
    assert result.scale_per_segment[0] == pytest.approx(1.0 / VO_SCALE, rel=0.03)
    assert result.alignment_scale_per_segment[0] == pytest.approx(1.0 / VO_SCALE, rel=0.1)


def test_gross_outliers_rejected(gt, vo):
    priors = noisy_priors(gt, outlier_share=0.3, seed=5)
    result = fuse(vo, priors, BackendConfig())
    assert ape_rmse_m(gt, result.trajectory) < 2.0
    rejected = result.stats.n_priors_gated_out + result.stats.n_priors_ransac_out
    assert rejected >= 0.2 * len(priors)
    assert result.scale_per_segment[0] == pytest.approx(1.0 / VO_SCALE, rel=0.03)


@pytest.mark.parametrize("kernel", ["huber", "none"])
def test_other_kernels(gt, vo, kernel):
    result = fuse(
        vo, noisy_priors(gt, outlier_share=0.3, seed=5), BackendConfig(robust_kernel=kernel)
    )
    assert ape_rmse_m(gt, result.trajectory) < 2.5


def test_metric_odometry(gt):
    odom = drifting_vo(gt)
    odom.T_world_cam[:, :3, 3] /= VO_SCALE  # metric, still drifting in yaw
    result = fuse(odom, noisy_priors(gt), BackendConfig(), odometry_scale="metric")
    assert ape_rmse_m(gt, result.trajectory) < 1.5
    assert result.scale_per_segment[0] == pytest.approx(1.0, abs=0.01)


def test_not_localized_before_first_prior(gt, vo):
    priors = noisy_priors(gt)
    late = priors.t_sec >= 60.0
    result = fuse(
        vo,
        PriorSet(priors.t_sec[late], priors.position_world_m[late], priors.sigma_m[late]),
        BackendConfig(),
    )
    assert not result.localized_mask[:60].any()
    assert result.localized_mask[60:].all()
    assert result.trajectory.t_sec[0] == 60.0
    assert ape_rmse_m(gt, result.trajectory) < 1.5


def test_segment_break_bridged(gt):
    """Tracking lost at pose 150: the second segment starts in another random Sim(3) frame."""
    vo_a = drifting_vo(gt)
    T_other = make_pose(Rotation.random(random_state=3).as_matrix(), [40.0, -7.0, 3.0])
    vo_b = drifting_vo(Trajectory(gt.t_sec[150:], gt.T_world_cam[150:]), seed=4, T_vo_start=T_other)
    vo_b.T_world_cam[:, :3, 3] *= 2.5  # and another scale
    odom = Trajectory(gt.t_sec, np.concatenate([vo_a.T_world_cam[:150], vo_b.T_world_cam]))
    segment_ids = np.repeat([0, 1], 150)
    result = fuse(
        odom, noisy_priors(gt, outlier_share=0.2), BackendConfig(), segment_ids=segment_ids
    )
    assert result.localized_mask.sum() > 280
    assert set(result.scale_per_segment) == {0, 1}
    assert result.scale_per_segment[1] == pytest.approx(1.0 / (2.5 * VO_SCALE), rel=0.03)
    assert ape_rmse_m(gt, result.trajectory) < 2.0


def test_bad_arguments(gt, vo):
    with pytest.raises(ValueError, match="odometry_scale"):
        fuse(vo, noisy_priors(gt), BackendConfig(), odometry_scale="meters")
    with pytest.raises(ValueError, match="segment ids"):
        fuse(vo, noisy_priors(gt), BackendConfig(), segment_ids=np.zeros(3))


def _feed_one_shot(gt, vo, priors: dict, scale_noise=0.02, seed=3, config=BackendConfig()):
    """A ``FusionBackend`` fed ``vo`` keyframe by keyframe, each with a camera-height scale
    (the true metres per unit, ``scale_noise`` relative noise), and ``priors`` ``{kf_id:
    (position, sigma_m, yaw, sigma_yaw)}``; returns it and the pose error (m) and heading
    error (deg) of each keyframe right after its update (NaN: not localized)."""
    rng = np.random.default_rng(seed)
    backend = get_backend(config)
    error_m, heading_deg = np.full(len(gt), np.nan), np.full(len(gt), np.nan)
    for i in range(len(gt)):
        T_prev_cur = invert_pose(vo.T_world_cam[i - 1]) @ vo.T_world_cam[i] if i else None
        scale = (1.0 + scale_noise * rng.normal()) / VO_SCALE
        backend.add_keyframe(i, float(gt.t_sec[i]), 0, T_prev_cur=T_prev_cur, metres_per_unit=scale)
        if i in priors:
            backend.add_prior(i, *priors[i])
        backend.update()
        T = backend.pose(i)
        if T is not None:
            error_m[i] = np.linalg.norm(T[:3, 3] - gt.positions_xyz[i])
            d_yaw = yaw_of_R_world_cam(T[:3, :3]) - yaw_of_R_world_cam(gt.T_world_cam[i, :3, :3])
            heading_deg[i] = abs(np.degrees(wrap_angle_rad(d_yaw)))
    return backend, error_m, heading_deg


def _head(traj: Trajectory, n: int) -> Trajectory:
    return Trajectory(traj.t_sec[:n], traj.T_world_cam[:n])


def _prior(gt, i: int, offset_m=(0.0, 0.0, 0.0), rng=None):
    rng = rng or np.random.default_rng(i)
    p = gt.positions_xyz[i] + np.asarray(offset_m) + rng.normal(0.0, 1.0, 3) * [1, 1, 0.2]
    yaw = yaw_of_R_world_cam(gt.T_world_cam[i, :3, :3]) + np.radians(rng.normal(0.0, 1.0))
    return p, 2.0, yaw, np.radians(2.0)


def test_one_prior_with_yaw_and_the_camera_height_align_a_chain(gt, vo):
    """Monocular VO with its scale from the camera height: one 4-DoF prior localizes the
    segment at once, and it stays localized by VO alone."""
    one = BackendConfig(single_shot_min_priors=1)
    backend, error_m, heading_deg = _feed_one_shot(
        _head(gt, 60), _head(vo, 60), {10: _prior(gt, 10)}, config=one
    )
    assert np.isnan(error_m[:10]).all()  # nothing before the first fix
    assert not np.isnan(error_m[10:]).any()  # localized from that prior on
    assert error_m[10] < 3.0 and heading_deg[10] < 3.0
    assert np.nanmax(error_m[10:40]) < 4.0  # VO drifts 0.17 deg per keyframe in yaw:
    assert np.nanmax(heading_deg[10:25]) < 5.0
    assert backend.stats.n_yaw_priors_accepted == 1
    assert backend.scales()[0] == pytest.approx(1.0 / VO_SCALE, rel=0.05)
    # without the height the same prior aligns nothing (the scale is unknown)
    plain = get_backend(BackendConfig())
    for i in range(20):
        T_prev_cur = invert_pose(vo.T_world_cam[i - 1]) @ vo.T_world_cam[i] if i else None
        plain.add_keyframe(i, float(gt.t_sec[i]), 0, T_prev_cur=T_prev_cur)
        if i == 10:
            plain.add_prior(i, *_prior(gt, 10))
        plain.update()
    assert not plain.is_localized(19)
    # by default a second prior that agrees (position and yaw) confirms the first fix
    priors = {10: _prior(gt, 10), 12: _prior(gt, 12)}
    _, error_m, _ = _feed_one_shot(_head(gt, 20), _head(vo, 20), priors)
    assert np.isnan(error_m[:12]).all() and error_m[12] < 3.0


def test_a_scale_measured_with_the_prior_aligns_a_chain_without_the_camera_height(gt, vo):
    """No camera height: the scale measured at the prior's own keyframe (``add_scale``, as
    the map's ranges give it) lets that one 4-DoF prior align the segment; its sigma goes
    into the graph as a log-scale prior."""
    one = BackendConfig(single_shot_min_priors=1)
    backend = get_backend(one)
    for i in range(30):
        T_prev_cur = invert_pose(vo.T_world_cam[i - 1]) @ vo.T_world_cam[i] if i else None
        backend.add_keyframe(i, float(gt.t_sec[i]), 0, T_prev_cur=T_prev_cur)
        if i == 10:
            backend.add_prior(i, *_prior(gt, 10))
            backend.add_scale(i, 1.03 / VO_SCALE, 0.1)
        backend.update()
        assert backend.is_localized(i) == (i >= 10)
    error_m = np.linalg.norm(backend.pose(29)[:3, 3] - gt.positions_xyz[29])
    assert error_m < 3.0
    assert backend.scales()[0] == pytest.approx(1.0 / VO_SCALE, rel=0.06)
    with pytest.raises(ValueError, match="positive"):
        backend.add_scale(29, -1.0, 0.1)
    with pytest.raises(ValueError, match="unknown keyframe"):
        backend.add_scale(99, 1.0, 0.1)


def test_wrong_first_fix_is_corrected_by_the_next_consistent_priors(gt, vo):
    priors = {10: _prior(gt, 10, offset_m=(30.0, -12.0, 0.0))}
    priors.update({i: _prior(gt, i) for i in range(11, 60)})
    one = BackendConfig(single_shot_min_priors=1)  # trust the first prior alone
    backend, error_m, heading_deg = _feed_one_shot(_head(gt, 60), _head(vo, 60), priors, config=one)
    assert error_m[10] > 10.0  # the wrong fix is taken
    assert backend.stats.n_relocalizations >= 1
    fixed = 10 + np.argmax(error_m[10:] < 5.0)
    assert fixed - 10 <= 10  # corrected within 10 keyframes
    assert np.nanmax(error_m[fixed:]) < 5.0 and np.nanmedian(heading_deg[fixed:]) < 3.0
    # by default the first fix waits for a second prior that agrees: the wrong one never is
    _, error_m, _ = _feed_one_shot(_head(gt, 30), _head(vo, 30), priors)
    assert np.isnan(error_m[:11]).all() and np.nanmax(error_m) < 5.0


def test_two_agreeing_priors_among_many_that_disagree_do_not_fix_a_segment(gt, vo):
    """Retrievals scattered over the map, then two that agree on the same wrong place: most
    of the buffered priors contradict that hypothesis, so it is not taken; right priors
    that follow align the segment."""
    rng = np.random.default_rng(5)
    scattered = rng.uniform(15.0, 40.0, 6)[:, None] * np.stack(
        [np.cos(angles := rng.uniform(0.0, 2.0 * np.pi, 6)), np.sin(angles), np.zeros(6)], 1
    )
    priors = {2 + i: _prior(gt, 2 + i, offset_m=offset) for i, offset in enumerate(scattered)}
    priors.update({i: _prior(gt, i, offset_m=(30.0, -12.0, 0.0)) for i in (8, 9)})
    priors.update({i: _prior(gt, i) for i in range(10, 30)})
    any_share = BackendConfig(single_shot_min_fraction=0.0)
    _, error_m, _ = _feed_one_shot(_head(gt, 30), _head(vo, 30), priors, config=any_share)
    assert error_m[9] > 10.0  # 2 of 8 agree: the wrong fix is taken
    _, error_m, _ = _feed_one_shot(_head(gt, 30), _head(vo, 30), priors)
    assert np.isnan(error_m[:10]).all()  # by default: not localized on 2 of 8
    assert np.nanmax(error_m[20:]) < 5.0


def test_a_yaw_off_by_a_half_turn_is_gated_out(gt, vo):
    priors = {i: _prior(gt, i) for i in range(10, 40, 2)}
    p, sigma, yaw, sigma_yaw = priors[30]
    priors[30] = (p, sigma, yaw + np.pi, sigma_yaw)
    backend, _, heading_deg = _feed_one_shot(_head(gt, 40), _head(vo, 40), priors)
    assert backend.stats.n_yaw_priors_gated_out == 1
    assert np.nanmax(heading_deg[10:]) < 5.0
