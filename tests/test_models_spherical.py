"""Spherical convolution: yaw equivariance of features, yaw invariance of descriptors."""

import torch
import torch.nn.functional as F

from i3dslam.models import get_model, tiny_model_config
from i3dslam.models.spherical import SphericalConv, SphericalNetVLAD, latitude_weights


def _rel_err(a: torch.Tensor, b: torch.Tensor) -> float:
    return float(((a - b).abs().max() / b.abs().max()).detach())


def test_conv_is_equivariant_to_column_shifts():
    torch.manual_seed(0)
    layer1 = SphericalConv(2, 3, (64, 64), (32, 64), lmax=16)
    layer2 = SphericalConv(3, 4, (32, 64), (16, 32), lmax=8)
    x = torch.randn(2, 2, 64, 64)
    x_shift = torch.roll(x, 8, dims=-1)
    f1, f1_shift = layer1(x), layer1(x_shift)
    assert f1.shape == (2, 3, 32, 64)
    assert _rel_err(f1_shift, torch.roll(f1, 8, dims=-1)) < 1e-5
    # coarser grid: 8 columns of 64 are 4 columns of 32
    assert _rel_err(layer2(f1_shift), torch.roll(layer2(f1), 4, dims=-1)) < 1e-5


def test_descriptor_is_yaw_invariant():
    torch.manual_seed(0)
    net = SphericalNetVLAD(1, (64, 64), [(4, 12, (32, 64)), (8, 8, (16, 32))], clusters=4)
    y, y_other = F.interpolate(torch.rand(6, 1, 8, 16), size=(64, 64), mode="bilinear").split(3)
    with torch.no_grad():
        d = net(y)
        assert torch.allclose(net(torch.roll(y, 8, dims=-1)), d, atol=1e-5)
        # half a column on the coarse 32-column grid: not exact, but far below other places
        d_one = net(torch.roll(y, 1, dims=-1))
        d_other = net(y_other)
    assert (d_one - d).norm(dim=1).max() < 0.4 * (d_other - d).norm(dim=1).min()


def test_full_i3dloc_image_descriptor_is_yaw_invariant():
    torch.manual_seed(0)
    model = get_model(tiny_model_config("i3dloc")).eval()
    x = torch.rand(2, 3, 64, 64)
    with torch.no_grad():
        d, d_shift = model.describe_images(x), model.describe_images(torch.roll(x, 8, dims=-1))
    assert torch.allclose(d, d_shift, atol=1e-5)


def test_latitude_weights_favour_the_equator():
    w = latitude_weights(16)
    assert w.shape == (16,) and abs(float(w.mean()) - 1) < 1e-6
    assert w[8] > w[1] > w[0] >= 0


def test_inference_operator_equals_the_transforms_and_follows_weight_updates():
    torch.manual_seed(3)
    for grid_in, grid_out, lmax in (((64, 64), (32, 64), 24), ((16, 32), (16, 32), 8)):
        conv = SphericalConv(4, 6, grid_in, grid_out, lmax)
        x = torch.randn(3, 4, *grid_in)
        with torch.no_grad():
            ref = conv.filter_transforms(x)
            assert torch.allclose(conv.filter_operator(x), ref, atol=1e-5)
            conv.weight.mul_(2.0)  # an optimizer step or a loaded state: rebuilt, not stale
            assert torch.allclose(conv.filter_operator(x), 2.0 * ref, atol=1e-5)
    conv.eval()
    with torch.no_grad():
        fast = conv(x)
    with torch.enable_grad():
        slow = conv(x)  # gradients wanted: the transforms themselves
    assert slow.requires_grad and torch.allclose(fast, slow.detach(), atol=1e-5)
