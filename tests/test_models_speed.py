"""The fast inference and training paths compute what the network computed before them.

``data/speed_reference.npz`` holds descriptors of the shipped checkpoints and one training
step's losses and gradients from the code before the speed work
(``data/make_speed_reference.py``): the same checkpoint files must give the same numbers.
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
    # batch 1 takes the same path as a batch
    with torch.inference_mode():
        one = model.describe_images(x[2:3])
    assert np.abs(one.numpy() - ref[f"{name}/images"][2:3]).max() <= 1e-4


def test_training_step_gives_the_same_losses_and_gradients(ref):
    model, _, _ = load_checkpoint(reference.CHECKPOINTS / "i3dloc_general.pt")
    got = reference.training_step(model)
    want = {k.removeprefix("step/"): v for k, v in ref.items() if k.startswith("step/")}
    assert got.keys() == want.keys()
    for k, v in want.items():
        tol = 1e-4 if "/grad/" in k else 1e-5
        assert np.abs(got[k] - v).max() <= tol, k
