"""The online ``FusionBackend``: localization state, predictions, robustness, recovery."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from helpers import VO_SCALE, ape_rmse_m, drifting_vo, noisy_priors, route

from i3dslam.backend import BackendConfig, fuse, get_backend
from i3dslam.backend.isam import FusionBackend
from i3dslam.geometry import Trajectory, invert_pose


def _feed(backend: FusionBackend, vo, priors, start: int, stop: int) -> None:
    by_kf = {
        int(t): (p, s) for t, p, s in zip(priors.t_sec, priors.position_world_m, priors.sigma_m)
    }
    for i in range(start, stop):
        T_prev_cur = invert_pose(vo.T_world_cam[i - 1]) @ vo.T_world_cam[i] if i else None
        backend.add_keyframe(i, float(vo.t_sec[i]), 0, T_prev_cur=T_prev_cur)
        if i in by_kf:
            backend.add_prior(i, *by_kf[i])
        backend.update()


def test_online_localization_and_prediction():
    gt = route(200)
    vo, priors = drifting_vo(gt), noisy_priors(gt)
    backend = get_backend(BackendConfig())
    _feed(backend, vo, priors, 0, 5)
    assert backend.predicted_position(4) is None  # no alignment yet: global retrieval
    assert not backend.is_localized(4) and backend.pose(4) is None
    traj, mask = backend.trajectory()
    assert len(traj) == 0 and not mask.any()
    _feed(backend, vo, priors, 5, 200)
    assert backend.is_localized(199)
    for query in ({"kf_id": 199}, {"t_sec": 199.4}):
        prediction = backend.predicted_position(**query)
        err_m = prediction.position_world_m - gt.positions_xyz[199]
        assert np.linalg.norm(err_m) < 3.0
        assert err_m @ np.linalg.solve(prediction.cov_world_m2 + np.eye(3), err_m) < 16.3
        assert np.all(np.linalg.eigvalsh(prediction.cov_world_m2) > 0)
    backend.add_keyframe(200, 200.0, 0, T_prev_cur=np.eye(4))  # not yet solved: chained VO
    assert backend.predicted_position(200) is not None
    assert backend.scales()[0] == pytest.approx(1.0 / VO_SCALE, rel=0.05)


def test_gross_outliers_over_3000_updates_do_not_crash():
    gt = route(3000, seed=7)
    vo, priors = drifting_vo(gt, seed=8), noisy_priors(gt, outlier_share=0.35, seed=9)
    backend = get_backend(BackendConfig(robust_kernel="cauchy", factorization="CHOLESKY"))
    _feed(backend, vo, priors, 0, 3000)
    poses = backend.estimate()
    assert len(poses) > 2900
    err_m = np.array([np.linalg.norm(poses[k][:3, 3] - gt.positions_xyz[k]) for k in poses])
    assert np.sqrt(np.mean(err_m**2)) < 3.0
    assert backend.stats.n_priors_gated_out > 0.2 * len(priors)
    assert backend.stats.n_relocalizations == 0  # scattered outliers never agree


@pytest.mark.parametrize("relocalize", [True, False])
def test_wrong_alignment_is_left_when_rejected_priors_agree(relocalize):
    """The first 60 keyframes' priors are all 40 m off (a consistent wrong lock, e.g. a
    repeated facade); from then on 3 in 4 are right, but the gate rejects them, and every
    4th still confirms the wrong estimate (what a gated retrieval around it returns)."""
    gt, n_wrong = route(300), 60
    vo, priors = drifting_vo(gt), noisy_priors(gt)
    wrong = (priors.t_sec < n_wrong) | (np.arange(len(priors.t_sec)) % 4 == 0)
    priors.position_world_m[wrong] += [40.0, 0.0, 0.0]
    backend = get_backend(BackendConfig(relocalize=relocalize))
    _feed(backend, vo, priors, 0, 300)
    err_m = np.linalg.norm(backend.pose(299)[:3, 3] - gt.positions_xyz[299])
    if not relocalize:  # the failure mode this guards against
        assert err_m > 20.0 and backend.stats.n_relocalizations == 0
        return
    assert backend.stats.n_relocalizations == 1 and err_m < 3.0
    assert backend.same_alignment(0, 299)  # the whole VO segment is re-aligned, not cut
    poses = backend.estimate()
    first = min(poses)  # before the first right prior only the VO would place a keyframe
    assert n_wrong <= first <= n_wrong + 6 and sorted(poses) == list(range(first, 300))
    assert backend.pose(0) is None and backend.predicted_position(first - 1) is None
    err_m = [np.linalg.norm(poses[k][:3, 3] - gt.positions_xyz[k]) for k in range(first, 300)]
    assert max(err_m) < 5.0
    assert backend.scales()[0] == pytest.approx(1.0 / VO_SCALE, rel=0.1)
    assert backend.alignment_scale_of(299) == pytest.approx(1.0 / VO_SCALE, rel=0.1)


def _ape_with_burst(
    where: str | None, gt, vo, every: int = 3, **config
) -> tuple[float, int, float]:
    """Fused APE (m), relocalizations and the localized share of the keyframes with 30 % of
    the priors shifted 50 m in one block."""
    priors = noisy_priors(gt, every=every)
    m = len(priors.t_sec)
    if where is not None:
        first = 0 if where == "start" else int(0.35 * m)
        priors.position_world_m[first : first + int(0.3 * m), :2] += [50.0, 0.0]
    result = fuse(vo, priors, BackendConfig(**config))
    share = len(result.trajectory) / len(gt)
    return ape_rmse_m(gt, result.trajectory), result.stats.n_relocalizations, share


def test_a_consistent_burst_at_the_start_or_in_the_middle_does_no_harm():
    """Odometry continuous: a burst of priors that agree with each other 50 m away loses
    against the 70 % that agree with the odometry, also when it made the first alignment;
    then the keyframes before the first right prior are not localized (only the VO,
    extrapolated backwards, would place them)."""
    gt = route(300)
    vo = drifting_vo(gt, yaw_drift_rad=0.0005)  # extrapolating over the burst stays good
    clean_m, _, _ = _ape_with_burst(None, gt, vo)
    start_m, n_start, start_share = _ape_with_burst("start", gt, vo)
    middle_m, n_middle, middle_share = _ape_with_burst("middle", gt, vo)
    assert clean_m < 1.0
    assert start_m <= 2.0 * clean_m and n_start == 1  # the first alignment is undone
    assert 0.65 < start_share < 0.75
    assert middle_m <= 2.0 * clean_m and n_middle == 0 and middle_share == 1.0


def test_the_gate_opened_by_growing_uncertainty_does_not_let_a_refused_shift_in():
    """A first alignment made by a burst: the right priors are refused, and after ~60
    keyframes this VO's predicted scale uncertainty (0.03 per keyframe) would let them in
    one by one, bending the chain (32 m APE before); they must win a relocalization."""
    gt = route(300)
    vo = drifting_vo(gt, yaw_drift_rad=0.0005)
    start_m, n_start, _ = _ape_with_burst("start", gt, vo, every=1, scale_drift_sigma=0.03)
    assert start_m < 1.0 and n_start == 1  # clean: 0.28 m


def test_loss_of_tracking_starts_a_new_segment():
    """A second VO segment, in its own frame and scale, aligns on its own; the first keeps
    its alignment."""
    gt = route(200)
    vo_a = drifting_vo(Trajectory(gt.t_sec[:100], gt.T_world_cam[:100]))
    vo_b = drifting_vo(Trajectory(gt.t_sec[100:], gt.T_world_cam[100:]), seed=4)
    T_vo_cam = np.concatenate([vo_a.T_world_cam, vo_b.T_world_cam])
    T_vo_cam[100:, :3, 3] *= 3.0  # another scale
    priors = noisy_priors(gt)
    by_kf = {
        int(t): (p, s) for t, p, s in zip(priors.t_sec, priors.position_world_m, priors.sigma_m)
    }
    backend = get_backend(BackendConfig())
    for i in range(200):
        backend.add_keyframe(i, float(gt.t_sec[i]), int(i >= 100), T_vo_cam=T_vo_cam[i])
        if i in by_kf:
            backend.add_prior(i, *by_kf[i])
        backend.update()
    assert not backend.same_alignment(99, 100) and backend.same_alignment(100, 199)
    assert backend.stats.n_relocalizations == 0
    for k in (90, 199):
        assert np.linalg.norm(backend.pose(k)[:3, 3] - gt.positions_xyz[k]) < 3.0


def test_recovers_from_failed_update(monkeypatch):
    gt = route(120)
    vo, priors = drifting_vo(gt), noisy_priors(gt)
    backend = get_backend(BackendConfig())
    _feed(backend, vo, priors, 0, 100)
    update, calls = gtsam.ISAM2.update, []

    def fails_once(self, *args):  # iSAM2 throws like this on an indeterminate system
        calls.append(1)
        if len(calls) == 1:
            raise RuntimeError("Indeterminate linear system detected while working near variable")
        return update(self, *args)

    monkeypatch.setattr(gtsam.ISAM2, "update", fails_once)
    _feed(backend, vo, priors, 100, 120)
    assert backend.stats.n_recoveries == 1
    assert np.linalg.norm(backend.pose(119)[:3, 3] - gt.positions_xyz[119]) < 3.0


def test_input_errors():
    backend = get_backend(BackendConfig())
    backend.add_keyframe(0, 0.0, 0)
    with pytest.raises(ValueError, match="twice"):
        backend.add_keyframe(0, 0.0, 0)
    with pytest.raises(ValueError, match="T_vo_cam or T_prev_cur"):
        backend.add_keyframe(1, 1.0, 0)
    with pytest.raises(ValueError, match="unknown keyframe"):
        backend.add_prior(5, np.zeros(3), 1.0)
    with pytest.raises(ValueError, match="positive"):
        backend.add_prior(0, np.zeros(3), 0.0)


def test_predictions_widen_with_the_distance_since_the_last_confirming_prior():
    """Priors stop for 60 keyframes while the VO's heading drifts (0.46 deg per keyframe):
    with ``drift_growth_per_m`` the prediction's variance grows by its square times the
    distance travelled since, so the priors after the gap pass the gate and pull the
    estimate back; without it they are all refused and the estimate follows the VO."""
    gt = route(200)
    vo = drifting_vo(gt, yaw_drift_rad=0.008)
    priors = noisy_priors(gt, every=2)
    keep = (priors.t_sec < 60) | (priors.t_sec >= 120)
    priors.t_sec, priors.position_world_m, priors.sigma_m = (
        a[keep] for a in (priors.t_sec, priors.position_world_m, priors.sigma_m)
    )
    growth = 0.5
    backends = [get_backend(BackendConfig(drift_growth_per_m=g)) for g in (0.0, growth)]
    for backend in backends:
        _feed(backend, vo, priors, 0, 119)
    travelled_m = np.linalg.norm(backends[1].pose(118)[:3, 3] - backends[1].pose(58)[:3, 3])
    extra_m2 = np.diff([b.predicted_position(118).cov_world_m2[0, 0] for b in backends])[0]
    assert travelled_m > 40.0
    assert extra_m2 == pytest.approx((growth * travelled_m) ** 2, rel=1e-3)
    err_m = []
    for backend in backends:
        _feed(backend, vo, priors, 119, 200)
        err_m.append(np.linalg.norm(backend.pose(199)[:3, 3] - gt.positions_xyz[199]))
    assert backends[0].stats.n_priors_gated_out >= 30 and err_m[0] > 20.0
    assert backends[1].stats.n_priors_gated_out == 0 and err_m[1] < 3.0
