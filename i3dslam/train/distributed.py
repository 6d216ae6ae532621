"""``torchrun`` support: one process per rank, gradients averaged by DistributedDataParallel.

``i3dslam train`` runs unchanged under ``torchrun --nproc-per-node N``: torchrun sets
``RANK``, ``WORLD_SIZE``, ``LOCAL_RANK`` and the rendezvous address, ``setup`` joins the
process group (gloo on CPU, nccl on CUDA, device ``cuda:LOCAL_RANK``). Every rank draws its
own share of the tuples from a rank-derived seed; rank 0 alone writes the sample cache,
checkpoints, logs and progress. Without torchrun's variables nothing changes (one process).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import torch
import torch.distributed as dist
from torch import nn
from torch.nn.parallel import DistributedDataParallel


@dataclass(frozen=True)
class Ranks:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    owns_group: bool = False  # setup joined it, teardown leaves it

    @property
    def active(self) -> bool:
        return dist.is_available() and dist.is_initialized()

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    def rng(self, seed: int) -> np.random.Generator:
        """Rank 0 draws exactly what a single-process run draws; rank r from (seed, r)."""
        return np.random.default_rng(seed if self.rank == 0 else [seed, self.rank])

    def barrier(self) -> None:
        if self.active:
            dist.barrier()

    def wrap(self, module: nn.Module, ignore: list[str] | None = None) -> nn.Module:
        """``module`` as a ``DistributedDataParallel`` (when distributed), its state
        broadcast from rank 0; parameters named in ``ignore`` are left out of the gradient
        averaging (they are another optimizer's, stepped through another wrapper)."""
        if not self.active:
            return module
        if ignore:
            DistributedDataParallel._set_params_and_buffers_to_ignore_for_model(module, ignore)
        device = next(module.parameters()).device
        ids = [device.index] if device.type == "cuda" else None
        return DistributedDataParallel(module, device_ids=ids, find_unused_parameters=True)


def setup(device: str) -> tuple[Ranks, str]:
    """Join the process group when torchrun started us; returns the ranks and the device
    this rank uses (``cuda`` -> ``cuda:LOCAL_RANK``)."""
    if "WORLD_SIZE" not in os.environ or "RANK" not in os.environ:
        return Ranks(), device
    rank, world_size = int(os.environ["RANK"]), int(os.environ["WORLD_SIZE"])
    local_rank = int(os.environ.get("LOCAL_RANK", 0))
    ranks = Ranks(rank, world_size, local_rank, owns_group=not dist.is_initialized())
    cuda = torch.device(device).type == "cuda"
    if cuda:
        device = f"cuda:{local_rank}"
        torch.cuda.set_device(local_rank)
    if ranks.owns_group:
        dist.init_process_group("nccl" if cuda else "gloo", rank=rank, world_size=world_size)
    return ranks, device


def teardown(ranks: Ranks) -> None:
    if ranks.active:
        dist.barrier()
        if ranks.owns_group:
            dist.destroy_process_group()
