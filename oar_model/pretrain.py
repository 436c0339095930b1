"""Self-supervised pretraining of FSOE: RI-MAE's latent prediction with an EMA teacher, on object points alone.

Per object the patches are split at random into a visible set (``1 - mask_ratio`` of them) and a masked set:

1. the teacher (an exponential moving average of the student) encodes every patch; its tokens, each channel
   normalised over the object's patches, are the targets (no gradient);
2. the student encodes only the visible patches (``FSOEncoder.encode_patches`` with ``keep``);
3. a one-block predictor places the student's tokens at their patches, a learned mask token plus an embedding of
   the patch's (radius, height) at each masked one, mixes them with attention biased by the pairwise invariants of
   all patches, and predicts the teacher's tokens of the masked patches; the loss is their mean squared error.

Every input is one of the encoder's yaw invariants, so the encoder stays exactly yaw-invariant whatever the
weights; labels are no input at all.
"""
from __future__ import annotations

import copy
import math

import torch
import torch.nn.functional as F
from torch import nn

from oar_data.registry import OBJECTIVES
from oar_model.fsoe import FSOEncoder, RelPosBlock
from oar_model.layers import mlp

# RI-MAE's teacher momentum, raised along a cosine from the first to the last step.
EMA_START, EMA_END = 0.99, 0.9996


def ema_momentum(step: int, total_steps: int) -> float:
    """The teacher's momentum at ``step`` of ``total_steps``: EMA_START rising to EMA_END along a half cosine."""
    t = min(1.0, step / max(1, total_steps - 1))
    return EMA_END - (EMA_END - EMA_START) * 0.5 * (1.0 + math.cos(math.pi * t))


def visible_count(n_patches: int, mask_ratio: float) -> int:
    """Patches the student sees: ``round(n_patches * (1 - mask_ratio))``, at least one, and one masked at least."""
    n = round(n_patches * (1.0 - mask_ratio))
    if not 1 <= n < n_patches:
        raise ValueError(f"mask_ratio = {mask_ratio!r} with {n_patches} patches leaves {n} visible; expected a ratio "
                         f"that leaves 1 to {n_patches - 1} visible")
    return n


class LatentPredictor(nn.Module):
    """One biased attention block from the student's visible tokens (and mask tokens) to all patches' tokens.

    forward(visible (K, V, D), keep (K, V), inv of all G patches) -> (K, G, out) predictions per patch, out = D
    (teacher tokens) by default.
    """

    def __init__(self, dim: int, heads: int, out: int | None = None):
        super().__init__()
        self.heads = heads
        self.mask_token = nn.Parameter(torch.zeros(dim))
        self.position_mlp = mlp([2, 64, dim])
        self.bias_mlp = mlp([6, 32, heads])
        self.block = RelPosBlock(dim, heads)
        self.norm = nn.LayerNorm(dim)
        self.head = nn.Linear(dim, out or dim)

    def forward(self, visible: torch.Tensor, keep: torch.Tensor, inv: dict[str, torch.Tensor]) -> torch.Tensor:
        position = self.position_mlp(inv["position"])  # (K, G, D)
        tokens = (self.mask_token + position).clone()
        rows = torch.arange(keep.shape[0], device=keep.device)[:, None]
        tokens[rows, keep] = visible + position[rows, keep]
        bias = self.bias_mlp(inv["pair"]).permute(0, 3, 1, 2)  # (K, H, G, G)
        return self.head(self.norm(self.block(tokens, bias)))


def chamfer(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Mean symmetric Chamfer distance (squared) between point sets a, b: (N, k, 3) each -> a scalar."""
    d = (a[:, :, None, :] - b[:, None, :, :]).square().sum(dim=-1)  # (N, k, k)
    return 0.5 * (d.min(dim=2).values.mean() + d.min(dim=1).values.mean())


class LatentPretrainer(nn.Module):
    """Student encoder + predictor, trained; the teacher is a frozen copy that ``update_teacher`` moves (used by
    the "latent" objective only)."""

    def __init__(self, encoder: FSOEncoder, mask_ratio: float, objective: str = "latent"):
        super().__init__()
        if not isinstance(encoder, FSOEncoder):
            raise TypeError(f"LatentPretrainer: got {type(encoder).__name__}; expected the FSOEncoder (fsoe)")
        if objective not in OBJECTIVES:
            raise ValueError(f"LatentPretrainer: objective {objective!r}; expected one of {OBJECTIVES}")
        self.encoder, self.objective = encoder, objective
        self.n_visible = visible_count(encoder.n_patches, mask_ratio)
        dim = encoder.norm.normalized_shape[0]
        self.predictor = LatentPredictor(dim, encoder.heads, None if objective == "latent" else 3 * encoder.k)
        self.teacher = copy.deepcopy(encoder).requires_grad_(False)

    def trained_parameters(self):
        """The student's and predictor's parameters (the teacher learns only through ``update_teacher``)."""
        return [p for name, p in self.named_parameters() if not name.startswith("teacher.")]

    def loss(self, points: torch.Tensor) -> torch.Tensor:
        """The objective over the masked patches of ``points`` (K, P, 3): the mean squared error of the predicted
        teacher tokens ("latent"), or the Chamfer distance of the predicted patch points ("reconstruct")."""
        inv = self.encoder.invariants(points)
        n_obj, n_patches = inv["position"].shape[:2]
        order = torch.rand(n_obj, n_patches, device=points.device).argsort(dim=1)
        keep, masked = order[:, :self.n_visible], order[:, self.n_visible:]
        rows = torch.arange(n_obj, device=points.device)[:, None]
        predicted = self.predictor(self.encoder.encode_patches(inv, keep), keep, inv)[rows, masked]
        if self.objective == "reconstruct":
            truth = inv["local"][rows, masked]  # (K, M, k, 3), in each patch's yaw frame
            return chamfer(predicted.reshape(truth.shape).flatten(0, 1), truth.flatten(0, 1))
        with torch.no_grad():
            self.teacher.eval()
            target = self.teacher.encode_patches(inv)
            # data2vec's target: each channel normalised over the object's patches, so that what is the same in
            # every patch (a collapsed teacher) is no target at all
            target = F.instance_norm(target.transpose(1, 2)).transpose(1, 2)
        return F.mse_loss(predicted, target[rows, masked])

    @torch.no_grad()
    def update_teacher(self, momentum: float) -> None:
        """teacher <- momentum * teacher + (1 - momentum) * student, parameter by parameter."""
        for t, s in zip(self.teacher.parameters(), self.encoder.parameters()):
            t.mul_(momentum).add_(s.detach(), alpha=1.0 - momentum)
