"""Write ``speed_reference.npz``: descriptors of the shipped checkpoints and one training
step's losses and gradients, as computed by the code before the speed work (commit 2774894).

``tests/test_models_speed.py`` checks that today's code gives the same numbers. The general
checkpoint's image branch (``image_encoder_blocks``) is newer than that code: its
descriptors come from this code's batch path, which the tests hold the batch-1 trace and
eager paths to. Regenerate only when the network's computation is meant to change, for the
checkpoints that changed (the other arrays are kept):

    .venv/bin/python tests/data/make_speed_reference.py i3dloc_general
    # in a worktree of 2774894, with this file copied there:
    .venv/bin/python tests/data/make_speed_reference.py i3dloc_small netvlad_small --step
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from i3dslam.models import load_checkpoint
from i3dslam.models.config import LossConfig
from i3dslam.train.steps import JointStep, TransferStep

CHECKPOINTS = Path(__file__).resolve().parents[2] / "i3dslam" / "checkpoints"
SHIPPED = ("i3dloc_small", "i3dloc_general", "netvlad_small")
STEP_CHECKPOINT = "i3dloc_small"  # the training-step reference's weights (2774894 builds them)
# the general preset's loss terms (configs/train/i3dloc_general.yaml)
LOSS = LossConfig(transfer_terms="recon_gan", weight_recon_range=5.0, weight_gan=0.02)
B, R, P = 4, 1, 1  # tuples of the training-step reference (in-batch negatives: N = 0)


def inputs(H: int, W: int, n: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Images ``[n x 3 x H x W]`` in [0, 1] and ranges ``[n x 1 x H x W]`` (30 % empty)."""
    rng = np.random.default_rng(seed)
    x = rng.random((n, 3, H, W), dtype=np.float32)
    y = rng.random((n, 1, H, W), dtype=np.float32) * (rng.random((n, 1, H, W)) > 0.3)
    return torch.from_numpy(x), torch.from_numpy(y.astype(np.float32))


def step_inputs(H: int, W: int, n_conditions: int):
    """The joint step's tuples, labels, in-batch negative mask and noise (seeded)."""
    T = B * (1 + R + P)
    x, y = inputs(H, W, T, seed=1)
    rng = np.random.default_rng(2)
    labels = torch.from_numpy(rng.integers(0, n_conditions, B))
    mask = torch.from_numpy(rng.random((B, B * (1 + P))) > 0.4)
    noise = torch.from_numpy(rng.random((B, B * (1 + P))))
    return x, y, labels, mask, noise


def training_step(model) -> dict[str, np.ndarray]:
    """Losses of both stages and the gradients of every parameter (train mode)."""
    model.train()
    H, W = model.height, model.width
    x, y, labels, mask, noise = step_inputs(H, W, model.transfer.condition_head.out_features)
    out = {}
    for name, step, args in (
        ("transfer", TransferStep(model, LOSS), (x[:B], y[:B], labels)),
        ("joint", JointStep(model, LOSS, n_neg=2), (x, y, labels, (B, R, P, 0), mask, noise)),
    ):
        model.zero_grad(set_to_none=True)
        total, terms, _ = step(*args)
        total.backward()
        out[f"{name}/total"] = total.detach().numpy()
        for k, v in terms.items():
            out[f"{name}/term/{k}"] = v.numpy()
        for k, p in model.named_parameters():
            if p.grad is not None:
                out[f"{name}/grad/{k}"] = p.grad.numpy().copy()
    return out


def main(names: list[str], step: bool) -> None:
    torch.set_num_threads(1)
    path = Path(__file__).with_name("speed_reference.npz")
    ref: dict[str, np.ndarray] = {}
    if path.is_file():
        with np.load(path) as f:
            ref = {k: f[k] for k in f.files}
    for name in names:
        model, _, _ = load_checkpoint(CHECKPOINTS / f"{name}.pt")
        x, y = inputs(model.height, model.width, 4, seed=0)
        with torch.inference_mode():
            ref[f"{name}/images"] = model.describe_images(x).numpy()
            ref[f"{name}/ranges"] = model.describe_ranges(y).numpy()
    if step:
        model, _, _ = load_checkpoint(CHECKPOINTS / f"{STEP_CHECKPOINT}.pt")
        ref = {k: v for k, v in ref.items() if not k.startswith("step/")}
        ref |= {f"step/{k}": v for k, v in training_step(model).items()}
    np.savez_compressed(path, **ref)
    print(f"wrote {path} ({len(ref)} arrays)")


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help=f"checkpoints to describe, of {SHIPPED}")
    parser.add_argument("--step", action="store_true", help="the training step's reference too")
    args = parser.parse_args()
    if unknown := set(args.names) - set(SHIPPED):
        parser.error(f"not shipped: {sorted(unknown)}")
    main(args.names, args.step)
