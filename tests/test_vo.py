"""VisualOdometry end to end on a tiny rendered box world: tracking, loss, re-initialization."""

import numpy as np
import pytest
from box_world import H, W, box_world, render, walk

from i3dslam.geometry import (
    Trajectory,
)
from i3dslam.vo.config import VOConfig
from i3dslam.vo.results import TrackingStatus, write_vo_results
from i3dslam.vo.visual_odometry import get_visual_odometry


@pytest.fixture(scope="module")
def sequence():
    scene = box_world()
    T_world_cam = walk(24)
    return [render(scene, T) for T in T_world_cam], T_world_cam


def small_config():
    # The defaults, adapted to 384 px wide frames by get_visual_odometry.
    return VOConfig()


def test_tracks_a_rendered_walk_with_bounded_error(sequence, tmp_path):
    images, T_world_cam = sequence
    vo = get_visual_odometry(small_config(), W, H)
    results = [vo.track(img, 0.1 * k) for k, img in enumerate(images)]
    assert results[-1].status is TrackingStatus.TRACKING
    assert all(r.segment_id == 0 for r in results if r.status is TrackingStatus.TRACKING)
    est = vo.trajectory(0).to_evo()
    from evo.core import sync

    ref, est = sync.associate_trajectories(
        Trajectory(0.1 * np.arange(24), T_world_cam).to_evo(), est
    )
    est.align(ref, correct_scale=True)
    err = np.linalg.norm(est.positions_xyz - ref.positions_xyz, axis=1)
    assert len(err) >= 18 and err.max() < 0.05 * ref.path_length
    kfs = vo.keyframes
    assert kfs[0].new_segment and kfs[1].T_prev_cur is not None
    assert kfs[-1].cov_prev_cur.shape == (6, 6)
    write_vo_results(tmp_path, kfs)
    assert len((tmp_path / "vo.tum").read_text().splitlines()) == len(kfs)


def test_black_frames_are_skipped_and_blank_ones_lose_tracking(sequence):
    images, _ = sequence
    black, white = np.zeros_like(images[0]), np.full_like(images[0], 200)
    frames = images[:10] + [black] * 3 + images[12:16] + [white] + images[17:]
    vo = get_visual_odometry(small_config(), W, H)
    results = [vo.track(img, 0.1 * k) for k, img in enumerate(frames)]
    skipped = [r for r in results if r.status is TrackingStatus.SKIPPED]
    assert [r.frame_index for r in skipped] == [10, 11, 12]
    assert all(r.T_vo_cam is None and "black" in r.lost_reason for r in skipped)
    lost = [r for r in results if r.status is TrackingStatus.LOST]
    assert [r.frame_index for r in lost] == [17] and "blank" in lost[0].lost_reason
    assert results[-1].status is TrackingStatus.TRACKING and results[-1].segment_id == 1
    assert [k.segment_id for k in vo.keyframes if k.new_segment] == [0, 1]
    assert vo.frame_check.summary()["black"] == 3
