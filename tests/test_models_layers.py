"""Equirect building blocks: the local-contrast input normalization; images at 2x the ranges."""

import pytest
import torch

from i3dslam.models import get_model, tiny_model_config
from i3dslam.models.errors import ModelError
from i3dslam.models.layers import LocalContrastNorm


def test_local_contrast_norm_removes_gain_offset_and_colour_cast():
    torch.manual_seed(0)
    norm = LocalContrastNorm(sigma_px=4.0, eps=1e-4)
    grey = torch.rand(2, 1, 32, 64).expand(2, 3, 32, 64)
    out = norm(grey)
    assert out.shape == (2, 1, 32, 64)
    assert abs(float(out.mean())) < 0.1 and 0.5 < float(out.std()) < 1.5
    # A darker, offset, tinted version of the same scene (its luminance an affine function
    # of the original's) gives the same normalized input.
    tinted = 0.2 * grey * torch.tensor([1.0, 0.9, 0.7]).reshape(1, 3, 1, 1) + 0.05
    assert torch.allclose(norm(tinted), out, atol=0.02)


def test_local_contrast_norm_commutes_with_yaw():
    x = torch.rand(1, 3, 32, 64)
    norm = LocalContrastNorm()
    assert torch.allclose(norm(torch.roll(x, 9, dims=3)), torch.roll(norm(x), 9, dims=3), atol=1e-6)


def test_model_with_normalized_image_input():
    config = tiny_model_config("i3dloc")
    config = config.model_copy(
        update={"transfer": config.transfer.model_copy(update={"input_norm": "local_contrast"})}
    )
    model = get_model(config).eval()
    x = torch.rand(2, 3, 64, 64)
    with torch.no_grad():
        d = model.describe_images(x)
        d_dark = model.describe_images(0.1 * x)  # gain: (nearly) no effect
    assert torch.allclose(d.norm(dim=1), torch.ones(2), atol=1e-5)
    assert float((d - d_dark).norm(dim=1).max()) < 0.05


@pytest.mark.parametrize("input_norm", ["none", "local_contrast"])
def test_images_at_twice_the_range_size(input_norm):
    config = tiny_model_config("i3dloc")
    transfer = config.transfer.model_copy(update={"image_scale": 2, "input_norm": input_norm})
    model = get_model(config.model_copy(update={"transfer": transfer})).eval()
    assert model.image_shape == (3, 2 * config.height, 2 * config.width)
    x = torch.rand(1, *model.image_shape)
    with torch.no_grad():
        d, y_hat = model.describe_images_and_ranges(x)
        d_rot, y_rot = model.describe_images_and_ranges(torch.roll(x, 8, dims=3))
        assert y_hat.shape == (1, *model.range_shape)
        # 8 image columns are 4 range columns: yaw equivariance holds across the scales
        assert torch.allclose(torch.roll(y_hat, 4, dims=3), y_rot, atol=1e-5)
        assert torch.allclose(d, d_rot, atol=1e-4)
        with pytest.raises(ModelError, match="images: expected"):
            model.describe_images(torch.rand(1, *model.range_shape[1:]).expand(1, 3, -1, -1))
