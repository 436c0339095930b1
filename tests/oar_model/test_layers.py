"""oar_model.layers: the MLP's structure, fast dropout, per-object normalisation."""
from __future__ import annotations

import pytest
import torch
from torch import nn

from oar_model.layers import FastDropout, mlp, normalise_objects

pytestmark = pytest.mark.usefixtures("single_thread")


def test_mlp_has_relu_and_dropout_between_layers_only():
    net = mlp([3, 5, 7, 2], dropout=0.25)
    kinds = [type(m).__name__ for m in net]
    assert kinds == ["Linear", "ReLU", "FastDropout", "Linear", "ReLU", "FastDropout", "Linear"]
    assert [m.out_features for m in net if isinstance(m, nn.Linear)] == [5, 7, 2]
    assert type(mlp([3, 4], final_act=True)[-1]).__name__ == "ReLU"


def test_normalise_objects_centres_and_scales_to_unit_radius():
    points = torch.tensor([[[1.0, 0.0, 0.0], [3.0, 0.0, 0.0]]])  # centroid (2, 0, 0), radius 1
    q, log_scale = normalise_objects(points)
    assert torch.allclose(q, torch.tensor([[[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]]))
    assert log_scale.shape == (1, 1) and log_scale.item() == pytest.approx(0.0)


def test_fast_dropout_refuses_p_outside_unit_interval():
    with pytest.raises(ValueError, match="0 <= p < 1"):
        FastDropout(1.0)


def test_fast_dropout_drops_p_and_keeps_the_mean():
    torch.manual_seed(0)
    drop = FastDropout(0.4)
    x = torch.ones(100_000)
    y = drop.train()(x)
    assert (y == 0).float().mean().item() == pytest.approx(0.4, abs=0.01)
    assert y.mean().item() == pytest.approx(1.0, abs=0.02)
    assert torch.equal(drop.eval()(x), x)




def test_mlp_max_equals_mlp_then_max_in_values_and_gradients():
    # The last Linear's bias is added after the max (max_k(W h_k + b) = max_k(W h_k) + b): same function.
    from oar_model.layers import mlp_max
    torch.manual_seed(0)
    net = mlp([3, 16, 32])
    x = torch.randn(5, 6, 7, 3)
    weights = torch.randn(5, 6, 32)
    plain = net(x).max(dim=2).values
    (plain * weights).sum().backward()
    grads = [p.grad.clone() for p in net.parameters()]
    net.zero_grad()
    pooled = mlp_max(net, x, dim=2)
    (pooled * weights).sum().backward()
    assert torch.allclose(pooled, plain, atol=1e-6)
    for got, want in zip((p.grad for p in net.parameters()), grads):
        assert torch.allclose(got, want, atol=1e-5)


def test_mlp_max_without_autograd_gives_the_same_bits():
    # No gradient to track (evaluation, prediction): amax instead of max, the same values bit for bit.
    from oar_model.layers import mlp_max
    torch.manual_seed(1)
    net = mlp([3, 16, 32])
    x = torch.randn(5, 6, 7, 3)
    with_grad = mlp_max(net, x, dim=2)
    assert with_grad.requires_grad
    with torch.no_grad():
        without = mlp_max(net, x, dim=2)
    assert not without.requires_grad and torch.equal(without, with_grad.detach())


def test_mlp_max_falls_back_when_the_mlp_ends_in_an_activation():
    from oar_model.layers import mlp_max
    net = mlp([3, 4], final_act=True)
    x = torch.randn(2, 5, 3)
    assert torch.equal(mlp_max(net, x, dim=1), net(x).max(dim=1).values)
