"""run_vo (scored by evaluate_vo), tracking loss and the ``vo`` / ``eval-vo`` commands on
the tiny simulated campus (256 x 128 frames: the defaults must adapt to that width)."""

import json
import shutil

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from i3dslam.cli import app
from i3dslam.config import load_config
from i3dslam.dataset import Sequence
from i3dslam.evaluation import evaluate_vo
from i3dslam.geometry import make_pose
from i3dslam.vo import (
    TrackingStatus,
    VOConfig,
    get_visual_odometry,
    read_vo_keyframes,
    run_vo,
)
from i3dslam.vo.config import adapt_to_width
from i3dslam.vo.run import _frame_loader

BLANK = (18, 19, 20)


@pytest.fixture(scope="module")
def day(tiny_campus):
    return Sequence.open(tiny_campus / "sequences" / "train_00_sunny_noon")


@pytest.fixture(scope="module")
def day_run(day, tmp_path_factory):
    return run_vo(day, VOConfig(), tmp_path_factory.mktemp("vo") / "day")


@pytest.fixture(scope="module")
def blanked(day, tmp_path_factory):
    """The day sequence with blank frames ``BLANK`` (uniform grey, as in dense fog; not black
    and not repeated, which the input check skips instead) in the middle."""
    root = tmp_path_factory.mktemp("blank") / day.name
    shutil.copytree(day.root, root)
    shape = (day.meta.camera.height, day.meta.camera.width, 3)
    for k, i in enumerate(BLANK):
        cv2.imwrite(str(root / "images" / f"{i:06d}.png"), np.full(shape, 120 + 20 * k, np.uint8))
    return Sequence.open(root)


def test_adapt_to_width_scales_pixel_thresholds_and_is_idempotent():
    config = VOConfig()
    assert adapt_to_width(config, 1024) == config
    tiny = adapt_to_width(config, 256)
    assert tiny.reference_width == 256 and tiny.features.image_scale == 1.0
    assert tiny.tracking.max_error_deg == pytest.approx(2 * config.tracking.max_error_deg)
    assert tiny.init.min_inliers < config.init.min_inliers
    assert adapt_to_width(tiny, 256) == tiny
    big = adapt_to_width(config, 2048)
    assert big.features.image_scale == 0.25 and big.tracking == config.tracking
    assert adapt_to_width(VOConfig(reference_width=None), 256) == VOConfig(reference_width=None)


def test_frames_decode_straight_to_the_working_size_when_it_divides_the_frame(day):
    w, h = day.meta.camera.width, day.meta.camera.height
    grey = _frame_loader(day, (w // 2, h // 2))(3)
    rgb = day.load_image(3)
    own = cv2.resize(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), (w // 2, h // 2), cv2.INTER_AREA)
    assert grey.shape == (h // 2, w // 2) and grey.dtype == np.uint8
    assert np.abs(grey.astype(int) - own).max() <= 2
    assert _frame_loader(day, (w, h))(3).shape == rgb.shape  # full size: RGB as stored
    assert _frame_loader(day, (w // 3, h // 3))(3).shape == rgb.shape


def test_tiny_day_sequence_is_tracked_with_bounded_error(day, day_run, tiny_config):
    stats = json.loads((day_run / "vo_stats.json").read_text())
    assert stats["segments"] == 1 and stats["tracked_frames"] >= 0.85 * len(day)
    assert load_config(day_run / "vo_config.yaml", VOConfig).reference_width == 256
    metrics = evaluate_vo(day_run, day.root / "poses_gt.tum", delta_m=5.0)
    overall = metrics["overall"]
    assert overall["tracked_fraction"] >= 0.85
    assert overall["ape_rmse_m"] < 0.08 * overall["gt_length_m"]
    assert overall["rpe_percent"] is not None and overall["rpe_percent"] < 20.0
    # Keyframes carry what the back end needs.
    payload = json.loads((day_run / "vo_keyframes.json").read_text())
    kf = payload["keyframes"][-1]
    assert np.asarray(kf["cov_prev_cur"]).shape == (6, 6) and kf["n_tracked"] > 0
    # On the level campus: the camera height in VO units times the VO-to-world scale is the
    # carrying height (measured: 1.90 m for 1.6 at 256 x 128; 1.50 m on a 1024 x 512 campus).
    heights = [k.camera_height_vo for k in read_vo_keyframes(day_run)]
    known = np.array([h for h in heights if h is not None])
    assert len(known) >= 0.5 * len(heights)
    metric = known * metrics["segments"][0]["ape_scale"]
    assert np.abs(metric / tiny_config.camera.eye_height_m - 1.0).max() < 0.25


def test_blank_frames_are_lost_and_a_new_segment_follows(blanked, tmp_path):
    run_dir = run_vo(blanked, VOConfig(), tmp_path / "run")
    payload = json.loads((run_dir / "vo_keyframes.json").read_text())
    lost = payload["lost_events"]
    assert [e["frame_index"] for e in lost] == list(BLANK)
    assert all("blank" in e["reason"] for e in lost)
    segments = payload["segments"]
    assert [s["segment_id"] for s in segments] == [0, 1]
    t_blank = blanked.poses_gt.t_sec[list(BLANK)]
    assert segments[0]["t_end_sec"] < t_blank[0] and segments[1]["t_start_sec"] > t_blank[-1]
    # Both segments are shorter than 10 m: reported as too short for RPE, not an error.
    metrics = evaluate_vo(run_dir, blanked.root / "poses_gt.tum")
    assert len(metrics["segments"]) == 2
    assert all("too short" in s["rpe_note"] for s in metrics["segments"])
    assert metrics["overall"]["rpe_percent"] is None
    assert metrics["overall"]["ape_rmse_m"] is not None
    assert (run_dir / "vo_metrics.json").is_file()


def test_fog_blur_and_teleport_frames_never_give_a_pose(day):
    images = [day.load_image(i) for i in range(24)]
    ok = images[15]
    bad = {
        "fog": np.clip(ok * 0.05 + 200, 0, 255).astype(np.uint8),
        "blur": cv2.GaussianBlur(ok, (0, 0), 3),
        "teleport": day.load_image(len(day) - 1),
    }
    for name, frame in bad.items():
        vo = get_visual_odometry(VOConfig(), 256, 128)
        frames = images[:15] + [frame] + images[16:]
        results = [vo.track(f, float(day.poses_gt.t_sec[i])) for i, f in enumerate(frames)]
        assert results[14].status is TrackingStatus.TRACKING, name
        assert results[15].status is TrackingStatus.LOST and results[15].T_vo_cam is None, name
        assert results[15].lost_reason, name
        assert results[-1].status is TrackingStatus.TRACKING and results[-1].segment_id == 1, name


def test_pose_sanity_checks_reject_jumps(day):
    vo = get_visual_odometry(VOConfig(), 256, 128)
    for i in range(12):
        result = vo.track(day.load_image(i), float(day.poses_gt.t_sec[i]))
    assert result.status is TrackingStatus.TRACKING
    T = vo._T_cam_vo
    ids = vo.map.point_ids_of(vo.map.window(3))
    inlier = np.ones(100, bool)
    assert vo.implausibility(T, T, inlier, ids) is None
    turned = make_pose(cv2.Rodrigues(np.array([0.0, 0.6, 0.0]))[0], [0, 0, 0]) @ T
    assert "pose jump" in vo.implausibility(turned, T, inlier, ids)
    moved = T.copy()
    moved[:3, 3] += [50.0, 0.0, 0.0]
    assert "pose jump" in vo.implausibility(moved, T, inlier, ids)
    assert "inconsistent" in vo.implausibility(T, T, np.arange(100) < 10, ids)


def test_cli_vo_and_eval_vo_round_trip(day, tmp_path):
    runner = CliRunner()
    run_dir = tmp_path / "cli"
    result = runner.invoke(app, ["vo", str(day.root), "--out", str(run_dir)])
    assert result.exit_code == 0, result.output
    assert "frames tracked" in result.output
    for name in ("vo.tum", "vo_keyframes.json", "vo_config.yaml", "vo_stats.json"):
        assert (run_dir / name).is_file()
    gt = day.root / "poses_gt.tum"
    result = runner.invoke(app, ["eval-vo", str(run_dir), "--gt", str(gt)])
    assert result.exit_code == 0, result.output
    assert "overall" in result.output and "APE" in result.output
    metrics = json.loads((run_dir / "vo_metrics.json").read_text())
    assert (
        metrics["overall"]["n_poses"]
        == json.loads((run_dir / "vo_stats.json").read_text())["tracked_frames"]
    )


def test_cli_bad_inputs_are_one_line_errors(day, day_run, tmp_path):
    runner = CliRunner()
    cases = []
    cases.append((["vo", str(tmp_path / "missing"), "--out", str(tmp_path / "o")], "not found"))
    bad_config = tmp_path / "bad.yaml"
    bad_config.write_text("tracking:\n  min_inliers_typo: 3\n")
    cases.append(
        (
            ["vo", str(day.root), "--out", str(tmp_path / "o"), "--config", str(bad_config)],
            "tracking.min_inliers_typo: unknown key",
        )
    )
    bad_gt = tmp_path / "gt.tum"
    bad_gt.write_text((day.root / "poses_gt.tum").read_text() + "1e9 1 2\n")
    cases.append((["eval-vo", str(day_run), "--gt", str(bad_gt)], "expected 8 numbers"))
    cases.append(
        (["eval-vo", str(tmp_path), "--gt", str(day.root / "poses_gt.tum")], "not a VO run folder")
    )
    for args, message in cases:
        result = runner.invoke(app, args)
        assert result.exit_code == 1, (args, result.output)
        assert message in result.output, (args, result.output)
        assert "Traceback" not in result.output
