"""Keyframe insertion's window bundle adjustment: older keyframes that observe the window's
points join as fixed cameras and tie the window to the structure (and scale) they saw."""

import json
from dataclasses import replace

import numpy as np
import pytest

from i3dslam.errors import DataError
from i3dslam.geometry import invert_pose, make_pose, transform_points
from i3dslam.vo.config import KeyframeConfig, RefineConfig
from i3dslam.vo.features import Features
from i3dslam.vo.keyframes import KeyframeInserter, ground_mode, level_keyframes
from i3dslam.vo.local_map import LocalMap, MapKeyframe
from i3dslam.vo.results import Keyframe, read_vo_keyframes, write_vo_results


def toy_map(n_kf=8, n_points=400, seed=0):
    """A map whose keyframes (1 m apart along x) all observe every point exactly."""
    rng = np.random.default_rng(seed)
    points = rng.uniform([-20, -20, -3], [28, 20, 8], (n_points, 3))
    return observed_map(np.arange(n_kf)[:, None] * [1.0, 0.0, 0.0], points)


def observed_map(centres_vo, points):
    """Upright keyframes at ``centres_vo`` ``[K, 3]`` (VO frame = camera frame, y down)
    that all observe every one of ``points`` ``[N, 3]`` exactly."""
    n_points = len(points)
    T_cam_vo = [invert_pose(make_pose(np.eye(3), c)) for c in centres_vo]
    local_map, reports = LocalMap(), []
    ids = local_map.add_points(points, np.zeros((n_points, 32), np.uint8))
    for k, T in enumerate(T_cam_vo):
        p_cam = transform_points(T, points)
        bearings = p_cam / np.linalg.norm(p_cam, axis=1, keepdims=True)
        features = Features(np.zeros((n_points, 2)), bearings, np.zeros((n_points, 32), np.uint8))
        local_map.add_keyframe(MapKeyframe(k, 10 * k, float(k), T.copy(), features, ids.copy()))
        reports.append(Keyframe(k, 10 * k, float(k), 0, invert_pose(T), n_points, k == 0))
    return local_map, reports, np.array(T_cam_vo), points


def inserter(window, n_fixed, covisible):
    refine = RefineConfig(window=window, n_fixed=n_fixed, covisible=covisible, iterations=8)
    return KeyframeInserter(KeyframeConfig(), refine, np.radians(1.0), np.radians(0.5))


@pytest.mark.parametrize("covisible", [0, 5])
def test_window_ba_recovers_perturbed_keyframes_and_keeps_older_ones_fixed(covisible):
    local_map, reports, T_true, points = toy_map()
    rng = np.random.default_rng(1)
    for kf in local_map.keyframes[-2:]:  # the free part of a window of 4 with 2 fixed
        kf.T_cam_vo[:3, 3] += rng.normal(0, 0.05, 3)
    local_map.positions_vo[: len(points)] += rng.normal(0, 0.05, points.shape)
    inserter(window=4, n_fixed=2, covisible=covisible).refine(local_map, reports)
    T = np.array([kf.T_cam_vo for kf in local_map.keyframes])
    assert np.abs(T - T_true).max() < 1e-5
    assert np.abs(local_map.positions_vo[: len(points)] - points).max() < 1e-3
    assert reports[-1].T_prev_cur is not None and reports[-1].cov_prev_cur.shape == (6, 6)


def test_older_observers_hold_the_scale_that_the_window_alone_cannot():
    """With one fixed window keyframe the window's scale is free; the older keyframes'
    observations of the same points pin it to theirs."""
    local_map, reports, T_true, points = toy_map()
    for kf in local_map.keyframes[-3:]:  # the free window keyframes 5 % off in scale
        kf.T_cam_vo[:3, 3] *= 0.95
    inserter(window=4, n_fixed=1, covisible=4).refine(local_map, reports)
    T = np.array([kf.T_cam_vo for kf in local_map.keyframes])
    assert np.abs(T - T_true).max() < 1e-4


def test_outlier_observations_of_older_keyframes_are_detached():
    local_map, reports, _, points = toy_map()
    old = local_map.keyframes[1]
    b = old.features.bearings
    b[:5] = -b[:5]  # five observations pointing the wrong way
    inserter(window=4, n_fixed=2, covisible=4).refine(local_map, reports)
    assert (old.point_ids[:5] == -1).all() and (old.point_ids[5:] >= 0).all()


def test_two_view_points_stay_out_of_the_ba_and_observation_counts_follow():
    """Points seen by only two keyframes are left as triangulated (min_point_observations
    3); detached outlier observations lower the points' observation counts."""
    local_map, reports, T_true, points = toy_map()
    local_map.n_obs[: len(points)] = len(local_map.keyframes)
    young = np.arange(20)
    for kf in local_map.keyframes[:-2]:
        kf.point_ids[young] = -1
    local_map.n_obs[young] = 2
    local_map.positions_vo[young] += 0.1
    before = local_map.positions_vo[young].copy()
    local_map.keyframes[-3].features.bearings[30:35] *= -1  # five outlier observations
    inserter(window=4, n_fixed=2, covisible=4).refine(local_map, reports)
    assert np.array_equal(local_map.positions_vo[young], before)
    assert (local_map.n_obs[30:35] == len(local_map.keyframes) - 1).all()
    assert (local_map.n_obs[35 : len(points)] == len(local_map.keyframes)).all()


def test_ground_mode_finds_the_ground_between_low_objects_and_noisy_depths():
    """Heights of 'ground' points (camera 1.6 above the ground): 50 % true ground (noise
    2 %, as at 1024x512), 30 % on benches, hedges and wall feet 0.2-0.8 m above it, 20 %
    badly triangulated ones spread 30 % either way (as at 256x128, where the old
    lowest-layer estimate followed the tail below the ground). The median misses the
    ground; the mode lands on it, with and without the noisy tail."""
    rng = np.random.default_rng(3)
    ground = 1.6 * (1 + 0.02 * rng.standard_normal(500))
    objects = 1.6 - rng.uniform(0.2, 0.8, 300)
    noisy = 1.6 * np.exp(0.3 * rng.standard_normal(200))
    heights = np.r_[ground, objects, noisy]
    assert abs(np.median(heights) - 1.6) > 0.01 * 1.6
    assert ground_mode(heights) == pytest.approx(1.6, rel=0.01)
    assert ground_mode(np.r_[ground, objects]) == pytest.approx(1.6, rel=0.01)
    assert ground_mode(3.7 * heights) == pytest.approx(3.7 * 1.6, rel=0.01)  # scale-free


def test_level_keyframes_flags_a_flight_of_stairs_in_any_frame_and_scale():
    """Keyframes 0.35 m apart: 10 on a floor, 10 up a flight (rise 0.175 per 0.28 tread, a
    slope of 0.625), 10 on the next floor. In a rotated, scaled VO frame the flight and the
    keyframes within ``span`` of it are not level, the floors are; a 5 % hill is level
    at 0.1."""
    x = 0.35 * np.arange(30)
    z = np.clip(x - x[9], 0.0, x[19] - x[9]) * 0.625
    centres = np.stack([x, 0.02 * np.sin(x), z], axis=1)
    R, _ = np.linalg.qr(np.random.default_rng(1).standard_normal((3, 3)))
    level = level_keyframes(3.7 * centres @ R.T, R @ [0.0, 0.0, 1.0], 0.1, 2)
    assert level[:8].all() and level[22:].all()
    assert not level[10:20].any()
    hill = np.stack([x, 0 * x, 0.05 * x], axis=1)
    assert level_keyframes(hill, np.array([0.0, 0.0, 1.0]), 0.1, 2).all()


@pytest.mark.parametrize("slope", [0.0, 0.6])
def test_keyframes_report_the_camera_height_on_level_ground_only(slope):
    """A camera 1.6 above the ground, 16 keyframes 0.5 apart, seeing walls and the ground
    under its path: on a level path every keyframe of the window reports the segment's
    height in VO units (1.6 here: the VO frame is metric); climbing a slope of 0.6 (stairs)
    none does, and the height term never starts."""
    rng = np.random.default_rng(4)
    x = 0.5 * np.arange(16)
    centres = np.stack([x, -slope * x, 0 * x], axis=1)  # up is -y
    gx, gz = rng.uniform(-4, 12, 600), rng.uniform(-5, 5, 600)
    ground = np.stack([gx, 1.6 - slope * gx, gz], axis=1)
    walls = rng.uniform([-10, -6, 8], [18, 1.5, 12], (300, 3))  # both sides, 8-12 away
    walls[:, 2] *= rng.choice([-1, 1], 300)
    local_map, reports, _, _ = observed_map(centres, np.r_[ground, walls])
    refine = RefineConfig(window=20, covisible=0)
    KeyframeInserter(KeyframeConfig(), refine, np.radians(1.0), np.radians(0.5)).refine(
        local_map, reports
    )
    heights = [kf.camera_height_vo for kf in reports]
    if slope == 0.0:
        assert local_map.ground_height == pytest.approx(1.6, rel=0.01)
        assert heights == pytest.approx([1.6] * len(reports), rel=0.01)
    else:
        assert local_map.ground_height is None and heights == [None] * len(reports)
    off = KeyframeInserter(
        KeyframeConfig(), RefineConfig(window=20, ground_height_sigma=None), 0.02, 0.01
    )
    off.refine(local_map, reports)
    assert [kf.camera_height_vo for kf in reports] == [None] * len(reports)


def test_keyframes_round_trip_through_vo_keyframes_json_and_old_files_still_read(tmp_path):
    local_map, reports, _, _ = toy_map()
    inserter(window=4, n_fixed=2, covisible=0).refine(local_map, reports)
    reports[3] = replace(reports[3], camera_height_vo=0.8)
    write_vo_results(tmp_path, reports)
    back = read_vo_keyframes(tmp_path)
    assert [kf.camera_height_vo for kf in back] == [None, None, None, 0.8, *[None] * 4]
    for a, b in zip(reports, back):
        assert np.array_equal(a.T_vo_cam, b.T_vo_cam) and a.kf_id == b.kf_id
        assert (a.cov_prev_cur is None) == (b.cov_prev_cur is None)
    assert np.array_equal(back[-1].cov_prev_cur, reports[-1].cov_prev_cur)
    path = tmp_path / "vo_keyframes.json"
    payload = json.loads(path.read_text())
    for row in payload["keyframes"]:
        del row["camera_height_vo"]  # written before the field existed
    path.write_text(json.dumps(payload))
    assert [kf.camera_height_vo for kf in read_vo_keyframes(tmp_path)] == [None] * 8
    payload["keyframes"][2]["T_vo_cam"] = [1.0, 2.0]
    path.write_text(json.dumps(payload))
    with pytest.raises(DataError, match="vo_keyframes.json: malformed VO keyframes"):
        read_vo_keyframes(tmp_path)
