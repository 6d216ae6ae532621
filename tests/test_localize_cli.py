"""CLI smoke tests of ``localize``, ``fuse`` and ``eval``: outputs, equality with the
library metrics, outlier-robust standalone fusion, and one-line errors for bad inputs."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from helpers import curvy_walk, odometry_of
from typer.testing import CliRunner

from i3dslam.backend import PriorSet, write_priors
from i3dslam.cli import app
from i3dslam.dataset import Dataset
from i3dslam.evaluation.trajectory_metrics import ape
from i3dslam.geometry import (
    Trajectory,
    read_tum,
    write_tum,
)
from i3dslam.loc.map_build import build_map_database
from i3dslam.models import get_model, save_checkpoint, tiny_model_config
from i3dslam.vo import write_vo_results

runner = CliRunner(env={"COLUMNS": "200"})


@pytest.fixture(scope="module")
def tiny_model_files(tiny_campus, tmp_path_factory):
    """A random-init tiny i3dLoc checkpoint and the map database it describes."""
    torch.manual_seed(0)
    root = tmp_path_factory.mktemp("model")
    config = tiny_model_config()
    model = get_model(config)
    ckpt = save_checkpoint(root / "tiny.pt", model, config)
    db = build_map_database(Dataset.open(tiny_campus), model.eval(), spacing_m=2.0)
    return ckpt, db.save(root / "db.npz")


def test_localize_cli_end_to_end(tiny_campus, tiny_model_files, tmp_path):
    ckpt, db = tiny_model_files
    seq = tiny_campus / "sequences" / "train_00_sunny_noon"
    out = tmp_path / "run"
    result = runner.invoke(
        app,
        [
            "localize",
            str(seq),
            "--db",
            str(db),
            "--ckpt",
            str(ckpt),
            "--out",
            str(out),
            "--max-frames",
            "30",
        ],
    )
    assert result.exit_code == 0, result.output
    assert "frames localized" in result.output and "real time" in result.output
    for name in (
        "fused.tum",
        "vo.tum",
        "priors.txt",
        "timing.json",
        "metrics.json",
        "localize_config.yaml",
        "trajectory_top.png",
        "ape_colormap.png",
    ):
        assert (out / name).is_file(), name
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["n_frames"] == 30 and metrics["n_localized"] <= 30
    timing = json.loads((out / "timing.json").read_text())
    assert {"per_stage_ms", "total_ms", "realtime_factor", "frames"} <= set(timing)
    text = (out / "fused.tum").read_text()
    assert not text or len(read_tum(out / "fused.tum")) == metrics["n_localized"]


def test_eval_cli_equals_library_ape(tmp_path):
    gt = curvy_walk(60)
    rng = np.random.default_rng(3)
    fused = Trajectory(gt.t_sec[5:], gt.T_world_cam[5:].copy())
    fused.T_world_cam[:, :3, 3] += rng.normal(0.0, 0.5, (len(fused), 3))
    run = tmp_path / "run"
    write_tum(run / "fused.tum", fused)
    write_vo_results(run, [], None, {0: odometry_of(gt)})
    write_tum(tmp_path / "gt.tum", gt)
    result = runner.invoke(app, ["eval", str(run), "--gt", str(tmp_path / "gt.tum")])
    assert result.exit_code == 0, result.output
    assert "fused" in result.output and "VO only" in result.output
    report = json.loads((run / "eval.json").read_text())
    expected = ape(read_tum(tmp_path / "gt.tum"), read_tum(run / "fused.tum"), "none")
    assert report["fused"]["ape"]["rmse_m"] == pytest.approx(expected.rmse_m, abs=1e-9)
    assert report["vo"]["ape_rmse_m"] == pytest.approx(0.0, abs=1e-3)  # exact up to Sim(3)
    assert report["fused"]["localized_fraction"] == pytest.approx(55 / 60)


def test_fuse_cli_recovers_the_trajectory_despite_outliers(tmp_path):
    gt = curvy_walk(150)
    rng = np.random.default_rng(1)
    idx = np.arange(0, len(gt), 2)
    p = gt.positions_xyz[idx] + rng.normal(0.0, 0.7, (len(idx), 3))
    bad = rng.random(len(idx)) < 0.2
    p[bad] += rng.uniform(15.0, 60.0, (int(bad.sum()), 1)) * np.array([[0.8, 0.6, 0.0]])
    write_priors(tmp_path / "priors.txt", PriorSet(gt.t_sec[idx], p, np.full(len(idx), 1.0)))
    write_tum(tmp_path / "odom.tum", odometry_of(gt))
    (tmp_path / "segments.txt").write_text("\n".join(["0"] * len(gt)) + "\n")
    out = tmp_path / "fused.tum"
    result = runner.invoke(
        app,
        [
            "fuse",
            "--odometry",
            str(tmp_path / "odom.tum"),
            "--priors",
            str(tmp_path / "priors.txt"),
            "--out",
            str(out),
            "--segments",
            str(tmp_path / "segments.txt"),
        ],
    )
    assert result.exit_code == 0, result.output
    assert "inliers" in result.output and "scale" in result.output
    fused = read_tum(out)
    assert len(fused) >= 0.8 * len(gt)
    assert ape(gt, fused, "none").rmse_m < 1.0


def test_malformed_inputs_name_the_line(tmp_path):
    gt = curvy_walk(20)
    write_tum(tmp_path / "odom.tum", odometry_of(gt))
    write_priors(tmp_path / "priors.txt", PriorSet(gt.t_sec, gt.positions_xyz, np.ones(20)))
    bad_odom = tmp_path / "bad_odom.tum"
    lines = (tmp_path / "odom.tum").read_text().splitlines()
    lines[2] = "0.2 1.0 2.0"
    bad_odom.write_text("\n".join(lines) + "\n")
    bad_priors = tmp_path / "bad_priors.txt"
    bad_priors.write_text("# t x y z sigma\n0.0 1 2 3 1.0\n1.0 1 2 x 1.0\n")
    bad_segments = tmp_path / "segments.txt"
    bad_segments.write_text("0\n0\nzero\n")

    def fuse(odom, priors, *extra):
        return runner.invoke(
            app,
            [
                "fuse",
                "--odometry",
                str(odom),
                "--priors",
                str(priors),
                "--out",
                str(tmp_path / "f.tum"),
                *extra,
            ],
        )

    for result, where in (
        (fuse(bad_odom, tmp_path / "priors.txt"), "bad_odom.tum:3"),
        (fuse(tmp_path / "odom.tum", bad_priors), "bad_priors.txt:3"),
        (
            fuse(tmp_path / "odom.tum", tmp_path / "priors.txt", "--segments", str(bad_segments)),
            "segments.txt:3",
        ),
    ):
        assert result.exit_code == 1, result.output
        assert where in result.output and "Traceback" not in result.output


def test_missing_database_or_checkpoint_is_one_line(tiny_campus, tiny_model_files, tmp_path):
    ckpt, db = tiny_model_files
    seq = str(tiny_campus / "sequences" / "train_00_sunny_noon")
    out = str(tmp_path / "run")
    result = runner.invoke(
        app, ["localize", seq, "--db", str(tmp_path / "no.npz"), "--ckpt", str(ckpt), "--out", out]
    )
    assert result.exit_code == 1 and "map database not found" in result.output
    result = runner.invoke(
        app, ["localize", seq, "--db", str(db), "--ckpt", str(tmp_path / "no.pt"), "--out", out]
    )
    assert result.exit_code == 1 and "checkpoint not found" in result.output
    assert "Traceback" not in result.output
