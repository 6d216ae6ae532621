"""evaluate_run on synthetic localization run folders: fused (no alignment) and VO (Sim(3))
scores, the position errors and aligned VO behind the plots, and the ``eval`` command's
refusal of a ground truth that shares no timestamp (one line, exit 1, eval.json kept)."""

import json

import numpy as np
import pytest
from helpers import as_vo_segment, curvy_walk
from typer.testing import CliRunner

from i3dslam.cli import app
from i3dslam.errors import DataError
from i3dslam.evaluation import evaluate_run
from i3dslam.evaluation.fix_metrics import (
    fix_errors,
    fix_summary,
    fix_times,
    heading_errors_deg,
    heading_summary,
)
from i3dslam.evaluation.run_eval import position_errors_m, sim3_aligned
from i3dslam.evaluation.trajectory_metrics import ape
from i3dslam.geometry import Trajectory, write_tum
from i3dslam.vo import write_vo_results

runner = CliRunner(env={"COLUMNS": "1000"})  # rich wraps at the width: long paths


@pytest.fixture()
def run(tmp_path):
    """A run localized from pose 10 on (0.3 m noise) with one VO segment; its ground truth."""
    gt = curvy_walk(100, dt_sec=0.5)
    fused = Trajectory(gt.t_sec[10:], gt.T_world_cam[10:].copy())
    fused.T_world_cam[:, :3, 3] += np.random.default_rng(0).normal(0.0, 0.3, (90, 3))
    run_dir = tmp_path / "run"
    write_tum(run_dir / "fused.tum", fused)
    write_vo_results(run_dir, [], None, {0: as_vo_segment(gt, 0, 100, 0.5)})
    return run_dir, write_tum(tmp_path / "gt.tum", gt), gt, fused


def test_fused_is_scored_without_alignment_and_vo_with_sim3(run):
    run_dir, gt_path, gt, fused = run
    report = evaluate_run(run_dir, gt_path)
    assert report["fused"]["ape"]["rmse_m"] == pytest.approx(ape(gt, fused, "none").rmse_m)
    assert report["fused"]["ape"]["scale"] == 1.0
    assert report["fused"]["localized_fraction"] == pytest.approx(0.9)
    assert report["vo"]["ape_rmse_m"] == pytest.approx(0.0, abs=1e-6)
    assert report["ape_ratio_fused_to_vo"] is not None
    assert json.loads((run_dir / "eval.json").read_text())["fused"] == report["fused"]


def test_position_errors_pair_by_time_and_sim3_alignment_recovers_the_frame(run):
    _, _, gt, fused = run
    errors = position_errors_m(gt, fused)
    expected = np.linalg.norm(fused.positions_xyz - gt.positions_xyz[10:], axis=1)
    np.testing.assert_allclose(errors, expected)
    late = Trajectory(fused.t_sec + 100.0, fused.T_world_cam)
    assert np.isnan(position_errors_m(gt, late)).all()
    aligned = sim3_aligned(gt, as_vo_segment(gt, 0, 100, 0.5))
    np.testing.assert_allclose(aligned.positions_xyz, gt.positions_xyz, atol=1e-6)
    assert sim3_aligned(gt, late) is None


def test_a_ground_truth_sharing_no_timestamp_fails_in_one_line_and_keeps_eval_json(run, tmp_path):
    run_dir, gt_path, gt, _ = run
    assert runner.invoke(app, ["eval", str(run_dir), "--gt", str(gt_path)]).exit_code == 0
    before = {n: (run_dir / n).read_text() for n in ("eval.json", "vo_metrics.json")}
    other = write_tum(tmp_path / "other.tum", Trajectory(gt.t_sec + 1000.0, gt.T_world_cam))
    with pytest.raises(DataError, match=r"other\.tum: no timestamp within 0\.01 s"):
        evaluate_run(run_dir, other)
    result = runner.invoke(app, ["eval", str(run_dir), "--gt", str(other)])
    assert result.exit_code == 1, result.output
    assert len(result.output.strip().splitlines()) == 1 and "Traceback" not in result.output
    assert "other.tum: no timestamp within" in result.output
    assert "ground truth 1000.000..1049.500 s" in result.output
    assert {n: (run_dir / n).read_text() for n in before} == before


def test_a_run_without_poses_is_scored_with_notes(tmp_path):
    gt = curvy_walk(30, dt_sec=0.5)
    run_dir = tmp_path / "empty"
    write_vo_results(run_dir, [], None, {})
    (run_dir / "fused.tum").write_text("")
    report = evaluate_run(run_dir, write_tum(tmp_path / "gt.tum", gt))
    assert report["fused"]["note"] == "no localized poses" and report["vo"]["n_segments"] == 0


def test_a_wrong_fix_and_how_many_keyframes_correct_it():
    """Segment 0 fixed 30 m off at frame 10, within 10 m again at frame 25 (keyframes every
    5th frame: 15, 20, 25 after the fix); segment 1 fixed right; an unfixed segment 2."""
    n = 60
    t = np.arange(n) / 10.0
    error_m = np.full(n, np.nan)
    error_m[10:25], error_m[25:30], error_m[42:50] = 30.0, 2.0, 1.0
    rows = [
        {"segment_id": 0, "t_start_sec": 0.0, "t_fix_sec": 1.0},
        {"segment_id": 1, "t_start_sec": 4.0, "t_fix_sec": 4.2},
        {"segment_id": 2, "t_start_sec": 5.0, "t_fix_sec": None},
    ]
    counts = fix_errors(rows, t, error_m, np.arange(n) % 5 == 0)
    assert counts == {"n_wrong_fixes": 1, "n_corrected": 1}
    assert rows[0]["fix_error_m"] == 30.0
    assert rows[0]["corrected_after_sec"] == pytest.approx(1.5)
    assert rows[0]["corrected_after_keyframes"] == 3
    assert rows[1]["fix_error_m"] == 1.0 and rows[1]["corrected_after_sec"] is None
    assert rows[2]["fix_error_m"] is None
    error_m[25:30] = 30.0  # never within 10 m again in its segment
    assert fix_errors(rows, t, error_m, np.zeros(n, bool))["n_corrected"] == 0
    assert rows[0]["corrected_after_sec"] is None


def test_fix_times_count_from_the_light_after_a_loss():
    """Frames 0-29 segment 0 (tracked from 5, localized from 12), 30-49 black (skipped),
    50-99 segment 1 (tracked from 53, localized from 60); 10 Hz."""
    n = 100
    t = np.arange(n) / 10.0
    seg = np.where(np.arange(n) < 50, 0, 1)
    tracking = ((np.arange(n) >= 5) & (np.arange(n) < 30)) | (np.arange(n) >= 53)
    skipped = (np.arange(n) >= 30) & (np.arange(n) < 50)
    localized = ((np.arange(n) >= 12) & (np.arange(n) < 30)) | (np.arange(n) >= 60)
    rows = fix_times(t, seg, tracking, skipped, localized)
    assert [r["segment_id"] for r in rows] == [0, 1]
    assert rows[0]["time_to_fix_sec"] == pytest.approx(1.2)
    assert rows[1]["t_start_sec"] == pytest.approx(5.0)  # light returns at frame 50
    assert rows[1]["time_to_fix_sec"] == pytest.approx(1.0)
    summary = fix_summary(rows, t[0])
    assert summary["time_to_first_fix_sec"] == pytest.approx(1.2)
    assert summary["time_to_refix_sec"] == [pytest.approx(1.0)]
    never = fix_times(t, seg, tracking, skipped, np.zeros(n, bool))
    assert never[1]["time_to_fix_sec"] is None
    assert fix_summary(never, 0.0)["time_to_first_fix_sec"] is None


def test_heading_errors_of_a_turned_estimate():
    gt = curvy_walk(50, dt_sec=0.5)
    est = Trajectory(gt.t_sec, gt.T_world_cam.copy())
    turn = np.radians(np.linspace(-4.0, 4.0, 50))
    for i, a in enumerate(turn):
        R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        est.T_world_cam[i, :3, :3] = R @ gt.T_world_cam[i, :3, :3]
    errors = heading_errors_deg(gt, est)
    np.testing.assert_allclose(errors, np.degrees(np.abs(turn)), atol=1e-6)
    summary = heading_summary(errors)
    assert summary["n"] == 50 and summary["median_deg"] == pytest.approx(2.0, abs=0.1)
    assert 3.5 < summary["p95_deg"] <= 4.0
    assert heading_summary(np.full(3, np.nan))["median_deg"] is None
