"""Stage 3: the image branch distilled onto the frozen range head; --init of the head only."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from i3dslam.models import get_model, load_checkpoint, save_checkpoint
from i3dslam.models.losses import distill_loss
from i3dslam.train import load_train_config
from i3dslam.train.trainer import Trainer, fit_model_config
from i3dslam.train.worlds import synthetic_world


def _image_stage_config(**stage):
    config = load_train_config("tiny")
    image = config.image_stage.model_copy(update={"samples_per_epoch": 48, "batch_size": 8} | stage)
    return config.model_copy(update={"image_stage": image})


def test_excluded_pairs_are_no_negatives():
    torch.manual_seed(0)
    desc_image = torch.nn.functional.normalize(torch.randn(4, 8), dim=1)
    desc_range = torch.nn.functional.normalize(torch.randn(4, 8), dim=1)
    excluded = torch.zeros(4, 4, dtype=torch.bool)
    excluded[0, 1] = excluded[2, 3] = True
    logits = desc_image @ desc_range.T / 0.1
    expected = []
    for i in range(4):
        keep = ~excluded[i]
        row = logits[i][keep]
        expected.append(torch.logsumexp(row, 0) - logits[i, i])
    loss = distill_loss(desc_image, desc_range, excluded, 0.1)
    assert torch.isclose(loss, torch.stack(expected).mean(), atol=1e-6)
    assert not torch.isclose(loss, distill_loss(desc_image, desc_range, excluded & False, 0.1))


def test_a_bank_target_picks_its_row_out_of_all():
    torch.manual_seed(1)
    desc_image = torch.nn.functional.normalize(torch.randn(3, 8), dim=1)
    bank = torch.nn.functional.normalize(torch.randn(10, 8), dim=1)
    target = torch.tensor([7, 0, 4])
    excluded = torch.zeros(3, 10, dtype=torch.bool)
    excluded[0, 6] = True
    logits = desc_image @ bank.T / 0.1
    expected = [
        torch.logsumexp(logits[i][~excluded[i]], 0) - logits[i, t] for i, t in enumerate(target)
    ]
    loss = distill_loss(desc_image, bank, excluded, 0.1, target)
    assert torch.isclose(loss, torch.stack(expected).mean(), atol=1e-6)


def test_all_samples_negatives_use_the_heads_rotation_zero_bank():
    config = _image_stage_config(negatives="all_samples", samples_per_epoch=96, lr=0.01)
    samples = synthetic_world(24, 4, seed=3)
    trainer = Trainer(config, samples, torch.device("cpu"))
    bank = trainer.range_bank()
    rows = np.arange(len(samples))
    y = torch.from_numpy(samples.range_batch(rows, np.zeros(len(rows), np.int64)))
    with torch.no_grad():
        assert torch.allclose(bank, trainer.model.head(y), atol=1e-5)
    losses = [
        np.mean([s["distill"] for s in trainer.image_epoch(lambda n: None)]) for _ in range(8)
    ]
    assert trainer.range_bank() is bank  # the head is frozen: described once
    # 96 samples an epoch: the loss is noisy from epoch to epoch, its trend is down
    assert np.mean(losses[-3:]) < losses[0] - 0.03


def test_image_stage_trains_only_the_image_to_range_path():
    config = _image_stage_config()
    samples = synthetic_world(24, 4, seed=3)
    trainer = Trainer(config, samples, torch.device("cpu"))
    before = {k: v.clone() for k, v in trainer.model.state_dict().items()}
    steps = trainer.image_epoch(lambda n: None)
    assert len(steps) == 6 and all(np.isfinite(s["total"]) for s in steps)
    after = trainer.model.state_dict()
    changed = {k for k in before if not torch.equal(before[k], after[k])}
    assert changed, "nothing trained"
    assert all(
        k.startswith(("transfer.image_encoder.", "transfer.range_decoder.")) for k in changed
    )
    assert any(k.startswith("transfer.range_decoder.") for k in changed)


def test_image_stage_lowers_its_loss():
    config = _image_stage_config(samples_per_epoch=96, lr=0.01)
    trainer = Trainer(config, synthetic_world(24, 4, seed=3), torch.device("cpu"))
    first = trainer.image_epoch(lambda n: None)
    for _ in range(3):
        last = trainer.image_epoch(lambda n: None)
    assert np.mean([s["total"] for s in last]) < np.mean([s["total"] for s in first])


def test_init_of_the_head_only_lets_the_transfer_differ(tmp_path):
    config = load_train_config("tiny")
    samples = synthetic_world(24, 4, seed=3)
    narrow = fit_model_config(config.model, len(samples.condition_names))
    torch.manual_seed(7)
    source = get_model(narrow)
    ckpt = save_checkpoint(tmp_path / "src.pt", source, narrow)
    wide_transfer = config.model.transfer.model_copy(
        update={"channels": (8, 16), "image_encoder_blocks": 3}
    )
    wide = config.model_copy(
        update={
            "model": config.model.model_copy(update={"transfer": wide_transfer}),
            "init_parts": "head",
        }
    )
    trainer = Trainer(wide, samples, torch.device("cpu"), init_ckpt=ckpt)
    for (k, a), b in zip(
        source.head.state_dict().items(), trainer.model.head.state_dict().values()
    ):
        assert torch.equal(a, b), k
    assert trainer.model.transfer.image_encoder.body[0][1].num_channels == 8  # its GroupNorm
    assert len(trainer.model.transfer.image_encoder.body) == 5
    with pytest.raises(Exception, match="does not fit"):  # all weights: the widths must agree
        Trainer(
            wide.model_copy(update={"init_parts": "all"}),
            samples,
            torch.device("cpu"),
            init_ckpt=ckpt,
        )


def test_deeper_image_encoder_keeps_yaw_equivariance():
    config = load_train_config("tiny").model
    transfer = config.transfer.model_copy(update={"image_encoder_blocks": 3})
    model = get_model(config.model_copy(update={"transfer": transfer})).eval()
    x = torch.rand(1, 3, 64, 64, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        y = model.transfer.image_to_range(x)
        y_shift = model.transfer.image_to_range(torch.roll(x, 8, dims=3))
    assert torch.allclose(torch.roll(y, 8, dims=3), y_shift, atol=1e-5)


def test_images_at_twice_the_range_size_train_on_pooled_samples(tmp_path):
    """A 2x-image model trains from samples stored at its image size (ranges pooled to half)
    and its checkpoint rebuilds it with the same inputs."""
    config = _image_stage_config()
    transfer = config.model.transfer.model_copy(update={"image_scale": 2})
    augment = config.augment.model_copy(
        update={"enabled": True, "fog_probability": 1.0, "relight_probability": 1.0}
    )
    config = config.model_copy(
        update={
            "model": config.model.model_copy(update={"transfer": transfer}),
            "augment": augment,  # its range-driven parts at the image's size
        }
    )
    H = config.model.height
    trainer = Trainer(config, synthetic_world(24, 4, size=2 * H, seed=3), torch.device("cpu"))
    assert trainer.model.image_shape == (3, 2 * H, 2 * H)
    assert trainer.model.range_shape == (1, H, H)
    steps = trainer.image_epoch(lambda n: None)
    assert steps and all(np.isfinite(s["total"]) for s in steps)
    ckpt = save_checkpoint(tmp_path / "x2.pt", trainer.model, trainer.model_config)
    model, _, _ = load_checkpoint(ckpt)
    assert model.image_shape == trainer.model.image_shape
