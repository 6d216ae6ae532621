"""torchrun / DDP: two gloo ranks agree after a step; one rank matches the plain trainer."""

from __future__ import annotations

import os
import socket
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.multiprocessing as mp

from i3dslam.models import load_checkpoint
from i3dslam.train import load_train_config, train
from i3dslam.train.distributed import setup, teardown
from i3dslam.train.trainer import Trainer
from i3dslam.train.worlds import synthetic_world


def tiny_config(negatives: str = "sampled"):
    c = load_train_config("tiny")
    return c.model_copy(
        update={
            "transfer_stage": c.transfer_stage.model_copy(
                update={"epochs": 1, "samples_per_epoch": 8}
            ),
            "descriptor_stage": c.descriptor_stage.model_copy(
                update={"epochs": 2, "samples_per_epoch": 8}
            ),
            "tuples": c.tuples.model_copy(update={"negatives": negatives}),
        }
    )


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env(rank: int, world_size: int, port: int) -> None:
    os.environ.update(
        MASTER_ADDR="127.0.0.1",
        MASTER_PORT=str(port),
        RANK=str(rank),
        WORLD_SIZE=str(world_size),
        LOCAL_RANK=str(rank),
    )


def _one_step_worker(rank: int, world_size: int, port: int, out: str) -> None:
    """Each rank: one stage-1 and one stage-2 step on its own tuples; saves its weights."""
    _env(rank, world_size, port)
    torch.set_num_threads(1)
    ranks, device = setup("cpu")
    config = tiny_config("in_batch")
    trainer = Trainer(config, synthetic_world(32, 4, seed=1), torch.device(device), ranks)
    trainer.transfer_epoch(lambda n=1: None)
    trainer.descriptor_epoch(lambda n=1: None)
    torch.save(trainer.model.state_dict(), Path(out) / f"rank{rank}.pt")
    teardown(ranks)


def _train_worker(rank: int, world_size: int, port: int, data: str, out: str) -> None:
    _env(rank, world_size, port)
    train(Path(data), tiny_config(), Path(out))


def test_two_gloo_ranks_hold_the_same_weights_after_a_step(tmp_path):
    mp.spawn(_one_step_worker, args=(2, _free_port(), str(tmp_path)), nprocs=2)
    w0, w1 = (torch.load(tmp_path / f"rank{r}.pt", weights_only=True) for r in (0, 1))
    torch.manual_seed(tiny_config().seed)  # the weights every rank started from
    start = Trainer(tiny_config(), synthetic_world(32, 4, seed=1), torch.device("cpu"))
    moved = 0
    for k, v in w0.items():
        assert torch.allclose(v, w1[k], atol=1e-6), k
        moved += not torch.allclose(v, start.model.state_dict()[k])
    assert moved > 10  # both stages changed the weights (and not just one layer)


def test_one_rank_under_ddp_matches_the_single_process_trainer(tmp_path):
    data = synthetic_world(32, 4, seed=2).save(tmp_path / "world_a.npz", "k")
    plain = train(data, tiny_config(), tmp_path / "plain" / "m.pt")
    mp.spawn(
        _train_worker, args=(1, _free_port(), str(data), str(tmp_path / "ddp" / "m.pt")), nprocs=1
    )
    a, _, extra_a = load_checkpoint(plain)
    b, _, extra_b = load_checkpoint(tmp_path / "ddp" / "m.pt")
    assert extra_b["world_size"] == 1 and len(extra_a["history"]) == len(extra_b["history"])
    for h_a, h_b in zip(extra_a["history"], extra_b["history"]):
        assert h_a["losses"] == pytest.approx(h_b["losses"], rel=1e-5)
    for (k, v), w in zip(a.state_dict().items(), b.state_dict().values()):
        assert torch.allclose(v, w, atol=1e-6), k


def test_per_rank_generators_differ_and_rank0_is_the_plain_one():
    from i3dslam.train.distributed import Ranks

    draws = [Ranks(rank=r, world_size=2).rng(0).integers(0, 10**9, 4) for r in (0, 1)]
    assert not np.array_equal(*draws)
    assert np.array_equal(draws[0], np.random.default_rng(0).integers(0, 10**9, 4))
