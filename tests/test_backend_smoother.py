"""``Sim3Smoother``: the iSAM2 graph alone -- chaining, priors, fixed lag, batch refinement."""

from __future__ import annotations

import numpy as np
import pytest
from test_backend_fuse import VO_SCALE, drifting_vo, route

from i3dslam.backend import BackendConfig, BackendStats
from i3dslam.backend import factors as F
from i3dslam.backend.smoother import Sim3Smoother
from i3dslam.geometry import invert_pose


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
