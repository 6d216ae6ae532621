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
