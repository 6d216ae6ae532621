"""Range re-ranking: yaw NCC against brute force, shift recovery on real map projections,
sub-column yaw to half a degree, re-ordering of candidates, and the database round trip of
the range images."""

from __future__ import annotations

import numpy as np
import pytest

from i3dslam.dataset import Dataset
from i3dslam.geometry import wrap_angle_rad, yaw_of_R_world_cam
from i3dslam.loc.config import YawConfig
from i3dslam.loc.database import MapDatabase, Retrieval
from i3dslam.loc.inputs import range_input
from i3dslam.loc.map_keyframes import map_keyframe_poses
from i3dslam.loc.rerank import refine_yaw, rerank, yaw_ncc
from i3dslam.loc.retriever import prior_yaw, prior_yaws
from i3dslam.projection import MapProjector


def brute_force_ncc(q, c):
    """NCC of q with np.roll(c, s, axis=1) for every shift s -> [W]."""
    out = []
    for s in range(q.shape[1]):
        a, b = q.ravel(), np.roll(c, s, axis=1).ravel()
        out.append(np.corrcoef(a, b)[0, 1])
    return np.array(out)


def test_yaw_ncc_matches_brute_force_and_finds_the_shift():
    rng = np.random.default_rng(0)
    q = rng.random((8, 16))
    cands = np.stack([np.roll(q, -5, axis=1), rng.random((8, 16)), np.roll(q, 3, axis=1)])
    ncc, shift = yaw_ncc(q, cands)
    for k in range(3):
        expected = brute_force_ncc(q, cands[k])
        assert ncc[k] == pytest.approx(expected.max(), abs=1e-9)
        assert shift[k] == expected.argmax()
    assert ncc[0] == pytest.approx(1.0) and shift[0] == 5
    assert ncc[2] == pytest.approx(1.0) and shift[2] == 16 - 3
    assert ncc[1] < 0.9


def test_yaw_ncc_of_blank_images_is_zero_not_nan():
    ncc, _ = yaw_ncc(np.zeros((4, 8)), np.ones((2, 4, 8)))
    assert np.array_equal(ncc, [0.0, 0.0])
    with pytest.raises(ValueError, match="range_candidates"):
        yaw_ncc(np.zeros((4, 8)), np.zeros((2, 4, 9)))


def test_yaw_rotated_map_projection_is_a_column_shift(tiny_campus):
    """A keyframe turned 90 degrees about the vertical sees the same ranges W/4 columns on."""
    dataset = Dataset.open(tiny_campus)
    T = map_keyframe_poses(dataset.lidar_poses, 1.0)[3]
    projector = MapProjector(dataset.map_points())
    c, s = np.cos(np.pi / 2), np.sin(np.pi / 2)
    T_turned = T.copy()
    T_turned[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ T[:3, :3]
    ranges = [range_input(projector.project(t, 30.0, 64, 64))[0] for t in (T, T_turned)]
    ncc, shift = yaw_ncc(ranges[0], ranges[1][None])
    assert ncc[0] > 0.95
    assert shift[0] in (16, 48)  # W / 4 one way or the other
    unshifted = np.corrcoef(ranges[0].ravel(), ranges[1].ravel())[0, 1]
    assert unshifted < ncc[0] - 0.1


def test_rerank_puts_the_matching_range_image_first():
    rng = np.random.default_rng(1)
    range_db = rng.random((5, 8, 16)).astype(np.float16)
    query = np.roll(range_db[3].astype(np.float64), 2, axis=1)
    found = Retrieval(
        indices=np.array([0, 1, 3, 4]),
        positions_xyz=np.arange(12.0).reshape(4, 3),
        distances=np.array([0.50, 0.55, 0.60, 0.70]),
    )
    out = rerank(found, query, range_db, weight=2.0, top_k=3)
    assert out.indices[0] == 3 and out.shift_cols[0] == 2
    assert out.range_ncc[0] == pytest.approx(1.0, abs=1e-3)
    assert np.array_equal(out.positions_xyz[0], found.positions_xyz[2])
    assert out.distances[0] == 0.60  # descriptor distances travel with their candidate
    assert np.all(np.diff(out.scores[:3]) >= 0) and np.array_equal(out.ranking, out.scores)
    # beyond top_k: not re-ranked, last, in descriptor order
    assert out.indices[3] == 4 and np.isinf(out.scores[3]) and out.shift_cols[3] == -1
    unchanged = rerank(found, query, range_db, weight=0.0)
    assert np.array_equal(unchanged.indices, found.indices)


def test_database_keeps_range_images_and_loads_without_them(tmp_path):
    rng = np.random.default_rng(2)
    desc = rng.normal(size=(4, 8)).astype(np.float32)
    desc /= np.linalg.norm(desc, axis=1, keepdims=True)
    T = np.tile(np.eye(4), (4, 1, 1))
    ranges = rng.random((4, 8, 16))
    loaded = MapDatabase.load(MapDatabase(desc, T, {}, ranges).save(tmp_path / "db.npz"))
    assert loaded.range_db.dtype == np.float16
    np.testing.assert_allclose(loaded.range_db, ranges, atol=1e-3)
    assert MapDatabase.load(MapDatabase(desc, T).save(tmp_path / "old.npz")).range_db is None
    with pytest.raises(Exception, match="range images"):
        MapDatabase(desc, T, {}, ranges[:3])


def test_prior_yaw_recovers_a_turn_of_the_camera(tiny_campus):
    """A map keyframe turned about the vertical by a fraction of a column (5.6 deg at W = 64):
    its range image against the keyframe's gives the turned camera's map-frame yaw, to well
    under a column (points splatted into 64 columns are not exactly a shifted image: ~1 deg),
    and the sigma covers the error."""
    dataset = Dataset.open(tiny_campus)
    keys = map_keyframe_poses(dataset.lidar_poses, 1.0)
    projector = MapProjector(dataset.map_points())
    key = range_input(projector.project(keys[5], 30.0, 64, 64))[0]
    for turn_deg in (7.3, -41.0, 123.4):
        a = np.radians(turn_deg)
        T_turned = keys[5].copy()
        R_turn = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        T_turned[:3, :3] = R_turn @ keys[5][:3, :3]
        turned = range_input(projector.project(T_turned, 30.0, 64, 64))[0]
        yaw_rad, sigma_rad = prior_yaw(turned, key, keys[5], YawConfig())
        error_rad = wrap_angle_rad(yaw_rad - yaw_of_R_world_cam(T_turned[:3, :3]))
        assert abs(np.degrees(error_rad)) <= 1.0
        assert abs(error_rad) <= 2.0 * sigma_rad and sigma_rad < np.radians(5.0)
        # the same image turned by exactly that angle (a fractional circular shift): 0.5 deg
        k = np.fft.rfftfreq(64) * 64
        shifted = np.fft.irfft(
            np.fft.rfft(key, axis=1) * np.exp(-2j * np.pi * k * turn_deg / 360.0), n=64, axis=1
        )
        yaw_rad, _ = prior_yaw(shifted, key, keys[5], YawConfig())
        error_rad = wrap_angle_rad(yaw_rad - yaw_of_R_world_cam(T_turned[:3, :3]))
        assert abs(np.degrees(error_rad)) <= 0.5
    # another place matches worse and less sharply
    other = range_input(projector.project(keys[-1], 30.0, 64, 64))[0]
    assert refine_yaw(other, key).ncc < 0.9
    assert refine_yaw(other, key).sigma_cols > refine_yaw(turned, key).sigma_cols


def test_refine_yaw_is_exact_for_a_fractional_shift_of_a_band_limited_image():
    rng = np.random.default_rng(3)
    spectrum = np.fft.rfft(rng.normal(size=(8, 64)), axis=1)
    spectrum[:, 10:] = 0
    image = np.fft.irfft(spectrum, n=64, axis=1)
    k = np.fft.rfftfreq(64) * 64
    for shift in (0.0, 0.37, -12.8, 31.5):
        moved = np.fft.irfft(spectrum * np.exp(-2j * np.pi * k * shift / 64), n=64, axis=1)
        fit = refine_yaw(moved, image)
        assert fit.shift_cols == pytest.approx(shift, abs=0.01) and fit.ncc > 0.999


def test_peak_gap_tells_an_ambiguous_yaw_from_a_unique_one():
    """A place that repeats every 120 degrees (only every third longitude harmonic) matches
    three yaws equally: its peak gap is ~0 and ``prior_yaw`` gives no yaw; the same image with
    a structure of its own keeps a clear gap and the known shift (7.5 columns)."""
    rng = np.random.default_rng(4)
    k = np.fft.rfftfreq(48) * 48
    spectrum = np.fft.rfft(rng.normal(size=(6, 48)), axis=1)
    spectrum[:, 9:] = 0
    repeating = spectrum * (k % 3 == 0)
    T_key = np.eye(4)
    T_key[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]  # level, optical axis along +x
    for spec, ambiguous in ((repeating, True), (spectrum, False)):
        image = np.fft.irfft(spec, n=48, axis=1)
        moved = np.fft.irfft(spec * np.exp(-2j * np.pi * k * 7.5 / 48), n=48, axis=1)
        fit = refine_yaw(moved, image)
        assert fit.ncc > 0.999
        yaw = prior_yaw(moved, image, T_key, YawConfig(min_peak_gap=0.05, sigma_max_deg=90))
        if ambiguous:
            assert fit.peak_gap < 0.01 and yaw is None
        else:
            assert fit.shift_cols == pytest.approx(7.5, abs=0.01) and fit.peak_gap > 0.2
            assert yaw_of_R_world_cam(T_key[:3, :3]) == pytest.approx(0.0)
            assert np.degrees(yaw[0]) == pytest.approx(7.5 * 360 / 48, abs=0.2)
    # the gap counts only peaks beyond the separation: within it the best peak's own flank
    image = np.fft.irfft(spectrum, n=48, axis=1)
    assert refine_yaw(image, image, separation_cols=24).peak_gap > 0.2


def test_an_ambiguous_match_gives_both_yaws_for_the_localizer_to_choose():
    """Two structures 180 degrees apart, one a little stronger: the best peak and the runner-up
    are both refined to their shifts, and ``prior_yaws`` hands on both (best first) unless
    ``resolve_ambiguous`` is off; a clear match still gives one."""
    rng = np.random.default_rng(5)
    k = np.fft.rfftfreq(48) * 48
    spectrum = np.fft.rfft(rng.normal(size=(6, 48)), axis=1)
    spectrum[:, 9:] = 0
    half = np.fft.irfft(spectrum * (k % 2 == 0), n=48, axis=1)  # repeats every 180 degrees
    image = half + 0.1 * np.fft.irfft(spectrum * (k % 2 == 1), n=48, axis=1)
    moved = np.fft.irfft(
        np.fft.rfft(image, axis=1) * np.exp(-2j * np.pi * k * 5.25 / 48), n=48, axis=1
    )
    fit = refine_yaw(moved, image)
    assert fit.shift_cols == pytest.approx(5.25, abs=0.05)
    assert fit.runner_up is not None and fit.runner_up.peak_gap == pytest.approx(-fit.peak_gap)
    assert abs(fit.runner_up.shift_cols - (5.25 - 24.0)) == pytest.approx(0.0, abs=0.3)
    T_key = np.eye(4)
    T_key[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]  # level, optical axis along +x
    config = YawConfig(min_peak_gap=0.5, sigma_max_deg=90)
    yaws = prior_yaws(moved, image, T_key, config)
    assert [round(np.degrees(y)) for y, _ in yaws] == [round(5.25 * 7.5), round(5.25 * 7.5 - 180)]
    assert prior_yaw(moved, image, T_key, config) is None
    assert (
        prior_yaws(moved, image, T_key, config.model_copy(update={"resolve_ambiguous": False}))
        == ()
    )
    assert len(prior_yaws(moved, image, T_key, YawConfig(min_peak_gap=0.01))) == 1
