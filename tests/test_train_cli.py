"""CLI: ``train`` -> ``map build`` -> ``recall`` round trip on tiny data, one-line errors."""

from __future__ import annotations

import json

import pytest
import yaml
from typer.testing import CliRunner

from i3dslam.cli import app
from i3dslam.config import CONFIG_DIR

runner = CliRunner(env={"COLUMNS": "200"})


@pytest.fixture(scope="module")
def ckpt(tiny_campus, tmp_path_factory):
    out = tmp_path_factory.mktemp("cli")
    config = yaml.safe_load((CONFIG_DIR / "train" / "tiny.yaml").read_text())
    config["transfer_stage"]["epochs"] = 1
    config["descriptor_stage"]["epochs"] = 1
    (out / "tiny1.yaml").write_text(yaml.safe_dump(config))
    result = runner.invoke(
        app,
        [
            "train",
            "--data",
            str(tiny_campus),
            "--config",
            str(out / "tiny1.yaml"),
            "--out",
            str(out / "m.pt"),
        ],
    )
    assert result.exit_code == 0, result.output
    return out / "m.pt"


def test_map_build_and_recall(tiny_campus, ckpt, tmp_path):
    result = runner.invoke(
        app,
        [
            "map",
            "build",
            "--data",
            str(tiny_campus),
            "--ckpt",
            str(ckpt),
            "--out",
            str(tmp_path / "db.npz"),
        ],
    )
    assert result.exit_code == 0, result.output
    assert (tmp_path / "db.npz").is_file() and "keyframes (i3dloc)" in result.output
    result = runner.invoke(
        app,
        [
            "recall",
            "--data",
            str(tiny_campus),
            "--ckpt",
            str(ckpt),
            "--out",
            str(tmp_path / "rec"),
            "--rerank-weight",
            "3",
        ],
    )
    assert result.exit_code == 0, result.output
    report = json.loads((tmp_path / "rec" / "recall.json").read_text())
    assert report["method"] == "i3dloc" and "eval_00_night" in report["per_sequence"]
    assert report["reranked"] == {"top_k": 10, "weight": 3.0}
    assert "recall@1%" in result.output


def test_clear_errors(tiny_campus, ckpt, tmp_path, monkeypatch):
    def run(*args):
        result = runner.invoke(app, list(args))
        assert result.exit_code == 1 and "Traceback" not in result.output, result.output
        return result.output

    out = str(tmp_path / "x")
    assert "dataset folder not found" in run("recall", "--data", str(tmp_path / "no"), "--out", out)
    assert "dataset folder not found" in run(
        "train", "--data", str(tmp_path / "no"), "--config", "tiny", "--out", out + ".pt"
    )
    bad = tmp_path / "bad.pt"
    bad.write_bytes(ckpt.read_bytes()[:300])
    assert "not a readable checkpoint" in run(
        "map", "build", "--data", str(tiny_campus), "--ckpt", str(bad), "--out", out
    )
    assert "not 'netvlad'" in run(
        "recall",
        "--data",
        str(tiny_campus),
        "--ckpt",
        str(ckpt),
        "--method",
        "netvlad",
        "--out",
        out,
    )
    assert "no train preset 'nope'" in run(
        "train", "--data", str(tiny_campus), "--config", "nope", "--out", out + ".pt"
    )
    from i3dslam.models import checkpoint

    monkeypatch.setattr(checkpoint, "CHECKPOINT_DIR", tmp_path)  # nothing shipped there
    assert "no shipped checkpoint for method 'i3dnet'" in run(
        "recall", "--data", str(tiny_campus), "--method", "i3dnet", "--out", out
    )
    assert "unknown method 'vgg'" in run(
        "recall", "--data", str(tiny_campus), "--method", "vgg", "--out", out
    )


def test_train_on_world_files_and_init_errors(tmp_path):
    from i3dslam.models import load_checkpoint
    from i3dslam.train.worlds import synthetic_world

    worlds = [synthetic_world(24, 4, seed=s).save(tmp_path / f"w{s}.npz", "k") for s in (1, 2)]
    config = yaml.safe_load((CONFIG_DIR / "train" / "tiny.yaml").read_text())
    config["transfer_stage"] |= {"epochs": 1, "samples_per_epoch": 8}
    config["descriptor_stage"] |= {"epochs": 1, "samples_per_epoch": 8}
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(config))
    args = [
        "train",
        "--config",
        str(tmp_path / "c.yaml"),
        "--data",
        str(worlds[0]),
        "--data",
        str(worlds[1]),
    ]
    result = runner.invoke(app, [*args, "--out", str(tmp_path / "m.pt")])
    assert result.exit_code == 0, result.output
    _, _, extra = load_checkpoint(tmp_path / "m.pt")
    assert extra["n_samples"] == 48 and len(json.loads(extra["worlds"])) == 2
    result = runner.invoke(
        app, [*args, "--out", str(tmp_path / "f.pt"), "--init", str(tmp_path / "none.pt")]
    )
    assert result.exit_code == 1 and "checkpoint not found" in result.output, result.output
    result = runner.invoke(
        app,
        [
            "train",
            "--config",
            "i3dloc_general",
            "--data",
            str(worlds[0]),
            "--out",
            str(tmp_path / "g.pt"),
            "--init",
            str(tmp_path / "m.pt"),
        ],
    )
    assert result.exit_code == 1 and "does not fit the train config's model" in result.output
    assert "Traceback" not in result.output
