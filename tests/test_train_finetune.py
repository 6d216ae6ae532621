"""--init: a run starts from a checkpoint's weights; a checkpoint that does not fit is refused."""

from __future__ import annotations

import pytest
import torch

from i3dslam.config import SimConfig, load_preset
from i3dslam.errors import ConfigError, DataError
from i3dslam.models import get_model, save_checkpoint
from i3dslam.train import load_train_config
from i3dslam.train.finetune import best_on_validation, from_scratch_config
from i3dslam.train.sampler import TupleSampler
from i3dslam.train.trainer import Trainer, fit_model_config
from i3dslam.train.worlds import synthetic_world


def test_init_loads_the_checkpoint_weights(tmp_path):
    config = load_train_config("tiny")
    samples = synthetic_world(24, 4, seed=3)
    model_config = fit_model_config(config.model, len(samples.condition_names))
    torch.manual_seed(123)
    source = get_model(model_config)
    ckpt = save_checkpoint(tmp_path / "src.pt", source, model_config)
    trainer = Trainer(config, samples, torch.device("cpu"), init_ckpt=ckpt)
    assert trainer.initialized
    for (k, a), b in zip(source.state_dict().items(), trainer.model.state_dict().values()):
        assert torch.equal(a, b), k
    fresh = Trainer(config, samples, torch.device("cpu"))
    assert not torch.equal(fresh.model.head.convs[0].weight, source.head.convs[0].weight)


def test_init_keeps_all_but_the_condition_classifier_of_another_site(tmp_path):
    config = load_train_config("tiny")
    other = fit_model_config(config.model, 7)  # trained on 7 conditions, 4 here
    source = get_model(other)
    ckpt = save_checkpoint(tmp_path / "src.pt", source, other)
    trainer = Trainer(config, synthetic_world(24, 4, seed=3), torch.device("cpu"), init_ckpt=ckpt)
    assert torch.equal(trainer.model.head.convs[1].weight, source.head.convs[1].weight)
    assert trainer.model.transfer.condition_head.out_features == 4


def test_init_from_another_architecture_is_one_clear_error(tmp_path):
    config = load_train_config("tiny")
    other = config.model.model_copy(
        update={"spherical": config.model.spherical.model_copy(update={"channels": (4, 4)})}
    )
    ckpt = save_checkpoint(tmp_path / "src.pt", get_model(other), other)
    with pytest.raises(ConfigError, match=r"src.pt: --init checkpoint does not fit .*spherical"):
        Trainer(config, synthetic_world(24, 4, seed=3), torch.device("cpu"), init_ckpt=ckpt)


def _scored_checkpoint(path, score):
    config = fit_model_config(load_train_config("tiny").model, 4)
    extra = {} if score is None else {"val": {"score": score, "campus": score}}
    return save_checkpoint(path, get_model(config), config, extra)


def test_the_general_checkpoint_is_the_best_on_validation(tmp_path):
    low = _scored_checkpoint(tmp_path / "low.pt", 0.25)
    none = _scored_checkpoint(tmp_path / "none.pt", None)
    high = _scored_checkpoint(tmp_path / "high.pt", 0.31)
    assert best_on_validation([low, none, high]) == (high, 0.31)
    assert best_on_validation([none, low]) == (low, 0.25)  # unscored ranks last
    assert best_on_validation([none]) == (none, None)
    with pytest.raises(ConfigError, match="no candidate"):
        best_on_validation([])


def test_from_scratch_takes_the_finetune_run_at_the_general_learning_rates():
    finetune, general = load_train_config("finetune"), load_train_config("i3dloc_general")
    scratch = from_scratch_config(finetune, general)
    for stage in ("transfer_stage", "descriptor_stage"):
        assert getattr(scratch, stage).lr == getattr(general, stage).lr
        assert getattr(scratch, stage).epochs == getattr(finetune, stage).epochs
    assert scratch.model == finetune.model and scratch.tuples == finetune.tuples


def test_the_indoor_preset_has_tuples_in_a_building_where_the_outdoor_one_has_none():
    """A 16 m route (a multistory site's extent): no sample is 20 m from another."""
    building = synthetic_world(48, 3, size=8, n_rotations=4, seed=1)
    outdoor, indoor = load_train_config("finetune"), load_train_config("finetune_indoor")
    assert outdoor.model == indoor.model  # both fine-tune the general checkpoint
    with pytest.raises(DataError, match="no training tuples"):
        TupleSampler(building, outdoor.data.d_pos_m, outdoor.data.d_neg_m)
    sampler = TupleSampler(building, indoor.data.d_pos_m, indoor.data.d_neg_m)
    assert 0 < len(sampler.anchors) <= len(building)


def test_site_preset_evaluates_under_conditions_unseen_in_its_training():
    for world, preset in load_preset("sim", "site", SimConfig).worlds.items():
        assert preset.traversals.train and preset.traversals.eval, world
        assert not set(preset.traversals.train) & set(preset.traversals.eval), world
