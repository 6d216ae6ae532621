"""Training: a tiny run lowers its losses, beats an untrained model, resumes exactly."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from i3dslam.dataset import Dataset
from i3dslam.errors import ConfigError
from i3dslam.loc.recall_eval import evaluate_recall
from i3dslam.models import LossConfig, get_model, load_checkpoint
from i3dslam.train import load_train_config, train
from i3dslam.train.trainer import state_path


def tiny_config(**stages):
    config = load_train_config("tiny")
    return config.model_copy(
        update={k: getattr(config, k).model_copy(update=v) for k, v in stages.items()}
    )


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("train")  # one sample cache for every run here


@pytest.fixture(scope="module")
def trained(tiny_campus, run_dir) -> Path:
    return train(tiny_campus, tiny_config(), run_dir / "full.pt")


def test_run_writes_its_files_and_lowers_the_losses(trained):
    for name in ("full.pt", "full.pt.state", "full_config.yaml", "full_loss.png"):
        assert (trained.parent / name).is_file(), name
    assert list(trained.parent.glob("samples_*.npz"))
    _, config, extra = load_checkpoint(trained)
    assert extra["loss_config"] == LossConfig().model_dump(mode="json")
    assert extra["condition_names"] == ["overcast", "sunny_noon"]
    assert config.transfer.n_conditions == 2  # sized to the train conditions
    hist = extra["history"]
    transfer = [h["losses"]["recon"] for h in hist if h["stage"] == "transfer"]
    descriptor = [h["losses"]["domain"] for h in hist if h["stage"] == "descriptor"]
    assert transfer[-1] < transfer[0] and descriptor[-1] < descriptor[0]


def test_trained_model_beats_an_untrained_one(tiny_campus, trained, tmp_path):
    torch.set_num_threads(1)
    dataset = Dataset.open(tiny_campus)
    model, config, _ = load_checkpoint(trained)
    torch.manual_seed(1)
    untrained = get_model(config).eval()
    ours = evaluate_recall(dataset, model, tmp_path / "a", 0.5)["overall"]["recall@1"]
    base = evaluate_recall(dataset, untrained, tmp_path / "b", 0.5)["overall"]["recall@1"]
    assert ours > base + 0.2


class _StopAt:
    """A progress that interrupts the run when the task ``description`` starts."""

    def __init__(self, description: str) -> None:
        self.description = description

    def task(self, description: str, total: int):
        if description == self.description:
            raise KeyboardInterrupt
        return lambda n=1: None


def test_interrupted_run_resumes_to_the_same_weights(tiny_campus, trained, run_dir):
    out = run_dir / "resumed.pt"
    with pytest.raises(KeyboardInterrupt):
        train(tiny_campus, tiny_config(), out, progress=_StopAt("descriptor epoch 2/3"))
    assert state_path(out).is_file() and not out.exists()
    train(tiny_campus, tiny_config(), out)
    full, _, full_extra = load_checkpoint(trained)
    resumed, _, extra = load_checkpoint(out)
    assert extra["history"] == full_extra["history"]
    for (k, a), b in zip(full.state_dict().items(), resumed.state_dict().values()):
        assert torch.equal(a, b), k
    # complete: a rerun returns at once; another config refuses the state
    assert train(tiny_campus, tiny_config(), out, progress=_StopAt("transfer epoch 1/2")) == out
    with pytest.raises(ConfigError, match="different training config or dataset"):
        train(tiny_campus, tiny_config(descriptor_stage={"lr": 0.01}), out)


def test_baseline_skips_the_transfer_stage(tiny_campus, run_dir):
    config = load_train_config("tiny")
    config = config.model_copy(
        update={
            "model": config.model.model_copy(update={"name": "netvlad"}),
            "descriptor_stage": config.descriptor_stage.model_copy(update={"epochs": 1}),
        }
    )
    _, model_config, extra = load_checkpoint(train(tiny_campus, config, run_dir / "nv.pt"))
    assert model_config.name == "netvlad"
    assert extra["epochs"] == {"transfer": 0, "descriptor": 1, "image": 0}
    assert {h["stage"] for h in extra["history"]} == {"descriptor"}
