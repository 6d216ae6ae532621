"""evaluate_vo on synthetic VO run folders: per-segment Sim(3) APE, length weighting, a
ground truth that shares no timestamp, the ``eval-vo`` command, and no import cycle."""

import json
import subprocess
import sys

import numpy as np
import pytest
from helpers import as_vo_segment, curvy_walk
from typer.testing import CliRunner

from i3dslam.cli import app
from i3dslam.errors import DataError
from i3dslam.evaluation import evaluate_vo
from i3dslam.geometry import Trajectory, write_tum
from i3dslam.vo import write_vo_results

runner = CliRunner(env={"COLUMNS": "1000"})  # rich wraps at the width: long paths


@pytest.fixture()
def two_segment_run(tmp_path):
    gt = curvy_walk(120, dt_sec=0.5)
    seg1 = as_vo_segment(gt, 70, 120, 3.0)
    seg1.T_world_cam[:, :3, 3] += np.random.default_rng(1).normal(0.0, 0.5, (50, 3))
    run = write_vo_results(tmp_path / "run", [], None, {0: as_vo_segment(gt, 0, 60, 0.4), 1: seg1})
    return run, write_tum(tmp_path / "gt.tum", gt)


def test_segments_are_aligned_each_on_its_own_and_weighted_by_length(two_segment_run):
    run, gt_path = two_segment_run
    metrics = evaluate_vo(run, gt_path, delta_m=10.0)
    seg0, seg1 = metrics["segments"]
    assert seg0["ape_rmse_m"] == pytest.approx(0.0, abs=1e-6)  # exact up to Sim(3)
    assert seg0["ape_scale"] == pytest.approx(1 / 0.4, rel=1e-6)
    assert 0.05 < seg1["ape_rmse_m"] < 0.5  # 0.5 VO units of noise = 0.17 m after scaling
    o = metrics["overall"]
    w0, w1 = seg0["length_m"], seg1["length_m"]
    assert o["ape_rmse_m"] == pytest.approx((seg1["ape_rmse_m"] * w1) / (w0 + w1))
    assert o["n_poses"] == 110 and o["tracked_fraction"] == pytest.approx(110 / 120)
    assert json.loads((run / "vo_metrics.json").read_text()) == json.loads(json.dumps(metrics))


def test_a_ground_truth_sharing_no_timestamp_is_an_error_and_keeps_the_metrics(
    two_segment_run, tmp_path
):
    run, gt_path = two_segment_run
    evaluate_vo(run, gt_path)
    before = (run / "vo_metrics.json").read_text()
    gt = curvy_walk(120, dt_sec=0.5)
    shifted = write_tum(tmp_path / "other.tum", Trajectory(gt.t_sec + 0.25, gt.T_world_cam))
    with pytest.raises(DataError, match=r"other\.tum: no timestamp within 0\.01 s .*vo\.tum"):
        evaluate_vo(run, shifted)
    result = runner.invoke(app, ["eval-vo", str(run), "--gt", str(shifted)])
    assert result.exit_code == 1, result.output
    assert "no timestamp within" in result.output and "Traceback" not in result.output
    assert len(result.output.strip().splitlines()) == 1
    assert (run / "vo_metrics.json").read_text() == before


def test_eval_vo_command_prints_the_library_numbers(two_segment_run):
    run, gt_path = two_segment_run
    result = runner.invoke(app, ["eval-vo", str(run), "--gt", str(gt_path)])
    assert result.exit_code == 0, result.output
    overall = json.loads((run / "vo_metrics.json").read_text())["overall"]
    assert f"{overall['ape_rmse_m']:.3f}" in result.output and "overall" in result.output


def test_the_vo_stage_does_not_import_evaluation():
    code = (
        "import sys, i3dslam.vo.run, i3dslam.cli.vo; "
        "print(sorted(m for m in sys.modules if m.startswith('i3dslam.evaluation')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_bad_run_folders_are_one_line_errors(two_segment_run, tmp_path):
    run, gt_path = two_segment_run
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "vo_keyframes.json").write_text("[1, 2]")
    cases = {
        tmp_path / "missing": "missing: run folder not found",
        tmp_path / "bad": "vo_keyframes.json: malformed VO results (no 'segments' list)",
        tmp_path: "vo_keyframes.json: file not found (not a VO run folder?)",
    }
    for run_dir, message in cases.items():
        result = runner.invoke(app, ["eval-vo", str(run_dir), "--gt", str(gt_path)])
        assert result.exit_code == 1 and message in result.output, result.output
        assert len(result.output.strip().splitlines()) == 1
