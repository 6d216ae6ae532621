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


# Descriptors of the shipped checkpoints on seeded random inputs, first 4 entries of each
# (computed before the range scale joined ModelConfig and the spherical layers changed path).
SHIPPED_DESCRIPTORS = {
    "i3dloc": (
        [[-0.03043, -0.01598, 0.03608, 0.02409], [-0.01348, -0.06141, -0.03989, -0.08386]],
        [[0.00122, -0.05512, 0.00302, -0.03887], [0.08004, -0.04853, -0.11549, -0.05105]],
    ),
    "netvlad": (
        [[-0.03592, -0.04463, -0.00114, 0.09542], [-0.05662, -0.04119, 0.00053, 0.04347]],
        [[0.01684, 0.01558, -0.02659, 0.03094], [0.02703, 0.00698, -0.02364, 0.0375]],
    ),
}


@pytest.mark.parametrize("method", sorted(SHIPPED_DESCRIPTORS))
def test_shipped_checkpoints_load_and_give_the_same_descriptors(method):
    from i3dslam.models.checkpoint import shipped_checkpoint

    torch.set_num_threads(1)
    model, config, _ = load_checkpoint(shipped_checkpoint(method))
    assert config.range_scale_m == 30.0 and model.range_scale_m == 30.0  # the old default
    g = torch.Generator().manual_seed(0)
    x, y = torch.rand(2, 3, 64, 64, generator=g), torch.rand(2, 1, 64, 64, generator=g)
    with torch.inference_mode():
        dx, dy = model.describe_images(x), model.describe_ranges(y)
    want_x, want_y = (torch.tensor(w) for w in SHIPPED_DESCRIPTORS[method])
    assert torch.allclose(dx[:, :4], want_x, atol=2e-5)
    assert torch.allclose(dy[:, :4], want_y, atol=2e-5)


def test_range_scale_is_saved_in_the_checkpoint(tmp_path):
    config = tiny_model_config().model_copy(update={"range_scale_m": 50.0})
    path = save_checkpoint(tmp_path / "m.pt", get_model(config), config)
    model, loaded, _ = load_checkpoint(path)
    assert loaded.range_scale_m == 50.0 and model.range_scale_m == 50.0


def test_shipped_general_checkpoint_fits_its_preset_and_the_finetune_presets():
    """``--init i3dloc_general.pt --config finetune`` needs the presets' model block."""
    from pathlib import Path

    from i3dslam.train import load_train_config

    path = Path(__file__).parents[1] / "i3dslam" / "checkpoints" / "i3dloc_general.pt"
    model, config, extra = load_checkpoint(path)
    for preset in ("i3dloc_general_wide", "finetune", "finetune_indoor"):
        want = load_train_config(preset).model.model_dump(exclude={"transfer": {"n_conditions"}})
        assert config.model_dump(exclude={"transfer": {"n_conditions"}}) == want, preset
    assert len(extra["condition_names"]) == config.transfer.n_conditions
    assert extra["val"]["score"] > 0.508  # the general checkpoint shipped before it
    with torch.inference_mode():
        d = model.describe_images(
            torch.rand(2, 3, 64, 64, generator=torch.Generator().manual_seed(0))
        )
    assert d.shape == (2, 512) and torch.allclose(d.norm(dim=1), torch.ones(2), atol=1e-5)
