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
        p_vo,
        p_world,
        np.full(40, 0.5),
        threshold_m=2.0,
        iterations=200,
        min_inliers=5,
        min_spread_ratio=0.05,
    )
    assert alignment is not None
    np.testing.assert_array_equal(alignment.inlier_mask, ~bad)
    assert alignment.scale == pytest.approx(0.5, rel=0.02)
    np.testing.assert_allclose(alignment.apply(p_vo[~bad]), p_world[~bad], atol=2.0)


def test_ransac_refuses_collinear():
    p_vo = np.outer(np.arange(20.0), [1.0, 0.0, 0.0])
    alignment = ransac_umeyama(
        p_vo,
        2.0 * p_vo,
        np.ones(20),
        threshold_m=2.0,
        iterations=50,
        min_inliers=5,
        min_spread_ratio=0.03,
    )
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
    np.testing.assert_allclose(J, _numeric_jacobian(F.center_of, S), atol=1e-5)


def _numeric_jacobian(f, S: gtsam.Similarity3, eps: float = 1e-6) -> np.ndarray:
    """Forward differences of ``f(S)`` under the right perturbation ``S.retract(xi)``."""
    columns = []
    for k in range(7):
        xi = np.zeros(7)
        xi[k] = eps
        columns.append((f(S.retract(xi)) - f(S)) / eps)
    return np.stack(columns, axis=1)


def _straight_walk(n: int = 20) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A straight, level walk in a camera-like VO frame (``-y`` up, ``z`` forward) and its
    map positions: 0.5 m per VO unit, heading 40 deg, 1.6 m above the ground."""
    p_vo = np.outer(np.arange(n, dtype=float), [0.0, 0.0, 2.0])  # along the optical axis
    R_world_cam = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    R_yaw = Rotation.from_euler("z", 40.0, degrees=True).as_matrix()
    p_world = 0.5 * p_vo @ (R_yaw @ R_world_cam).T + [10.0, 5.0, 1.6]
    return p_vo, p_world, R_yaw @ R_world_cam


def test_gravity_aware_alignment_of_a_straight_path():
    p_vo, p_world, R_true = _straight_walk()
    kwargs = dict(threshold_m=2.0, iterations=100, min_inliers=5, min_spread_ratio=0.03)
    # Without the up direction a straight line leaves a rotation free: refused.
    assert ransac_umeyama(p_vo, p_world, np.ones(20), **kwargs) is None
    alignment = ransac_umeyama(
        p_vo, p_world, np.ones(20), up_vo=np.array([0.0, -1.0, 0.0]), max_rel_std=0.1, **kwargs
    )
    assert alignment is not None and alignment.n_inliers == 20
    np.testing.assert_allclose(alignment.R_world_vo, R_true, atol=1e-9)
    assert alignment.scale == pytest.approx(0.5)
    # Too short a stretch of 1 m priors to pin the scale to 10 %: deferred (6 priors over
    # 5 m: 1 / (1.7 m x sqrt 6) = 24 %); metre-accurate priors over 19 m: 1 / (5.5 x sqrt 20).
    assert (
        ransac_umeyama(
            p_vo[:6],
            p_world[:6],
            np.ones(6),
            up_vo=np.array([0.0, -1.0, 0.0]),
            max_rel_std=0.1,
            **kwargs,
        )
        is None
    )


def test_a_hub_retrieval_is_one_vote():
    """The same map keyframe returned again and again while the camera moves is one place:
    it must not outvote a smaller set of distinct, consistent priors."""
    p_vo, p_world, _ = _straight_walk(12)
    p_world = p_world.copy()
    p_world[4:] = [40.0, -30.0, 1.6]  # 8 queries: one hub; 4 distinct right ones
    alignment = ransac_umeyama(
        p_vo,
        p_world,
        np.ones(12),
        threshold_m=2.0,
        iterations=100,
        min_inliers=3,
        min_spread_ratio=0.03,
        up_vo=np.array([0.0, -1.0, 0.0]),
        max_rel_std=1.0,
    )
    assert alignment is not None
    np.testing.assert_array_equal(alignment.inlier_mask, np.arange(12) < 4)
    assert alignment.scale == pytest.approx(0.5)


def test_up_direction_factor_jacobian():
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=7).as_matrix()
    S = F.sim3_from_pose(T, 1.3)
    up_cam = np.array([0.0, -1.0, 0.0])
    factor = F.up_direction_factor(0, up_cam, gtsam.noiseModel.Unit.Create(2))
    values = gtsam.Values()
    values.insert(0, S)
    J = factor.linearize(values).jacobian()[0][:, :7]
    numeric = _numeric_jacobian(lambda S_: (S_.rotation().matrix() @ up_cam)[:2], S)
    np.testing.assert_allclose(J, numeric, atol=1e-5)
