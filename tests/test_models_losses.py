"""Losses: finite values and gradients where they belong; L_Domain can be minimized."""

import pytest
import torch
import torch.nn.functional as F

from i3dslam.models import LossConfig, get_model, tiny_model_config
from i3dslam.models.losses import (
    distance,
    domain_loss,
    gan_discriminator_loss,
    gan_generator_loss,
    joint_loss,
    mi_triplet_loss,
    transfer_loss,
    triplet_hinge,
    view_loss,
)

B, H, W = 3, 64, 64


def _unit(*shape: int) -> torch.Tensor:
    return F.normalize(torch.randn(*shape), dim=-1)


def _batch(seed: int = 0):
    """Smooth random "places" (uniform noise would give all-alike descriptors) and paired ranges."""
    g = torch.Generator().manual_seed(seed)
    x = F.interpolate(torch.rand(B, 3, 4, 8, generator=g), size=(H, W), mode="bilinear")
    y = x.mean(dim=1, keepdim=True) ** 2
    labels = torch.randint(0, 3, (B,), generator=g)
    return x, y, labels


def _tuple_losses(model, x, y, config):
    """L_Domain and L_View of a toy tuple: rotated = yaw-shifted, negatives = other places."""
    d_img, d_lidar = model.describe_images(x), model.describe_ranges(y)
    d_rot = model.describe_images(torch.roll(x, 16, dims=-1))[:, None]
    d_neg_img, d_neg_lidar = d_img.roll(1, 0)[:, None], d_lidar.roll(1, 0)[:, None]
    domain = domain_loss(d_img, d_lidar, None, d_neg_lidar, config.margin_domain_same)
    view = view_loss(d_img, d_rot, None, d_neg_img, config.margin_rot, config.margin_pos)
    return domain, view


def test_triplet_hinge_and_distance():
    a = _unit(3, 8)
    assert torch.allclose(distance(a, a[:, None]), torch.full((3, 1), 1e-6), atol=1e-6)
    # positives = anchor, negatives = -anchor (d = 2): no loss below margin 2
    assert triplet_hinge(a, a[:, None], -a[:, None], margin=1.0) == 0
    assert torch.isclose(triplet_hinge(a, -a[:, None], a[:, None], margin=0.5), torch.tensor(2.5))
    with pytest.raises(ValueError, match="B x P x D"):
        distance(a, a)


def test_view_and_domain_losses_shapes_and_values():
    a, rot, pos, neg = _unit(2, 8), _unit(2, 3, 8), _unit(2, 4, 8), _unit(2, 5, 8)
    v = view_loss(a, rot, pos, neg, 0.5, 1.0)
    d = domain_loss(a, _unit(2, 8), pos, neg, 0.5, 1.0)
    assert v.ndim == 0 and d.ndim == 0 and v > 0 and d > 0
    assert view_loss(a, None, None, neg) == 0


def test_gan_losses():
    ones, zeros = torch.ones(2, 1, 4, 4), torch.zeros(2, 1, 4, 4)
    assert gan_generator_loss(ones, "lsgan") == 0
    assert gan_discriminator_loss(ones, zeros, "lsgan") == 0
    big = 20 * ones
    assert gan_discriminator_loss(big, -big, "bce") < 1e-6
    assert gan_generator_loss(-big, "bce") > 10  # non-saturating: strong signal when fooled badly
    with pytest.raises(ValueError):
        gan_generator_loss(ones, "wgan")


def test_mi_loss_needs_one_shape():
    z = torch.randn(2, 4, 16, 16)
    assert mi_triplet_loss(z, z, -z, 0.5) == 0  # d(z, z) = 0, d(z, -z) = 2
    with pytest.raises(ValueError, match="one shape"):
        mi_triplet_loss(z, z, z[:, :2])


def test_joint_loss_finite_with_gradients_everywhere():
    torch.manual_seed(0)
    model = get_model(tiny_model_config("i3dloc"))
    config = LossConfig()
    x, y, labels = _batch()
    terms = transfer_loss(model.transfer_forward(x, y), x, y, labels, config)
    assert set(terms) == {"recon", "gan", "mi", "condition", "total"}
    domain, view = _tuple_losses(model, x, y, config)
    loss = joint_loss(terms["total"], domain, view, config)
    assert torch.isfinite(loss)
    loss.backward()
    for pname, p in model.named_parameters():
        if pname.startswith("transfer.discriminator"):
            continue
        assert p.grad is not None, pname
        assert torch.isfinite(p.grad).all(), pname


def test_discriminator_loss_reaches_only_the_discriminator():
    torch.manual_seed(0)
    model = get_model(tiny_model_config("i3dloc"))
    x, y, _ = _batch()
    y_hat = model.transfer.image_to_range(x).detach()
    loss = gan_discriminator_loss(model.discriminate(y), model.discriminate(y_hat), "lsgan")
    loss.backward()
    disc = {id(p) for p in model.discriminator_parameters()}
    for pname, p in model.named_parameters():
        if id(p) in disc:
            assert p.grad is not None and torch.isfinite(p.grad).all(), pname
        else:
            assert p.grad is None, pname


def test_ablation_terms():
    torch.manual_seed(0)
    model = get_model(tiny_model_config("i3dloc"))
    x, y, labels = _batch()
    out = model.transfer_forward(x, y)
    expected = {
        "recon": {"recon"},
        "recon_gan": {"recon", "gan"},
        "recon_gan_mi": {"recon", "gan", "mi"},
        "full": {"recon", "gan", "mi", "condition"},
    }
    for terms, keys in expected.items():
        got = transfer_loss(out, x, y, labels, LossConfig(transfer_terms=terms))
        assert set(got) == keys | {"total"} and torch.isfinite(got["total"])
    recon_only = transfer_loss(out, x, None, None, LossConfig(transfer_terms="recon"))
    recon_only["total"].backward()
    assert model.transfer.condition_head.weight.grad is None
    with pytest.raises(ValueError, match="condition_labels"):
        transfer_loss(out, x, y, None, LossConfig())


def test_mini_optimization_lowers_domain_loss():
    torch.manual_seed(0)
    model = get_model(tiny_model_config("i3dloc"))
    x, y, _ = _batch(seed=1)
    optim = torch.optim.Adam(model.generator_parameters(), lr=1e-2)

    def loss_fn():
        d_img, d_lidar = model.describe_images(x), model.describe_ranges(y)
        return domain_loss(d_img, d_lidar, None, d_lidar.roll(1, 0)[:, None], 0.5)

    first = float(loss_fn().detach())
    for _ in range(6):
        optim.zero_grad()
        loss = loss_fn()
        loss.backward()
        optim.step()
    assert float(loss_fn().detach()) < 0.7 * first
