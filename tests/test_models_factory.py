"""get_model and the DescriptorModel contract: shapes, unit descriptors, input checks, for
i3dLoc and the baselines of ``i3dslam/models/baselines.py`` (i3d-Net, NetVLAD, two-branch)."""

import pytest
import torch
from pydantic import ValidationError

from i3dslam.models import ModelConfig, ModelError, SphericalConfig, get_model, tiny_model_config


@pytest.mark.parametrize("name", ["i3dloc", "i3dnet", "netvlad", "twobranch"])
def test_every_model_gives_unit_descriptors(name):
    torch.manual_seed(0)
    model = get_model(tiny_model_config(name)).eval()
    with torch.no_grad():
        d_img = model.describe_images(torch.rand(2, 3, 64, 64))
        d_lidar = model.describe_ranges(torch.rand(2, 1, 64, 64))
    assert d_img.shape == d_lidar.shape == (2, model.descriptor_dim)
    assert torch.allclose(d_img.norm(dim=1), torch.ones(2), atol=1e-5)
    assert model.has_transfer == (name in ("i3dloc", "i3dnet"))


def test_inputs_are_checked():
    model = get_model(tiny_model_config("twobranch"))
    with pytest.raises(ModelError, match="channels last"):
        model.describe_images(torch.rand(1, 64, 64, 3))
    with pytest.raises(ModelError, match=r"\[B x 1 x 64 x 64\]"):
        model.describe_ranges(torch.rand(1, 3, 64, 64))
    with pytest.raises(ModelError, match="dtype"):
        model.describe_images(torch.rand(1, 3, 64, 64, dtype=torch.float64))
    with pytest.raises(ModelError, match="tensor"):
        model.describe_images([[0.0]])


def test_config_validation():
    with pytest.raises(ValidationError, match="lmax"):
        ModelConfig(spherical=SphericalConfig(channels=(4,), lmax=(40,), grids=((32, 64),)))
    with pytest.raises(ValidationError, match="one entry per layer"):
        SphericalConfig(channels=(4, 8), lmax=(8,), grids=((32, 64),))
    with pytest.raises(ValidationError):
        ModelConfig(name="vgg")


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the no-CUDA message")
def test_cuda_without_gpu_is_a_clear_error():
    with pytest.raises(ModelError, match="CUDA is not available"):
        get_model(tiny_model_config("netvlad"), device="cuda")
