"""Checkpoints: exact round trip; corrupt, foreign and mismatched files give ModelError."""

import pytest
import torch

from i3dslam.models import (
    ModelError,
    get_model,
    load_checkpoint,
    save_checkpoint,
    tiny_model_config,
)


@pytest.mark.parametrize("name", ["i3dloc", "twobranch"])
def test_round_trip_gives_identical_outputs(tmp_path, name):
    torch.manual_seed(0)
    config = tiny_model_config(name)
    model = get_model(config).eval()
    path = save_checkpoint(tmp_path / "ckpt" / "model.pt", model, config, {"epoch": 3, "note": "x"})
    loaded, loaded_config, extra = load_checkpoint(path)
    assert loaded_config == config and extra == {"epoch": 3, "note": "x"}
    x, y = torch.rand(2, 3, 64, 64), torch.rand(2, 1, 64, 64)
    with torch.no_grad():
        assert torch.equal(loaded.describe_images(x), model.describe_images(x))
        assert torch.equal(loaded.describe_ranges(y), model.describe_ranges(y))


def test_float64_model_round_trip(tmp_path):
    config = tiny_model_config("netvlad")
    model = get_model(config, dtype=torch.float64)
    loaded, _, _ = load_checkpoint(save_checkpoint(tmp_path / "m.pt", model, config))
    assert loaded.dtype == torch.float64


def test_corrupt_checkpoint_is_a_clear_error(tmp_path):
    config = tiny_model_config("netvlad")
    path = save_checkpoint(tmp_path / "m.pt", get_model(config), config)
    path.write_bytes(path.read_bytes()[:200])  # truncated
    with pytest.raises(ModelError, match="not a readable checkpoint"):
        load_checkpoint(path)
    (tmp_path / "junk.pt").write_bytes(b"definitely not a checkpoint")
    with pytest.raises(ModelError, match="not a readable checkpoint"):
        load_checkpoint(tmp_path / "junk.pt")
    with pytest.raises(ModelError, match="not found"):
        load_checkpoint(tmp_path / "missing.pt")


def test_foreign_and_mismatched_checkpoints(tmp_path):
    torch.save({"state_dict": {}}, tmp_path / "foreign.pt")
    with pytest.raises(ModelError, match="not an i3dslam model checkpoint"):
        load_checkpoint(tmp_path / "foreign.pt")
    config = tiny_model_config("netvlad")
    path = save_checkpoint(tmp_path / "m.pt", get_model(config), config)
    payload = torch.load(path, weights_only=True)
    other = tiny_model_config("twobranch")
    torch.save({**payload, "config_json": other.model_dump_json()}, tmp_path / "mismatch.pt")
    with pytest.raises(ModelError, match="do not fit"):
        load_checkpoint(tmp_path / "mismatch.pt")
    torch.save({**payload, "config_json": '{"name": "nope"}'}, tmp_path / "badconfig.pt")
    with pytest.raises(ModelError, match="config"):
        load_checkpoint(tmp_path / "badconfig.pt")
