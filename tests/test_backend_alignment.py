"""Closed-form and RANSAC Sim(3) alignment; the Sim(3) centre factor's Jacobian."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from i3dslam.backend import factors as F
from i3dslam.backend import ransac_umeyama, umeyama


def _points(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-20.0, 20.0, (n, 3)) * [1.0, 1.0, 0.2]


def test_umeyama_exact():
    R = Rotation.random(random_state=1).as_matrix()
    p_vo = _points(20)
    p_world = 2.7 * p_vo @ R.T + [5.0, -3.0, 1.0]
    R_est, t_est, s_est = umeyama(p_vo, p_world)
    np.testing.assert_allclose(R_est, R, atol=1e-9)
    np.testing.assert_allclose(t_est, [5.0, -3.0, 1.0], atol=1e-9)
    assert s_est == pytest.approx(2.7)
    assert umeyama(p_vo, p_world, with_scale=False)[2] == 1.0


def test_ransac_rejects_gross_outliers():
    rng = np.random.default_rng(2)
    R = Rotation.random(random_state=3).as_matrix()
    p_vo = _points(40, seed=4)
    p_world = 0.5 * p_vo @ R.T + [100.0, 0.0, 0.0] + rng.normal(0.0, 0.5, (40, 3))
    bad = rng.random(40) < 0.4
    p_world[bad] += rng.uniform(15.0, 60.0, (int(bad.sum()), 3))
    alignment = ransac_umeyama(
        p_vo, p_world, np.full(40, 0.5), threshold_m=2.0, iterations=200, min_inliers=5,
        min_spread_ratio=0.05,
    )  # fmt: skip
    assert alignment is not None
    np.testing.assert_array_equal(alignment.inlier_mask, ~bad)
    assert alignment.scale == pytest.approx(0.5, rel=0.02)
    np.testing.assert_allclose(alignment.apply(p_vo[~bad]), p_world[~bad], atol=2.0)


def test_ransac_refuses_collinear():
    p_vo = np.outer(np.arange(20.0), [1.0, 0.0, 0.0])
    alignment = ransac_umeyama(
        p_vo, 2.0 * p_vo, np.ones(20), threshold_m=2.0, iterations=50, min_inliers=5,
        min_spread_ratio=0.03,
    )  # fmt: skip
    assert alignment is None


def test_center_factor_jacobian_and_conversions():
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=5).as_matrix()
    T[:3, 3] = [3.0, -1.0, 2.0]
    S = F.sim3_from_pose(T, 0.37)
    np.testing.assert_allclose(F.pose_from_sim3(S), T, atol=1e-12)
    factor = F.position_prior_factor(0, np.array([1.0, 1.0, 1.0]), gtsam.noiseModel.Unit.Create(3))
    values = gtsam.Values()
    values.insert(0, S)
    J = factor.linearize(values).jacobian()[0][:, :7]
    numeric = np.zeros((3, 7))
    for k in range(7):
        xi = np.zeros(7)
        xi[k] = 1e-6
        numeric[:, k] = (F.center_of(S.retract(xi)) - F.center_of(S)) / 1e-6
    np.testing.assert_allclose(J, numeric, atol=1e-5)
