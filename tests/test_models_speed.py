"""The fast inference and training paths compute what the network computed before them.

``data/speed_reference.npz`` holds descriptors of the shipped checkpoints and one training
step's losses and gradients from the code before the speed work
(``data/make_speed_reference.py``): the same checkpoint files must give the same numbers, at
batch 1 through the frozen trace of ``i3dslam/models/traced.py`` and without it.
"""

import importlib.util
from pathlib import Path

import numpy as np
import pytest
import torch

from i3dslam.models import load_checkpoint

DATA = Path(__file__).with_name("data")
_spec = importlib.util.spec_from_file_location("speed_reference", DATA / "make_speed_reference.py")
reference = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(reference)


@pytest.fixture(scope="module")
def ref():
    with np.load(DATA / "speed_reference.npz") as f:
        return {k: f[k] for k in f.files}


@pytest.mark.parametrize("name", reference.SHIPPED)
def test_shipped_checkpoints_give_the_same_descriptors(ref, name):
    model, _, _ = load_checkpoint(reference.CHECKPOINTS / f"{name}.pt")
    x, y = reference.inputs(model.height, model.width, 4, seed=0)
    with torch.inference_mode():
        got = {"images": model.describe_images(x), "ranges": model.describe_ranges(y)}
    for kind, desc in got.items():
        assert np.abs(desc.numpy() - ref[f"{name}/{kind}"]).max() <= 1e-4, kind


@pytest.mark.parametrize("trace", [True, False])
@pytest.mark.parametrize("name", reference.SHIPPED)
def test_batch1_paths_give_the_same_descriptors(ref, name, trace):
    """Batch 1 (native convolutions; frozen trace or eager) as in the batch, under
    inference_mode and no_grad alike, and the range prediction of the same pass."""
    model, _, _ = load_checkpoint(reference.CHECKPOINTS / f"{name}.pt")
    model.trace_batch1 = trace
    x, y = reference.inputs(model.height, model.width, 4, seed=0)
    for mode in (torch.inference_mode, torch.no_grad):
        with mode():
            for i in (2, 3):
                d_x, range_pred = model.describe_images_and_ranges(x[i : i + 1])
                assert np.abs(d_x.numpy() - ref[f"{name}/images"][i]).max() <= 1e-4
                d_y = model.describe_ranges(y[i : i + 1])
                assert np.abs(d_y.numpy() - ref[f"{name}/ranges"][i]).max() <= 1e-4
                if range_pred is not None:
                    want = model.transfer.image_to_range(x[i : i + 1])
                    assert torch.allclose(range_pred, want, atol=1e-5)


def test_trace_follows_weight_updates():
    model, _, _ = load_checkpoint(reference.CHECKPOINTS / "i3dloc_general.pt")
    x = reference.inputs(model.height, model.width, 1, seed=3)[0]
    with torch.no_grad():
        before = model.describe_images(x)
        torch.manual_seed(0)
        weight = model.head.convs[1].weight
        weight.add_(0.5 * torch.randn_like(weight))  # in place, as an optimizer step
        after = model.describe_images(x)
        model.trace_batch1 = False
        eager = model.describe_images(x)
    assert (after - before).abs().max() > 1e-3
    assert torch.allclose(after, eager, atol=1e-5)


def test_training_step_gives_the_same_losses_and_gradients(ref):
    model, _, _ = load_checkpoint(reference.CHECKPOINTS / f"{reference.STEP_CHECKPOINT}.pt")
    got = reference.training_step(model)
    want = {k.removeprefix("step/"): v for k, v in ref.items() if k.startswith("step/")}
    assert got.keys() == want.keys()
    for k, v in want.items():
        tol = 1e-4 if "/grad/" in k else 1e-5
        assert np.abs(got[k] - v).max() <= tol, k
