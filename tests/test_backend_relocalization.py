"""``Relocalizer``: when a segment leaves its alignment and how it is re-placed (no graph)."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import VO_SCALE, aligner_on_route, noisy_priors

from i3dslam.backend.consensus import grow_consensus, local_offsets
from i3dslam.backend.relocalization import Relocalizer


def _aligned_with_history(burst_share: float = 0.0, first: int = 0):
    """80 keyframes, aligned (as far as the aligner knows), whose history holds a prior on
    every 2nd keyframe at the true position, ``burst_share`` of them from the ``first``-th
    on shifted 50 m together (a consistent burst)."""
    aligner, gt, _ = aligner_on_route(80)
    segment = aligner.segments[0]
    segment.aligned = True
    for kf in aligner.keyframes.values():
        kf.in_graph = True
    priors = noisy_priors(gt, every=2)
    n_burst = int(burst_share * len(priors.t_sec))
    priors.position_world_m[first : first + n_burst, :2] += [50.0, 0.0]
    segment.history = [
        (int(t), p, float(s))
        for t, p, s in zip(priors.t_sec, priors.position_world_m, priors.sigma_m)
    ]
    return aligner, Relocalizer(aligner), gt


def test_a_rejected_majority_re_aligns_the_whole_segment():
    aligner, reloc, gt = _aligned_with_history(burst_share=0.3)  # estimate follows the burst
    alignment = reloc.try_relocalize(0, lambda kf_ids: gt.positions_xyz[kf_ids] + [50.0, 0, 0])
    assert alignment is not None and aligner.stats.n_relocalizations == 1
    assert alignment.scale == pytest.approx(1.0 / VO_SCALE, rel=0.1)
    poses, priors = reloc.realignment(0, alignment)
    assert sorted(poses) == list(range(80)) and len(aligner.segments) == 1  # no cut
    err_m = np.array([np.linalg.norm(poses[k][:3, 3] - gt.positions_xyz[k]) for k in poses])
    assert err_m[24:].max() < 3.0 and err_m.max() < 8.0  # the burst's part: VO extrapolated
    assert len(priors) == 28 and all(k >= 24 for k, _, _ in priors)  # the burst is left out
    assert aligner.unsupported == set(range(24))  # before the first prior that backs it


@pytest.mark.parametrize("first", [0, 14])
def test_a_consistent_burst_loses_against_the_history(first):
    """30 % of the priors, at the start or in the middle, agree on a pose 50 m away: the
    70 % that agree with the estimate outvote them."""
    aligner, reloc, gt = _aligned_with_history(burst_share=0.3, first=first)
    assert reloc.try_relocalize(0, lambda kf_ids: gt.positions_xyz[kf_ids]) is None
    assert aligner.stats.n_relocalizations == 0


def test_a_rejected_consensus_near_the_estimate_does_not_re_align():
    aligner, reloc, gt = _aligned_with_history()
    assert reloc.try_relocalize(0, lambda kf_ids: gt.positions_xyz[kf_ids] + [6.0, 0, 0]) is None


def test_consensus_follows_the_drift_but_not_a_jump():
    """Residuals that drift 0.5 m per prior (beyond the 4 m tolerance after 8) stay in the
    consensus; priors 40 m off (another alignment) and random ones do not."""
    rng = np.random.default_rng(0)
    n = 60
    residual_m = np.zeros((n, 3))
    residual_m[:, 0] = 0.5 * (np.arange(n) - 20) + rng.normal(0.0, 0.3, n)
    other = np.zeros(n, dtype=bool)
    other[[5, 30, 31, 32, 50]] = True
    residual_m[other] += [0.0, 40.0, 0.0]
    limit_m = np.full(n, 4.0)
    core = np.linalg.norm(residual_m, axis=1) < limit_m
    assert 0 < core.sum() < 20
    member = grow_consensus(np.arange(n), residual_m, limit_m, core, window=10)
    np.testing.assert_array_equal(member, ~other)
    offsets_m = local_offsets(np.array([0, 59]), np.flatnonzero(member), residual_m[member], 10)
    assert abs(offsets_m[0, 0] - (-7.5)) < 1.5 and abs(offsets_m[1, 0] - 17.0) < 1.5


def test_a_refused_shift_is_held_back_when_the_gate_opens():
    """Priors refused 50 m away: a later one demanding the same shift (give or take drift)
    is a relocalization's to decide; one near the estimate or elsewhere is not, and only a
    prior accepted near the estimate ends the refused run."""
    aligner, gt, _ = aligner_on_route(40)
    reloc = Relocalizer(aligner)
    segment = aligner.segments[0]
    centers_now_m = lambda kf_ids: gt.positions_xyz[kf_ids]  # noqa: E731
    shift_m = np.array([50.0, 0.0, 0.0])
    for k in range(5):
        reloc.refuse(segment, (k, gt.positions_xyz[k] + shift_m, 1.0))
    held = (20, gt.positions_xyz[20] + [44.0, 8.0, 0.0], 1.0)  # the same shift, drifted
    assert reloc.demands_refused_shift(segment, held, centers_now_m)
    for p_world in (gt.positions_xyz[20] + [4.0, 0, 0], gt.positions_xyz[20] - shift_m):
        assert not reloc.demands_refused_shift(segment, (20, p_world, 1.0), centers_now_m)
    for k in range(5, 20):  # the run keeps the latest relocalize_drift_window (10)
        reloc.refuse(segment, (k, gt.positions_xyz[k] + shift_m, 1.0))
    assert [p[0] for p in segment.refused_run] == list(range(10, 20))
    reloc.accept(segment, held, centers_now_m)  # accepted far away: the run stays
    assert len(segment.refused_run) == 10
    reloc.accept(segment, (21, gt.positions_xyz[21], 1.0), centers_now_m)
    assert segment.refused_run == []
    assert not reloc.demands_refused_shift(segment, held, centers_now_m)  # too few now


def test_consensus_does_not_join_two_stretches_a_rigid_fit_crosses():
    """A wrong rigid alignment whose residual passes zero in two stretches 40 m apart (its
    drift-like slope would carry a straight line from one to the other across 30 priors):
    the consensus keeps one of them."""
    n = 120
    position = np.arange(n)
    residual_m = np.zeros((n, 3))
    residual_m[:, 0] = 0.5 * (position - 20.0) - 40.0 * (position >= 60)
    limit_m = np.full(n, 4.0)
    core = np.linalg.norm(residual_m, axis=1) < limit_m
    assert core[:60].any() and core[60:].any()
    member = grow_consensus(position, residual_m, limit_m, core, window=10)
    assert member[:60].all() and not member[60:].any()


@pytest.mark.parametrize("min_priors, re_aligned", [(6, False), (4, True)])
def test_a_wrong_first_fix_yields_to_as_many_right_priors_as_relocalize_min_priors(
    min_priors, re_aligned
):
    """Aligned 40 m off by 3 priors; then 4 right ones (together 4 : 3 > 1.25 : 1) undo it
    once ``relocalize_min_priors`` is 4, not while it is 6."""
    aligner, gt, _ = aligner_on_route(40, relocalize_min_priors=min_priors)
    segment = aligner.segments[0]
    segment.aligned = True
    for kf in aligner.keyframes.values():
        kf.in_graph = True
    wrong = [(k, gt.positions_xyz[k] + [40.0, 0.0, 0.0], 1.0) for k in (0, 4, 8)]
    right = [(k, gt.positions_xyz[k].copy(), 1.0) for k in (12, 18, 24, 30)]
    segment.history = wrong + right
    segment.n_agreeing = 3
    reloc = Relocalizer(aligner)
    alignment = reloc.try_relocalize(0, lambda kf_ids: gt.positions_xyz[kf_ids] + [40.0, 0, 0])
    assert (alignment is not None) == re_aligned
    if re_aligned:
        poses, priors = reloc.realignment(0, alignment)
        assert {k for k, _, _ in priors} == {12, 18, 24, 30}
        assert np.linalg.norm(poses[30][:3, 3] - gt.positions_xyz[30]) < 3.0
