"""NetVLAD: unit descriptors, invariance to the order of positions."""

import pytest
import torch

from i3dslam.models.netvlad import NetVLAD


def test_output_is_l2_normalized():
    torch.manual_seed(0)
    for out_dim in (None, 12):
        vlad = NetVLAD(dim=6, clusters=5, out_dim=out_dim)
        d = vlad(torch.randn(3, 6, 4, 8))
        assert d.shape == (3, out_dim or 30)
        assert torch.allclose(d.norm(dim=1), torch.ones(3), atol=1e-6)


def test_invariant_to_permutation_of_positions():
    torch.manual_seed(0)
    vlad = NetVLAD(dim=6, clusters=5)
    features, weights = torch.randn(2, 40, 6), torch.rand(40)
    perm = torch.randperm(40)
    d = vlad.aggregate(features, weights)
    assert torch.allclose(vlad.aggregate(features[:, perm], weights[perm]), d, atol=1e-6)
    assert not torch.allclose(vlad.aggregate(features, weights.flip(0)), d, atol=1e-3)


def test_row_weights_match_flat_weights():
    torch.manual_seed(0)
    vlad = NetVLAD(dim=3, clusters=2)
    x, rows = torch.randn(1, 3, 4, 5), torch.rand(4)
    flat = vlad.aggregate(x.flatten(2).transpose(1, 2), rows.repeat_interleave(5))
    assert torch.allclose(vlad(x, rows), flat)


def test_bad_shapes_are_rejected():
    vlad = NetVLAD(dim=3, clusters=2)
    with pytest.raises(ValueError, match="B x N x 3"):
        vlad.aggregate(torch.randn(2, 5, 4))
    with pytest.raises(ValueError, match="weights"):
        vlad.aggregate(torch.randn(2, 5, 3), torch.rand(4))
