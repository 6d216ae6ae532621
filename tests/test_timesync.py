"""nearest_in_time: evo's nearest-time association, the one used for evaluation, priors and
benchmarks alike."""

import numpy as np
import pytest
from evo.core import sync
from helpers import random_poses, toy_trajectory

from i3dslam.backend import match_priors
from i3dslam.geometry import Trajectory
from i3dslam.timesync import MAX_DIFF_SEC, nearest_in_time


def brute_force_nearest(t_ref: np.ndarray, t: np.ndarray, max_diff: float) -> np.ndarray:
    diff = np.abs(t[:, None] - t_ref[None, :])
    idx = np.argmin(diff, axis=1)  # the first (earlier) on a tie
    return np.where(diff[np.arange(len(t)), idx] <= max_diff, idx, -1)


@pytest.mark.parametrize("seed", range(5))
def test_nearest_in_time_is_the_nearest_reference_within_the_tolerance(seed):
    rng = np.random.default_rng(seed)
    t_ref = np.sort(rng.uniform(0.0, 20.0, 200))
    t = rng.uniform(-1.0, 21.0, 300)  # unsorted queries, some outside the reference span
    idx = nearest_in_time(t_ref, t, 0.05)
    np.testing.assert_array_equal(idx, brute_force_nearest(t_ref, t, 0.05))
    assert 0 < np.sum(idx >= 0) < len(t)


def test_ties_go_to_the_earlier_time_and_empty_inputs_match_nothing():
    t_ref = np.array([0.0, 1.0, 2.0])
    np.testing.assert_array_equal(nearest_in_time(t_ref, [0.5, 1.5, 2.5], 0.5), [0, 1, 2])
    np.testing.assert_array_equal(nearest_in_time([], [0.0, 1.0]), [-1, -1])
    assert nearest_in_time(t_ref, []).shape == (0,)
    np.testing.assert_array_equal(nearest_in_time([5.0], [5.01, 6.0], 0.05), [0, -1])


def test_it_pairs_the_poses_evo_associate_trajectories_pairs():
    gt = toy_trajectory(100, seed=1, rate_hz=10.0)
    rng = np.random.default_rng(2)
    t_est = np.sort(rng.choice(gt.t_sec, 60, replace=False)) + rng.normal(0, 0.003, 60)
    est = Trajectory(t_est, random_poses(60, seed=3))
    idx = nearest_in_time(gt.t_sec, est.t_sec)
    ref, _ = sync.associate_trajectories(gt.to_evo(), est.to_evo(), max_diff=MAX_DIFF_SEC)
    np.testing.assert_allclose(gt.t_sec[idx[idx >= 0]], ref.timestamps)


def test_priors_are_matched_to_odometry_by_the_same_association():
    rng = np.random.default_rng(4)
    t_odom = np.cumsum(rng.uniform(0.05, 0.15, 400))
    t_prior = rng.uniform(0.0, t_odom[-1], 100)
    np.testing.assert_array_equal(
        match_priors(t_odom, t_prior, 0.02), nearest_in_time(t_odom, t_prior, 0.02)
    )
