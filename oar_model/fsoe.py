"""Frame-Stable Object Encoder: a lean, from-scratch encoder exactly invariant to yaw (rotation about +z).

In the spirit of RI-MAE, cut down to what trains on 2 CPU cores:

1. centre each object at its centroid and scale to unit radius (``normalise_objects``); z is never mixed
   with x/y, so height and handedness survive;
2. farthest-point sampling in 3D with a deterministic, yaw-invariant start (the point farthest from the
   vertical axis) and yaw-invariant tie-breaking (height, then spread) -- never by point index;
3. k nearest neighbours per patch centre (nearest, not ball-query-first-k, so point order does not matter);
4. each patch expressed in a yaw-only local frame: radial direction u from the vertical axis to the patch
   centre, tangent t = z x u, and z;
5. a shared MLP + max-pool per patch, plus an embedding of the centre's (radius, height);
6. a small transformer over patches whose attention bias comes from pairwise invariants (the offset between
   centres in the first patch's frame, and the cos/sin of the angle between the two frames);
7. max + mean pool over patches, the log scale appended, and the projection W_p to ``out_dim``.

Every input to a learned layer is a dot/cross product of yaw-equivariant vectors or a z value, so the output
is invariant up to float rounding. The hard choices (FPS, kNN) are discontinuous only at exact ties, which
randomly sampled surfaces do not produce.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from oar_model.layers import mlp, mlp_max, normalise_objects

# Below this radius (objects have unit radius) a direction in the xy plane is numerically meaningless.
_AXIS_EPS = 1e-4


def lex_argmax(keys: list[torch.Tensor], rtol: float = 1e-5) -> torch.Tensor:
    """Index of the maximum of ``keys[0]`` along the last axis; near-ties go to ``keys[1]``, then ``keys[2]``...

    keys: each (K, P) -> (K,) int64. Values within ``rtol`` of the maximum count as tied, so exact ties that
    rounding would split differently in two frames are decided by the next (invariant) key; only a tie in every
    key falls back to the lowest index, and then the candidates are interchangeable by symmetry.
    """
    mask = None
    for key in keys:
        masked = key if mask is None else key.masked_fill(~mask, -math.inf)
        top = masked.amax(dim=-1, keepdim=True)
        near = masked >= top - rtol * top.abs() - 1e-12
        mask = near if mask is None else mask & near
        # Once every row has one candidate the later keys cannot change it (the candidate is its own masked
        # maximum): stop. In FPS that is nearly always after the first key, so most of the loop's kernels go.
        if not bool((mask.sum(dim=-1) > 1).any()):
            break
    return mask.to(torch.uint8).argmax(dim=-1)


def pairwise_sq_dist(q: torch.Tensor) -> torch.Tensor:
    """q: (K, P, 3) -> (K, P, P) squared distances, summed per coordinate.

    Exact differences (not the |a|^2 + |b|^2 - 2ab expansion, whose rounding would differ between frames
    more), one coordinate at a time: faster than broadcasting a (K, P, P, 3) tensor, which it never builds.
    """
    dist = (q[:, :, None, 0] - q[:, None, :, 0]).square_()
    for c in (1, 2):
        dist.add_((q[:, :, None, c] - q[:, None, :, c]).square_())
    return dist


def farthest_point_sample(q: torch.Tensor, n: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Deterministic yaw-invariant FPS.

    q: (K, P, 3) normalised points -> (centres (K, n) int64 point indices, sq_dist (K, P, P)).
    Starts at the point farthest from the vertical axis (ties: highest, then most spread out).
    """
    sq_dist = pairwise_sq_dist(q)
    radius = q[..., :2].norm(dim=-1)
    height = q[..., 2]
    rows = torch.arange(q.shape[0], device=q.device)
    current = lex_argmax([radius, height, sq_dist.mean(dim=-1)])
    chosen = [current]
    min_dist = sq_dist[rows, current]
    for _ in range(n - 1):
        current = lex_argmax([min_dist, height, radius])
        chosen.append(current)
        min_dist = torch.minimum(min_dist, sq_dist[rows, current])
    return torch.stack(chosen, dim=1), sq_dist


def group_patches(q: torch.Tensor, n_patches: int, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    """FPS centres and their k nearest neighbours (the centre included).

    q: (K, P, 3) -> (centres (K, G, 3), neighbours (K, G, k, 3)).
    """
    with torch.no_grad():
        centre_idx, sq_dist = farthest_point_sample(q, n_patches)
        rows = torch.arange(q.shape[0], device=q.device)[:, None]
        nn_idx = sq_dist[rows, centre_idx].topk(k, dim=-1, largest=False).indices  # (K, G, k)
    centres = q[rows, centre_idx]
    neighbours = q[rows[:, :, None], nn_idx]
    return centres, neighbours


def yaw_frames(centres: torch.Tensor, neighbours: torch.Tensor) -> torch.Tensor:
    """Radial unit direction u (K, G, 2) of each patch's local frame.

    centres: (K, G, 3), neighbours: (K, G, k, 3). Normally u points from the vertical axis to the centre.
    A centre on the axis has no such direction: then u follows the patch's own mean neighbour offset, and if
    that vanishes too, the direction of the first FPS centre (the point farthest from the axis). If the whole
    object lies on the axis, x/y are zero everywhere and any frame gives the same features; (1, 0) is used.
    All candidates rotate with the object, so the choice stays yaw-equivariant.
    """
    centre_xy = centres[..., :2]
    mean_offset = (neighbours[..., :2] - centre_xy[:, :, None, :]).mean(dim=2)
    first_xy = centre_xy[:, :1, :].expand_as(centre_xy)
    u = torch.zeros_like(centre_xy)
    u[..., 0] = 1.0
    for candidate in (first_xy, mean_offset, centre_xy):  # lowest priority first
        length = candidate.norm(dim=-1, keepdim=True)
        u = torch.where(length > _AXIS_EPS, candidate / length.clamp_min(_AXIS_EPS), u)
    return u


def to_frame(vec: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """Express 3D vectors in the yaw-only frame (u, z x u, z).

    vec: (..., 3), u: (..., 2) broadcastable -> (..., 3).
    """
    along = vec[..., 0] * u[..., 0] + vec[..., 1] * u[..., 1]
    across = vec[..., 1] * u[..., 0] - vec[..., 0] * u[..., 1]
    return torch.stack([along, across, vec[..., 2]], dim=-1)


def patch_invariants(q: torch.Tensor, n_patches: int, k: int) -> dict[str, torch.Tensor]:
    """All yaw-invariant inputs of the encoder.

    q: (K, P, 3) normalised -> local (K, G, k, 3) neighbour offsets in the patch frame; position (K, G, 2)
    centre radius and height; pair (K, G, G, 6) for patches a (row), b (column): offset c_b - c_a in a's frame,
    its length, and cos/sin of the angle from u_a to u_b.
    """
    centres, neighbours = group_patches(q, n_patches, k)
    u = yaw_frames(centres, neighbours)
    local = to_frame(neighbours - centres[:, :, None, :], u[:, :, None, :])
    position = torch.stack([centres[..., :2].norm(dim=-1), centres[..., 2]], dim=-1)
    offset = centres[:, None, :, :] - centres[:, :, None, :]
    u_a, u_b = u[:, :, None, :], u[:, None, :, :]
    cos = (u_a * u_b).sum(dim=-1, keepdim=True)
    sin = (u_a[..., :1] * u_b[..., 1:] - u_a[..., 1:] * u_b[..., :1])
    pair = torch.cat([to_frame(offset, u_a), offset.norm(dim=-1, keepdim=True), cos, sin], dim=-1)
    return {"local": local, "position": position, "pair": pair}


class RelPosBlock(nn.Module):
    """Pre-LN transformer block over patches with an additive, per-head attention bias, through
    ``scaled_dot_product_attention`` with the bias as its float mask (nn.TransformerEncoderLayer's fused path
    returned NaN with float masks on this torch; `bench/step.py attention` times SDPA against the hand-written
    softmax attention it replaced).

    x: (K, G, D), bias: (K, H, G, G) -> (K, G, D).
    """

    def __init__(self, dim: int, heads: int):
        super().__init__()
        self.heads = heads
        self.norm1 = nn.LayerNorm(dim)
        self.qkv = nn.Linear(dim, 3 * dim)
        self.out = nn.Linear(dim, dim)
        self.norm2 = nn.LayerNorm(dim)
        self.ffn = mlp([dim, 2 * dim, dim])

    def forward(self, x: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
        n_obj, n_tok, dim = x.shape
        qkv = self.qkv(self.norm1(x)).view(n_obj, n_tok, 3, self.heads, dim // self.heads)
        q, k, v = qkv.permute(2, 0, 3, 1, 4).unbind(0)  # each (K, H, G, dh)
        mixed = F.scaled_dot_product_attention(q, k, v, attn_mask=bias)  # softmax(q k^T / sqrt(dh) + bias) v
        mixed = mixed.transpose(1, 2).reshape(n_obj, n_tok, dim)
        x = x + self.out(mixed)
        return x + self.ffn(self.norm2(x))


class FSOEncoder(nn.Module):
    """Yaw-invariant object encoder: points (K, P, 3) scan coordinates -> (K, out_dim)."""

    yaw_invariant = True  # OARModel.frame_invariant relies on it

    def __init__(self, out_dim: int, n_patches: int = 16, k: int = 16, dim: int = 128,
                 layers: int = 2, heads: int = 4):
        super().__init__()
        self.n_patches, self.k, self.heads = n_patches, k, heads
        self.point_mlp = mlp([3, 64, dim])
        self.position_mlp = mlp([2, 64, dim])
        self.bias_mlp = mlp([6, 32, heads * layers])
        self.blocks = nn.ModuleList(RelPosBlock(dim, heads) for _ in range(layers))
        self.norm = nn.LayerNorm(dim)
        self.proj = nn.Linear(2 * dim + 1, out_dim)  # W_p

    def invariants(self, points: torch.Tensor) -> dict[str, torch.Tensor]:
        """``patch_invariants`` of the normalised objects plus their ``log_scale`` (K, 1): all the encoder reads."""
        q, log_scale = normalise_objects(points)
        return patch_invariants(q, self.n_patches, self.k) | {"log_scale": log_scale}

    def encode_patches(self, inv: dict[str, torch.Tensor], keep: torch.Tensor | None = None) -> torch.Tensor:
        """Patch tokens (K, G', D) after the transformer and its final norm, from ``invariants``.

        keep: (K, G') patch indices per object, or None for all G: the transformer then sees only those patches
        (a masked view for pretraining, oar_model/pretrain.py). A subset of invariants stays invariant.
        """
        if keep is not None:
            rows = torch.arange(keep.shape[0], device=keep.device)[:, None]
            inv = {"local": inv["local"][rows, keep], "position": inv["position"][rows, keep],
                   "pair": inv["pair"][rows[:, :, None], keep[:, :, None], keep[:, None, :]]}
        tokens = mlp_max(self.point_mlp, inv["local"], dim=2) + self.position_mlp(inv["position"])
        n_obj, n_tok = tokens.shape[:2]
        biases = self.bias_mlp(inv["pair"]).view(n_obj, n_tok, n_tok, len(self.blocks), self.heads)
        biases = biases.permute(3, 0, 4, 1, 2).unbind(0)  # layers x (K, H, G, G); unbind: one stack backward
        for block, bias in zip(self.blocks, biases):
            tokens = block(tokens, bias)
        return self.norm(tokens)

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        inv = self.invariants(points)
        tokens = self.encode_patches(inv)
        pooled = torch.cat([tokens.max(dim=1).values, tokens.mean(dim=1), inv["log_scale"]], dim=-1)
        return self.proj(pooled)
