"""``SegmentAligner``: when a segment aligns to the map (no graph)."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import VO_SCALE, aligner_on_route, noisy_priors

from i3dslam.backend.aligner import SegmentAligner


def _buffer(aligner: SegmentAligner, priors, stop: int) -> None:
    for t, p, s in zip(priors.t_sec, priors.position_world_m, priors.sigma_m):
        if t < stop:
            assert not aligner.buffer_prior((int(t), p, float(s)))  # unaligned: buffered


def test_segment_aligns_once_priors_pin_the_scale():
    aligner, gt, _ = aligner_on_route(60)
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
    aligner, gt, _ = aligner_on_route(60, alignment_window=5)
    _buffer(aligner, noisy_priors(gt, every=1), 20)
    assert len(aligner.segments[0].buffered) == 5
    assert [p[0] for p in aligner.segments[0].buffered] == [15, 16, 17, 18, 19]
    assert aligner.stats.n_priors_unused == 15


def test_keyframe_input_errors_and_time_lookup():
    aligner, _, _ = aligner_on_route(3)
    with pytest.raises(ValueError, match="twice"):
        aligner.add_keyframe(0, 0.0, 0, np.eye(4), None, lambda T: np.eye(6))
    with pytest.raises(ValueError, match="T_vo_cam or T_prev_cur"):
        aligner.add_keyframe(5, 5.0, 0, None, None, lambda T: np.eye(6))
    assert aligner.latest_at(-1.0) is None and aligner.latest_at(1.5) == 1
