"""``SegmentAligner``: when a segment aligns to the map and when it relocalizes (no graph)."""

from __future__ import annotations

import numpy as np
import pytest
from test_backend_fuse import VO_SCALE, drifting_vo, noisy_priors, route

from i3dslam.backend import BackendConfig, BackendStats
from i3dslam.backend.aligner import SegmentAligner


def _aligner(n: int, **config) -> tuple[SegmentAligner, object, object]:
    """An aligner holding ``n`` keyframes of one VO segment of a drifting VO of ``route``."""
    gt = route(n)
    vo = drifting_vo(gt)
    aligner = SegmentAligner(BackendConfig(**config), False, BackendStats())
    for i in range(n):
        aligner.add_keyframe(i, float(i), 0, vo.T_world_cam[i], None, lambda T: np.eye(6))
    return aligner, gt, vo


def _buffer(aligner: SegmentAligner, priors, stop: int) -> None:
    for t, p, s in zip(priors.t_sec, priors.position_world_m, priors.sigma_m):
        if t < stop:
            assert not aligner.buffer_prior((int(t), p, float(s)))  # unaligned: buffered


def test_segment_aligns_once_priors_pin_the_scale():
    aligner, gt, _ = _aligner(60)
    priors = noisy_priors(gt, outlier_share=0.2)
    _buffer(aligner, priors, 6)  # 2 priors: too few to try
    assert aligner.alignments_due() == []
    _buffer(aligner, noisy_priors(gt, outlier_share=0.2, seed=3), 60)
    ((segment, decision),) = aligner.alignments_due()
    assert segment is aligner.segments[0] and segment.buffered == []
    assert decision.alignment.scale == pytest.approx(1.0 / VO_SCALE, rel=0.1)
    inliers = [p for p, ok in zip(decision.priors, decision.inlier_mask) if ok]
    assert 0 < len(inliers) < len(decision.priors)  # the outliers are out
    assert decision.start == min(kf_id for kf_id, _, _ in inliers)
    for kf_id, p_world, _ in inliers:  # inliers agree with the alignment
        p_vo = aligner.keyframes[kf_id].T_vo_cam[:3, 3]
        assert np.linalg.norm(decision.alignment.apply(p_vo[None])[0] - p_world) < 5.0


def test_buffer_keeps_the_latest_alignment_window():
    aligner, gt, _ = _aligner(60, alignment_window=5)
    _buffer(aligner, noisy_priors(gt, every=1), 20)
    assert len(aligner.segments[0].buffered) == 5
    assert [p[0] for p in aligner.segments[0].buffered] == [15, 16, 17, 18, 19]
    assert aligner.stats.n_priors_unused == 15


def _wrongly_aligned(accepted_kf_ids: list[int]):
    """80 keyframes, aligned (as far as the aligner knows), whose gated-out priors (every
    2nd keyframe, at the true positions) are its challengers."""
    aligner, gt, vo = _aligner(80)
    segment = aligner.segments[0]
    segment.aligned = True
    priors = noisy_priors(gt, every=2)
    segment.challengers = [
        (int(t), p, float(s))
        for t, p, s in zip(priors.t_sec, priors.position_world_m, priors.sigma_m)
    ]
    segment.accepted_kf_ids = accepted_kf_ids
    return aligner, gt, vo


def test_challengers_that_agree_far_away_cut_the_segment():
    aligner, gt, vo = _wrongly_aligned([70, 72])
    assert aligner.try_relocalize(0, lambda kf_ids: gt.positions_xyz[kf_ids] + [40.0, 0, 0])
    assert aligner.stats.n_relocalizations == 1 and aligner.segments[0].challengers == []
    new = aligner.segments[1]
    assert new.vo_segment_id == 0 and new.pending_alignment is not None
    kf, prev = aligner.add_keyframe(80, 80.0, 0, None, np.eye(4), lambda T: np.eye(6))
    assert kf.segment_id == 1 and prev is None  # the next keyframe starts the new part
    np.testing.assert_allclose(kf.T_vo_cam, vo.T_world_cam[79])  # same VO chain


@pytest.mark.parametrize(("offset_m", "accepted"), [(2.0, []), (40.0, list(range(80)))])
def test_challengers_near_the_estimate_or_outvoted_do_not_cut(offset_m, accepted):
    aligner, gt, _ = _wrongly_aligned(accepted)
    assert not aligner.try_relocalize(
        0, lambda kf_ids: gt.positions_xyz[kf_ids] + [offset_m, 0.0, 0.0]
    )
    assert aligner.stats.n_relocalizations == 0 and len(aligner.segments) == 1


def test_keyframe_input_errors_and_time_lookup():
    aligner, _, _ = _aligner(3)
    with pytest.raises(ValueError, match="twice"):
        aligner.add_keyframe(0, 0.0, 0, np.eye(4), None, lambda T: np.eye(6))
    with pytest.raises(ValueError, match="T_vo_cam or T_prev_cur"):
        aligner.add_keyframe(5, 5.0, 0, None, None, lambda T: np.eye(6))
    assert aligner.latest_at(-1.0) is None and aligner.latest_at(1.5) == 1
