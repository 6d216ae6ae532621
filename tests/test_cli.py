from typer.testing import CliRunner

from i3dslam.cli import app

runner = CliRunner(env={"COLUMNS": "200"})


def test_list_conditions():
    result = runner.invoke(app, ["sim", "--list-conditions"])
    assert result.exit_code == 0
    for name in ("sunny_noon", "night", "fog", "snow", "indoor_day"):
        assert name in result.output


def test_sim_inspect_preview(tmp_path, tiny_config):
    out = tmp_path / "ds"
    result = runner.invoke(
        app, ["sim", "--world", "multistory", "--preset", "tiny", "--seed", "3", "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    result = runner.invoke(app, ["inspect", str(out)])
    assert result.exit_code == 0 and "indoor_night" in result.output
    result = runner.invoke(app, ["preview", str(out), "--out", str(tmp_path / "p.png")])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "p.png").stat().st_size > 1000


def test_bad_config_key_is_one_line_exit_1(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("camera: {colour: red}\nworlds: {}\n")
    result = runner.invoke(
        app, ["sim", "--world", "campus", "--preset", str(bad), "--out", str(tmp_path / "x")]
    )
    assert result.exit_code == 1
    assert "camera.colour: unknown key" in result.output
    assert "Traceback" not in result.output


def test_broken_dataset_is_one_line_exit_1(tiny_campus, tmp_path):
    import shutil

    broken = tmp_path / "broken"
    shutil.copytree(tiny_campus, broken)
    (broken / "sequences" / "eval_00_night" / "images" / "000005.png").unlink()
    result = runner.invoke(app, ["inspect", str(broken)])
    assert result.exit_code == 1
    assert "000005.png: missing image" in result.output
    assert "Traceback" not in result.output


def test_unknown_world_is_usage_error(tmp_path):
    result = runner.invoke(app, ["sim", "--world", "moon", "--out", str(tmp_path)])
    assert result.exit_code == 2


def test_demo_smoke(tmp_path):
    """The demo path end to end at toy scale: simulate, map database, localize, table."""
    import json

    from i3dslam.models import get_model, save_checkpoint, tiny_model_config

    config = tiny_model_config("i3dloc")
    ckpt = save_checkpoint(tmp_path / "tiny.pt", get_model(config), config)
    out = tmp_path / "demo"
    args = ["demo", "--out", str(out), "--ckpt", str(ckpt), "--sim-preset", "demo_tiny"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    summary = json.loads((out / "demo.json").read_text())
    assert [r["condition"] for r in summary["traversals"]] == ["sunny_noon", "overcast"]
    for row in summary["traversals"]:
        assert (out / "runs" / row["traversal"] / "fused.tum").is_file()
        assert row["vo_ape_sim3_m"] is not None
    assert (out / "preview.png").is_file() and "fused APE" in result.output
    again = runner.invoke(app, args)  # replaces its own earlier dataset
    assert again.exit_code == 0, again.output
