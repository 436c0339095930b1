"""OARModel: object encoder -> node GNN -> (one or two) relation pathways -> unified predicate logits."""
from __future__ import annotations

from collections.abc import Mapping

import torch
import torch.nn.functional as F
from torch import nn

from oar_data.descriptors import D_DEP_PLANAR
from oar_data.frames import CARDINAL, columns_permutation
from oar_model.config import ModelConfig
from oar_model.fsoe import FSOEncoder
from oar_model.graph import RelationGNN
from oar_model.layers import mlp
from oar_model.pointnet import PointNetEncoder

# Descriptors are metres and log ratios, O(1); they are fed raw. The clamp only keeps a degenerate log ratio
# (a near-zero extent) from saturating the first layer.
_DESCRIPTOR_CLAMP = 20.0


def turned_dep(d_dep: torch.Tensor) -> torch.Tensor:
    """d_dep (E, 7) in frame θ -> (4, E, 7): copy k is d_dep in frame θ + 90k°, exactly (its planar pairs rotated by
    integer factors: (x, y) -> (-y, x) per quarter turn; the yaw-invariant components are kept)."""
    copies = [d_dep]
    for _ in range(len(CARDINAL) - 1):
        prev = copies[-1]
        cols = list(prev.unbind(-1))
        for x, y in D_DEP_PLANAR:
            cols[x], cols[y] = -prev[:, y], prev[:, x]
        copies.append(torch.stack(cols, dim=-1))
    return torch.stack(copies)


def check_batch(batch: Mapping[str, torch.Tensor], n_points: int, dims: Mapping[str, int]) -> None:
    """Raise ValueError naming the key, its shape and the expected shape when the batch is malformed.

    points (K, n_points, 3); obj_batch (K,); edge_index (2, E); each descriptor in ``dims`` (E, dim).
    """
    def fail(key: str, expected: str) -> None:
        got = tuple(batch[key].shape) if key in batch else "missing"
        raise ValueError(f"batch[{key!r}]: got shape {got}, expected {expected}")

    for key in ("points", "obj_batch", "edge_index", *dims):
        if key not in batch:
            fail(key, "a tensor")
    points, edges = batch["points"], batch["edge_index"]
    if points.dim() != 3 or points.shape[1:] != (n_points, 3):
        fail("points", f"(K, {n_points}, 3)")
    if batch["obj_batch"].shape != (points.shape[0],):
        fail("obj_batch", f"({points.shape[0]},)")
    if edges.dim() != 2 or edges.shape[0] != 2 or edges.dtype != torch.int64:
        fail("edge_index", "(2, E) int64")
    for key, dim in dims.items():
        if batch[key].shape != (edges.shape[1], dim):
            fail(key, f"({edges.shape[1]}, {dim})")


class OARModel(nn.Module):
    """The OAR network with its ablation switches given as explicit arguments (see ``build_model``).

    node_keys: descriptors (concatenated) for the node GNN's edges; ind_keys / dep_keys: descriptors of the
    two relation pathways; ``dep_keys=None`` means a single, unspecialised pathway on ``ind_keys``;
    ``shared_gnn`` gives both pathways the same GNN weights; ``dep_head`` is ModelConfig's (a lifted head needs
    what ``frame_invariant`` calls "z_ind": only then does a turn of the observer reach the model as a turn of d_dep
    alone).
    forward(batch) -> obj_logits (K, n_classes), rel_logits (E, n_predicates) and, when specialised,
    z_ind, z_dep (E, hidden), aux_ind (E, n_ind), aux_dep (E, n_dep).
    """

    def __init__(self, encoder: nn.Module, *, hidden: int, n_points: int, n_classes: int, n_predicates: int,
                 n_dep: int, dims: Mapping[str, int], node_keys: tuple[str, ...], ind_keys: tuple[str, ...],
                 dep_keys: tuple[str, ...] | None, heads: int, dropout: float, shared_gnn: bool = False,
                 dep_head: str = "plain", dep_columns: tuple[int, ...] = (), pair_prior: bool = False):
        super().__init__()
        self.encoder = encoder
        self.n_points, self.dims = n_points, dict(dims)
        self.node_keys, self.ind_keys, self.dep_keys = node_keys, ind_keys, dep_keys
        width = lambda keys: sum(self.dims[k] for k in keys)  # noqa: E731
        projection = lambda keys: mlp([width(keys), hidden, hidden, hidden, hidden], dropout)  # noqa: E731
        self.phi_node = projection(node_keys)
        self.node_gnn = RelationGNN(hidden, heads, layers=2, final_edges=False)
        self.obj_head = mlp([hidden, hidden, n_classes], dropout)
        self.phi_ind = projection(ind_keys)
        self.gnn_ind = RelationGNN(hidden, heads, layers=2)
        n_paths = 1
        if dep_keys is not None:
            n_paths = 2
            self.phi_dep = projection(dep_keys)
            # shared_gnn: the ablation with one set of relation-GNN weights (the projections still differ)
            self.gnn_dep = self.gnn_ind if shared_gnn else RelationGNN(hidden, heads, layers=2)
            self.aux_ind = nn.Linear(hidden, n_predicates - n_dep)
            self.aux_dep = nn.Linear(hidden, n_dep)
        self.merge = mlp([n_paths * hidden, hidden, hidden], dropout, final_act=True)
        self.rel_cls = nn.Linear(hidden, n_predicates)
        self.dep_head = dep_head
        if dep_head != "plain":
            self._init_lifted(dep_columns, n_predicates)
        # ModelConfig.pair_prior: saved with the weights, filled by the trainer from its training labels, never
        # trained (a buffer, not a parameter: the optimiser and the training are those of the model without it).
        if pair_prior:
            self.register_buffer("pair_log_odds", torch.zeros(n_classes, n_classes, n_predicates))
        else:
            self.pair_log_odds = None

    def _init_lifted(self, dep_columns: tuple[int, ...], n_predicates: int) -> None:
        if "z_ind" not in self.frame_invariant or self.dep_keys != ("d_dep",) or len(dep_columns) != len(CARDINAL):
            raise ValueError(f"OARModel: dep_head {self.dep_head!r} needs a yaw-invariant encoder, node GNN and "
                             f"observer-independent pathway on d_ind, the dependent one on d_dep and four directional "
                             f"columns; got encoder {type(self.encoder).__name__}, keys {self.node_keys} / "
                             f"{self.ind_keys} / {self.dep_keys}, columns {dep_columns}")
        perms = [columns_permutation(t, dep_columns, n_predicates) for t in CARDINAL]
        # Copy k shows the scene turned by 90k°, where the relation that is p in frame θ is Π_90k(p): column
        # reads[k, j] of copy k is directional predicate j of frame θ. Frame θ + 90j's logits are frame θ's
        # re-indexed by turns[j] (the inverse of Π_90j on the columns). Not saved: derived from the config.
        reads = torch.tensor([[int(p[c]) for c in dep_columns] for p in perms])
        turns = torch.stack([torch.from_numpy(p).argsort() for p in perms])
        self.register_buffer("_dep_cols", torch.tensor(dep_columns), persistent=False)
        self.register_buffer("_reads", reads, persistent=False)
        self.register_buffer("_turns", turns, persistent=False)

    @property
    def specialized(self) -> bool:
        return self.dep_keys is not None

    def descriptors(self, batch: Mapping[str, torch.Tensor], keys: tuple[str, ...]) -> torch.Tensor:
        """(E, sum of dims) concatenation of the named descriptors, clamped."""
        return torch.cat([batch[k] for k in keys], dim=-1).clamp(-_DESCRIPTOR_CLAMP, _DESCRIPTOR_CLAMP)

    @property
    def frame_invariant(self) -> tuple[str, ...]:
        """Which intermediate results are the same in every observer frame, by construction of the switches:
        "nodes" (object encoding, node GNN, object logits) when the encoder is yaw-invariant and the node GNN
        reads only d_ind; also "z_ind" when the observer-independent pathway reads only d_ind."""
        if not getattr(self.encoder, "yaw_invariant", False) or set(self.node_keys) != {"d_ind"}:
            return ()
        return ("nodes", "z_ind") if set(self.ind_keys) == {"d_ind"} else ("nodes",)

    def _prepare(self, batch: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        needed = {k: self.dims[k] for k in {*self.node_keys, *self.ind_keys, *(self.dep_keys or ())}}
        check_batch(batch, self.n_points, needed)
        device = self.rel_cls.weight.device
        return {k: v.to(device) for k, v in batch.items() if isinstance(v, torch.Tensor)}

    def nodes(self, batch: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Object states h (K, hidden) and obj_logits (K, n_classes)."""
        batch = self._prepare(batch)
        src, dst = batch["edge_index"]
        z0 = self.encoder(batch["points"])
        h, _ = self.node_gnn(z0, self.phi_node(self.descriptors(batch, self.node_keys)), src, dst)
        return {"h": h, "obj_logits": self.obj_head(h)}

    def relations(self, nodes: Mapping[str, torch.Tensor], batch: Mapping[str, torch.Tensor],
                  z_ind: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """The relation pathways on top of ``nodes``: the outputs of ``forward``. ``z_ind`` (E, hidden), when
        given, is the observer-independent pathway's result already computed for this sub-graph batch."""
        batch = self._prepare(batch)
        src, dst = batch["edge_index"]
        h = nodes["h"]
        out = {"obj_logits": nodes["obj_logits"]}
        if z_ind is None:
            _, z_ind = self.gnn_ind(h, self.phi_ind(self.descriptors(batch, self.ind_keys)), src, dst)
        if not self.specialized:
            out["rel_logits"] = self.rel_cls(self.merge(z_ind))
            return out
        if self.dep_head != "plain":
            out.update(self._lifted(h, batch, z_ind)[0])
            return out
        _, z_dep = self.gnn_dep(h, self.phi_dep(self.descriptors(batch, self.dep_keys)), src, dst)
        out["rel_logits"] = self.rel_cls(self.merge(torch.cat([z_ind, z_dep], dim=-1)))
        out.update(z_ind=z_ind, z_dep=z_dep, aux_ind=self.aux_ind(z_ind), aux_dep=self.aux_dep(z_dep))
        return out

    def _merge_halves(self, z_ind: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, nn.Module]:
        """The merge's first Linear on [z_ind, z_dep] split as W_ind z_ind + b (returned, computed) and W_dep (to
        apply per z_dep), and the rest of the merge: the z_ind half is computed once for any number of z_dep."""
        head, tail = self.merge[0], self.merge[1:]
        if not isinstance(head, nn.Linear) or head.in_features != 2 * z_ind.shape[1]:
            raise TypeError(f"OARModel: merge starts with {head}; expected a Linear on [z_ind, z_dep]")
        w_ind, w_dep = head.weight.split(z_ind.shape[1], dim=1)
        return F.linear(z_ind, w_ind, head.bias), w_dep.contiguous(), tail

    def _lifted(self, h: torch.Tensor, batch: Mapping[str, torch.Tensor],
                z_ind: torch.Tensor) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
        """The lifted head: (outputs without obj_logits, z_dep of the four turns (4, E, hidden)). The dependent
        pathway runs once on the four turned copies of d_dep, as four disjoint copies of the graph."""
        src, dst = batch["edge_index"]
        copies = turned_dep(self.descriptors(batch, self.dep_keys))  # the clamp commutes with the turns
        n, (k, e) = len(copies), (h.shape[0], src.shape[0])
        shift = torch.arange(n, device=src.device).repeat_interleave(e) * k
        _, z = self.gnn_dep(h.repeat(n, 1), self.phi_dep(copies.reshape(n * e, -1)), src.repeat(n) + shift,
                            dst.repeat(n) + shift)
        z = z.view(n, e, -1)
        ind_part, w_dep, tail = self._merge_halves(z_ind)
        per_turn = self.rel_cls(tail(ind_part + F.linear(z, w_dep)))  # (4, E, n_predicates)
        dep = per_turn.gather(2, self._reads[:, None, :].expand(n, e, -1)).mean(0)
        # C_ind: invariant to the order of the turns, so to the observer's (cardinal) heading.
        pooled = ind_part + F.linear(z.mean(0), w_dep) if self.dep_head == "lifted" else ind_part
        rel = self.rel_cls(tail(pooled)).index_copy(1, self._dep_cols, dep)
        return {"rel_logits": rel, "z_ind": z_ind, "z_dep": z[0], "aux_ind": self.aux_ind(z_ind),
                "aux_dep": self.aux_dep(z[0])}, z

    def forward(self, batch: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        return self.relations(self.nodes(batch), batch)

    def forward_frames(self, batches: list[Mapping[str, torch.Tensor]],
                       thetas: tuple[float, ...] | None = None) -> list[dict[str, torch.Tensor]]:
        """``[forward(b) for b in batches]`` for the same sub-graphs seen in several frames, computing what
        ``frame_invariant`` says is shared only once (from ``batches[0]``); the rest runs per frame. ``thetas``
        (degrees, one per batch), when given, lets a lifted head compute frames 90° apart once: their outputs are
        the same four turns, re-indexed (equal to ``forward`` of each up to rounding off the cardinal frames)."""
        shared = self.frame_invariant
        if not shared:
            return [self(b) for b in batches]
        nodes = self.nodes(batches[0])
        if self.dep_head != "plain":
            return self._lifted_frames(nodes, batches, thetas)
        if "z_ind" in shared and self.specialized:
            return self._frames_sharing_z_ind(nodes, batches)
        outs, z_ind = [], None
        for b in batches:
            outs.append(self.relations(nodes, b, z_ind))
            if "z_ind" in shared:
                z_ind = outs[-1].get("z_ind")
        return outs

    def _frames_sharing_z_ind(self, nodes: Mapping[str, torch.Tensor],
                    batches: list[Mapping[str, torch.Tensor]]) -> list[dict[str, torch.Tensor]]:
        """``forward_frames`` when z_ind is frame-invariant: per frame only the observer-dependent pathway, half of
        the merge's first Linear and what follows. That Linear on [z_ind, z_dep] is W_ind z_ind + W_dep z_dep + b,
        so its z_ind half is computed once (sums in another order than one matmul: last-bit differences)."""
        prepared = [self._prepare(b) for b in batches]
        h, z_ind = nodes["h"], self._z_ind(nodes, prepared[0])
        aux_ind = self.aux_ind(z_ind)
        ind_part, w_dep, tail = self._merge_halves(z_ind)
        outs = []
        for b in prepared:
            src, dst = b["edge_index"]
            _, z_dep = self.gnn_dep(h, self.phi_dep(self.descriptors(b, self.dep_keys)), src, dst)
            rel = self.rel_cls(tail(ind_part + F.linear(z_dep, w_dep)))
            outs.append({"obj_logits": nodes["obj_logits"], "rel_logits": rel, "z_ind": z_ind, "z_dep": z_dep,
                         "aux_ind": aux_ind, "aux_dep": self.aux_dep(z_dep)})
        return outs

    def _z_ind(self, nodes: Mapping[str, torch.Tensor], batch: Mapping[str, torch.Tensor]) -> torch.Tensor:
        src, dst = batch["edge_index"]
        return self.gnn_ind(nodes["h"], self.phi_ind(self.descriptors(batch, self.ind_keys)), src, dst)[1]

    def _lifted_frames(self, nodes: Mapping[str, torch.Tensor], batches: list[Mapping[str, torch.Tensor]],
                       thetas: tuple[float, ...] | None) -> list[dict[str, torch.Tensor]]:
        """``forward_frames`` of a lifted head: z_ind once; the four turns once per set of frames 90° apart."""
        prepared = [self._prepare(b) for b in batches]
        z_ind = self._z_ind(nodes, prepared[0])
        bases: dict[float, tuple[float, dict, torch.Tensor]] = {}
        outs = []
        for i, b in enumerate(prepared):
            theta = None if thetas is None else float(thetas[i])
            key = i if theta is None else theta % 90
            if key not in bases:
                out, z = self._lifted(nodes["h"], b, z_ind)
                bases[key] = (theta, out, z)
            base_theta, out, z = bases[key]
            j = 0 if theta is None else round((theta - base_theta) / 90) % len(CARDINAL)
            outs.append({"obj_logits": nodes["obj_logits"], "rel_logits": out["rel_logits"][:, self._turns[j]],
                         "z_ind": z_ind, "z_dep": z[j], "aux_ind": out["aux_ind"], "aux_dep": self.aux_dep(z[j])})
        return outs


def _descriptor_keys(cfg: ModelConfig) -> tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...] | None]:
    """(node_keys, ind_keys, dep_keys) for the switches.

    Without OAGE every place uses the frame's unified descriptor d_uni. With OAGE but without specialisation
    the single pathway sees both OAGE descriptors (d_ind ++ d_dep): d_ind alone carries no signed horizontal
    direction, so left/right/front/behind would be unlearnable and the ablation would measure that instead.
    """
    if not cfg.oage:
        return ("d_uni",), ("d_uni",), ("d_uni",) if cfg.specialize else None
    if cfg.specialize:
        return ("d_ind",), ("d_ind",), ("d_dep",)
    return ("d_ind",), ("d_ind", "d_dep"), None


# One builder per name of oar_data.registry.ENCODERS: a new encoder is its module, its name there, and a line here.
ENCODER_BUILDERS = {
    "fsoe": lambda cfg: FSOEncoder(cfg.hidden, cfg.fsoe_patches, cfg.fsoe_k, cfg.fsoe_dim, cfg.fsoe_layers,
                                   cfg.fsoe_heads),
    "pointnet": lambda cfg: PointNetEncoder(cfg.hidden),
}


def build_model(cfg: ModelConfig) -> OARModel:
    """The model ``cfg`` describes, on ``cfg.device``: the one place its sizes, switches and encoder become modules
    (the loss reads its weights: oar_model.losses)."""
    encoder = ENCODER_BUILDERS[cfg.encoder](cfg)
    node_keys, ind_keys, dep_keys = _descriptor_keys(cfg)
    dims = {"d_ind": cfg.d_ind_dim, "d_dep": cfg.d_dep_dim, "d_uni": cfg.d_uni_dim}
    model = OARModel(encoder, hidden=cfg.hidden, n_points=cfg.n_points, n_classes=cfg.n_classes,
                     n_predicates=cfg.n_predicates, n_dep=len(cfg.dep_columns), dims=dims, node_keys=node_keys,
                     ind_keys=ind_keys, dep_keys=dep_keys, heads=cfg.gnn_heads, dropout=cfg.dropout,
                     shared_gnn=cfg.shared_relation_gnn, dep_head=cfg.dep_head, dep_columns=cfg.dep_columns,
                     pair_prior=cfg.pair_prior)
    return model.to(cfg.device)
