"""Pose refinement weights and the window bundle adjustment's bookkeeping: shuffled
observations, fixed cameras, the reported inlier order and covariance."""

import numpy as np

from i3dslam.geometry import make_pose, transform_points
from i3dslam.vo.refine import bundle_adjust, refine_pose


def unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def scene(n_points=200, n_cams=5, seed=0):
    rng = np.random.default_rng(seed)
    points = rng.uniform(-10, 10, (n_points, 3))
    T = np.stack([make_pose(np.eye(3), [0.5 * k, 0.1 * k, 0.0]) for k in range(n_cams)])
    return points, T


def test_zero_weight_points_do_not_move_the_pose_but_are_classified():
    points, T = scene()
    bearings = unit(transform_points(T[2], points))
    biased = points.copy()
    biased[:100] *= 0.9  # young points: depths shrunk towards the origin
    guess = T[2].copy()
    guess[:3, 3] += [0.03, -0.02, 0.01]
    weights = np.r_[np.zeros(100), np.ones(100)]
    T_ref, inlier = refine_pose(guess, biased, bearings, 0.5, 0.01, 8, weights)
    assert np.abs(T_ref - T[2]).max() < 1e-8  # the mature half alone gives the exact pose
    assert inlier[100:].all()
    T_all, _ = refine_pose(guess, biased, bearings, 0.5, 0.01, 8)
    assert np.abs(T_all - T[2]).max() > 1e-3  # with them, the pose is pulled off


def test_bundle_adjust_accepts_shuffled_observations_and_reports_them_in_order():
    points, T = scene()
    cams = np.repeat(np.arange(len(T)), len(points))
    pids = np.tile(np.arange(len(points)), len(T))
    bearings = np.concatenate([unit(transform_points(Tk, points)) for Tk in T])
    bearings[7] = -bearings[7]  # one outlier
    rng = np.random.default_rng(1)
    T0 = T.copy()
    T0[2:, :3, 3] += rng.normal(0, 0.02, (3, 3))
    X0 = points + rng.normal(0, 0.02, points.shape)
    fixed = np.array([True, True, False, False, False])
    shuffle = rng.permutation(len(cams))
    result = bundle_adjust(
        T0, X0, cams[shuffle], pids[shuffle], bearings[shuffle], fixed, 0.02, 0.005, 8
    )
    assert np.abs(result.T_cam_vo - T).max() < 1e-6
    assert np.abs(result.T_cam_vo[:2] - T0[:2]).max() == 0.0  # fixed cameras untouched
    assert np.flatnonzero(~result.inlier).tolist() == [int(np.flatnonzero(shuffle == 7)[0])]
    cov = result.covariance
    assert np.abs(cov[:12]).max() == 0.0 and np.abs(cov[:, :12]).max() == 0.0
    free = cov[12:, 12:]
    assert np.allclose(free, free.T) and np.linalg.eigvalsh(free).min() > 0
