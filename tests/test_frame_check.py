import numpy as np
import pytest
from box_world import H, W, box_world, render, walk

from i3dslam.vo.config import VOConfig
from i3dslam.vo.frame_check import FrameCheck
from i3dslam.vo.results import TrackingStatus
from i3dslam.vo.visual_odometry import get_visual_odometry


def _frames(n, seed=0):
    rng = np.random.default_rng(seed)
    return [rng.integers(30, 220, (32, 64, 3), dtype=np.uint8) for _ in range(n)]


def test_repeated_black_and_mistimed_frames_are_found_and_counted():
    frames = _frames(6)
    check = FrameCheck()
    stream = [
        (frames[0], 0.0),
        (frames[1], 0.1),
        (frames[1].copy(), 0.2),
        (frames[1], 0.3),
        (np.zeros_like(frames[0]), 0.4),
        (frames[2], 0.4),
        (frames[3], 0.6),
    ]
    reasons = [check.check(img, t, i) for i, (img, t) in enumerate(stream)]
    assert reasons[0] is None and reasons[1] is None and reasons[6] is None
    assert "frozen" in reasons[2] and "frozen" in reasons[3]
    assert "black" in reasons[4] and "timestamp" in reasons[5]
    assert check.summary() == {"frozen": 2, "black": 1, "timestamp": 1}


def test_a_still_camera_with_sensor_noise_and_a_dark_night_frame_are_not_faults():
    rng = np.random.default_rng(1)
    still = rng.integers(30, 220, (128, 256), dtype=np.uint8).astype(np.float64)
    check = FrameCheck()
    for i in range(5):  # the same view, new sensor noise (sigma 2 grey levels) every frame
        noisy = np.clip(still + rng.normal(0, 2.0, still.shape), 0, 255).astype(np.uint8)
        assert check.check(noisy, 0.1 * i, i) is None
    night = rng.integers(20, 80, (128, 256), dtype=np.uint8)
    assert check.check(night, 1.0, 5) is None
    assert sum(check.summary().values()) == 0


def test_warns_once_when_a_run_of_faults_starts_and_once_with_its_count(caplog):
    frames = _frames(2)
    check = FrameCheck()
    for i, img in enumerate([frames[0]] * 5 + [frames[1]]):
        check.check(img, 0.1 * i, i)
    messages = [r.getMessage() for r in caplog.records]
    assert len(messages) == 2 and "frames 1-4: 4 frozen frames skipped" in messages[1]


@pytest.fixture(scope="module")
def frozen_walk():
    """A rendered walk whose camera freezes at frame 10 for 30 frames, then resumes."""
    scene = box_world()
    T_world_cam = walk(44)
    images = [render(scene, T) for T in T_world_cam]
    return images[:11] + [images[10]] * 30 + images[41:], T_world_cam


def test_a_frame_repeated_30_times_gets_no_pose_and_keeps_the_map(frozen_walk):
    images, _ = frozen_walk
    vo = get_visual_odometry(VOConfig(), W, H)
    results = [vo.track(img, 0.1 * k) for k, img in enumerate(images)]
    frozen = [r for r in results[11:41]]
    assert all(r.status is TrackingStatus.SKIPPED and r.T_vo_cam is None for r in frozen)
    assert results[10].status is TrackingStatus.TRACKING
    assert vo.frame_check.summary()["frozen"] == 30
    t_tracked = np.concatenate([vo.trajectory(s).t_sec for s in range(vo.segment_id + 1)])
    assert not np.any((t_tracked > 1.05) & (t_tracked < 4.05))  # no pose while frozen
    assert vo.segment_id == 0 or results[41].status is not TrackingStatus.SKIPPED
