"""Building blocks every model file uses: the MLP, a fast dropout, and the per-object normalisation."""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def fast_dropout(x: torch.Tensor, p: float) -> torch.Tensor:
    """Inverted dropout with ``p`` rounded to a multiple of 1/256; x: any shape.

    torch's CPU dropout draws one Bernoulli sample per element (bernoulli_ was a sizeable share of a training
    step); one 64-bit draw gives eight 8-bit uniforms, several times faster forward and backward. Same global
    generator.
    """
    n = x.numel()
    bits = torch.randint(-2**63, 2**63 - 1, ((n + 7) // 8,), dtype=torch.int64, device=x.device)
    cut = round(p * 256)
    keep = bits.view(torch.uint8)[:n].view(x.shape) >= cut
    return x * (keep.to(x.dtype) * (256 / (256 - cut)))


class FastDropout(nn.Module):
    """nn.Dropout with ``fast_dropout`` (identity in eval mode)."""

    def __init__(self, p: float):
        super().__init__()
        if not 0.0 <= p < 1.0:
            raise ValueError(f"FastDropout.p: got {p!r}, expected 0 <= p < 1")
        self.p = p

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return fast_dropout(x, self.p) if self.training and self.p > 0 else x

    def extra_repr(self) -> str:
        return f"p={self.p}"


def mlp(dims: list[int], dropout: float = 0.0, final_act: bool = False) -> nn.Sequential:
    """Linear layers ``dims[0] -> ... -> dims[-1]`` with ReLU (and dropout) between them.

    The last Linear has no activation unless ``final_act``; dropout only follows hidden activations.
    """
    layers: list[nn.Module] = []
    for i in range(len(dims) - 1):
        layers.append(nn.Linear(dims[i], dims[i + 1]))
        last = i == len(dims) - 2
        if not last or final_act:
            layers.append(nn.ReLU())
        if not last and dropout > 0:
            layers.append(FastDropout(dropout))
    return nn.Sequential(*layers)


def mlp_max(net: nn.Sequential, x: torch.Tensor, dim: int) -> torch.Tensor:
    """``net(x).max(dim=dim).values`` for an ``mlp`` whose last layer is a Linear, with that layer's bias added
    after the max: max_k(W h_k + b) = max_k(W h_k) + b, since rounding is monotonic. It skips the bias copy into
    every point's output and sums the bias gradient over the pooled rows only (a per-point MLP's output is its
    largest tensor). Bits: the bias is added after the matmul instead of inside it (last-ulp differences).
    """
    last = net[-1]
    if not isinstance(last, nn.Linear) or last.bias is None:
        return _max(net(x), dim)
    for layer in net[:-1]:
        x = layer(x)
    return _max(F.linear(x, last.weight), dim) + last.bias


def _max(x: torch.Tensor, dim: int) -> torch.Tensor:
    """``x.max(dim).values``, the same values. With autograd, max(): its backward scatters to the argmax where
    amax's builds a tie mask (slower). Without, amax(): it tracks no indices, several times faster forward on a
    (K, 16, 16, 128) patch tensor reduced over its neighbours (dim 2)."""
    if torch.is_grad_enabled() and x.requires_grad:
        return x.max(dim=dim).values
    return x.amax(dim=dim)


def normalise_objects(points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Centre each object at its centroid and scale it to unit radius.

    points: (K, P, 3) scan coordinates -> (q (K, P, 3) with max |q| = 1, log_scale (K, 1) log metres).
    Scale is removed so the encoder learns shape; log_scale is handed back as a separate (yaw-invariant) cue.
    """
    centred = points - points.mean(dim=1, keepdim=True)
    scale = centred.norm(dim=-1).amax(dim=1).clamp_min(1e-6)
    return centred / scale[:, None, None], scale.log()[:, None]
