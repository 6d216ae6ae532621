"""``Sim3Smoother``: the iSAM2 graph alone -- chaining, priors, fixed lag, batch refinement,
yaw and scale priors."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import VO_SCALE, drifting_vo, route
from scipy.spatial.transform import Rotation

from i3dslam.backend import BackendConfig, BackendStats
from i3dslam.backend import factors as F
from i3dslam.backend.smoother import Sim3Smoother
from i3dslam.geometry import (
    R_world_cam_from_yaw_pitch_roll,
    invert_pose,
    wrap_angle_rad,
    yaw_of_R_world_cam,
)

T_LEVEL = R_world_cam_from_yaw_pitch_roll(0.4, 0.0, 0.0)


def _chain(n: int, lag: int, prior_every: int = 5) -> tuple[Sim3Smoother, object]:
    """``n`` keyframes of a drifting VO of ``route``: the first anchored at the truth (scale
    1 / VO_SCALE), the rest chained by VO, a 1 m position prior every ``prior_every``."""
    gt = route(n)
    vo = drifting_vo(gt)
    smoother = Sim3Smoother(BackendConfig(smoother_lag_keyframes=lag), False, BackendStats())
    cov = F.default_vo_cov(np.eye(4), 0.01, 0.05, 0.01)
    for i in range(n):
        smoother.track(i)
        if i == 0:
            smoother.add_anchor(0, gt.T_world_cam[0], 1.0 / VO_SCALE)
        else:
            step = invert_pose(vo.T_world_cam[i - 1]) @ vo.T_world_cam[i]
            smoother.add_odometry(i - 1, i, step, cov)
        if i % prior_every == 0:
            smoother.add_position_prior(i, gt.positions_xyz[i], 1.0)
        smoother.solve()
        smoother.marginalize_old(keep={i})
    return smoother, gt


def test_chain_with_priors_follows_the_truth():
    smoother, gt = _chain(120, lag=0)
    values = smoother.values()
    assert sorted(values) == list(range(120)) and smoother.stats.n_priors_accepted == 24
    err_m = [np.linalg.norm(F.center_of(values[k]) - gt.positions_xyz[k]) for k in values]
    assert np.sqrt(np.mean(np.square(err_m))) < 1.5
    assert values[119].scale() == pytest.approx(1.0 / VO_SCALE, rel=0.1)  # metres per unit
    cov_m2 = smoother.position_cov_m2(119)
    assert cov_m2.shape == (3, 3) and 0.0 < np.trace(cov_m2) < 30.0


def test_fixed_lag_freezes_old_keyframes_and_refine_brings_them_back():
    smoother, gt = _chain(150, lag=40)
    assert smoother.is_frozen(0) and not smoother.is_frozen(149)
    assert smoother.is_solved(0) and smoother.is_solved(149)
    assert sorted(smoother.values()) == list(range(150))  # frozen ones keep their estimate
    before = F.center_of(smoother.guess(0))
    smoother.refine(max_iterations=10)
    assert not smoother.is_frozen(0) and sorted(smoother.values()) == list(range(150))
    assert np.linalg.norm(F.center_of(smoother.guess(0)) - before) < 2.0


@pytest.mark.parametrize("factor", ["yaw", "scale"])
def test_yaw_and_scale_factors_have_the_numerical_jacobian(factor):
    import gtsam
    from gtsam.symbol_shorthand import X

    rng = np.random.default_rng(4)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rng.normal(0.0, 0.3, 3)).as_matrix() @ T_LEVEL
    S = F.sim3_from_pose(T, 2.5)
    noise = gtsam.noiseModel.Unit.Create(1)
    if factor == "yaw":
        f = F.yaw_prior_factor(X(0), 0.3, noise)
    else:
        f = F.log_scale_prior_factor(X(0), 1.7, noise)
    values = gtsam.Values()
    values.insert(X(0), S)
    H = f.linearize(values).jacobian()[0]
    e0 = f.unwhitenedError(values)
    numeric = np.zeros((1, 7))
    for j in range(7):
        xi = np.zeros(7)
        xi[j] = 1e-6
        moved = gtsam.Values()
        moved.insert(X(0), S.compose(gtsam.Similarity3.Expmap(xi)))
        numeric[0, j] = (f.unwhitenedError(moved) - e0)[0] / 1e-6
    np.testing.assert_allclose(H, numeric, atol=1e-4)


def test_yaw_priors_turn_a_chain_anchored_with_the_wrong_heading():
    gt = route(40)
    vo = drifting_vo(gt)
    smoother = Sim3Smoother(BackendConfig(), False, BackendStats())
    T0 = gt.T_world_cam[0].copy()
    turn = Rotation.from_euler("z", 25.0, degrees=True).as_matrix()
    T0[:3, :3] = turn @ T0[:3, :3]  # the anchor is 25 deg off
    cov = F.default_vo_cov(np.eye(4), 0.01, 0.05, 0.01)
    for i in range(40):
        smoother.track(i)
        if i == 0:
            smoother.add_anchor(0, T0, 1.0 / VO_SCALE)
        else:
            smoother.add_odometry(
                i - 1, i, invert_pose(vo.T_world_cam[i - 1]) @ vo.T_world_cam[i], cov
            )
        smoother.add_scale_prior(i, 1.0 / VO_SCALE, 0.05)
        if i % 5 == 0:
            smoother.add_position_prior(i, gt.positions_xyz[i], 1.0)
            smoother.add_yaw_prior(
                i, yaw_of_R_world_cam(gt.T_world_cam[i, :3, :3]), np.radians(2.0)
            )
        smoother.solve()
    values = smoother.values()
    d = [
        yaw_of_R_world_cam(values[k].rotation().matrix())
        - yaw_of_R_world_cam(gt.T_world_cam[k, :3, :3])
        for k in values
    ]
    assert np.degrees(np.abs(wrap_angle_rad(np.array(d)))).max() < 3.0
    assert smoother.stats.n_yaw_priors_accepted == 8
    assert 0.0 < smoother.yaw_sigma_rad(39) < np.radians(5.0)
