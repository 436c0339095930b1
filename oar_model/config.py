"""The model's one frozen config: sizes, switches and loss weights. It goes into every checkpoint."""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from oar_data.descriptors import D_DEP, D_IND, D_UNI
from oar_data.registry import BCE_REDUCTIONS, DEP_HEADS, ENCODERS
from oar_data.types import Vocabulary, other_columns
from oar_data.vocab import N_CLASSES, N_PREDICATES, bundled_vocabulary


@dataclass(frozen=True)
class ModelConfig:
    """Everything ``build_model`` reads; defaults are the paper's sizes and weights.

    n_classes / n_predicates / dep_columns: the vocabulary's (``from_vocabulary`` is how the trainer builds them
    from the shards' manifest; the defaults are the official 3DSSG vocabulary's). dep_columns: columns of
    ``rel_labels`` (0-based, column c = rel_idx c + 1) that are observer-dependent (left, right, front, behind);
    the other columns are the observer-independent set C_ind.
    shared_relation_gnn: both relation pathways use one set of GNN weights (an ablation the paper names).
    bce_reduction: "mean" or "sum" over an edge's predicates in L_bce and L_aux (BCE_REDUCTIONS); L_orth and the
    object CE are unchanged, so "sum" weighs the relation BCE n_predicates times more against them.
    fsoe_*: the lean rotation-invariant encoder (patches, neighbours per patch, token width, layers, heads).
    dep_head: the observer-dependent pathway (DEP_HEADS): "plain" (the paper's) or "lifted", which runs it on the
    four cardinal turns of d_dep and reads each directional logit from all four, so that a 90° turn of the observer
    permutes the directional outputs exactly; C_ind from z_ind with the turns' mean ("lifted") or z_ind alone
    ("lifted-zind"). Needs the specialised OAGE model (see ``OARModel``).
    pair_prior: not in the paper. The model carries the class-pair prior of its training labels (a table the
    trainer fills, oar_eval.pair_prior.log_odds) and its predictions on the observer-independent columns are combined
    with it at the objects' classes (pipelines.graphs.predict_shards); training is unchanged. docs/model.md.
    """

    hidden: int = 256
    n_points: int = 128
    dropout: float = 0.4
    n_classes: int = N_CLASSES
    n_predicates: int = N_PREDICATES
    dep_columns: tuple[int, ...] = dataclasses.field(default_factory=lambda: bundled_vocabulary().dep_columns)
    encoder: str = "fsoe"
    specialize: bool = True
    oage: bool = True
    shared_relation_gnn: bool = False
    lambda_obj: float = 1.0
    lambda_rel: float = 1.0
    lambda_orth: float = 0.05
    lambda_aux: float = 0.1
    beta: float = 1.0
    bce_reduction: str = "mean"
    d_ind_dim: int = D_IND
    d_dep_dim: int = D_DEP
    d_uni_dim: int = D_UNI
    gnn_heads: int = 8
    fsoe_patches: int = 16
    fsoe_k: int = 16
    fsoe_dim: int = 128
    fsoe_layers: int = 2
    fsoe_heads: int = 4
    dep_head: str = "plain"
    pair_prior: bool = False
    device: str = "cpu"

    def __post_init__(self) -> None:
        # JSON round trips turn tuples into lists; keep the dataclass hashable and comparable.
        cols = self.dep_columns
        if not isinstance(cols, (list, tuple)) or not all(isinstance(c, int) and not isinstance(c, bool) for c in cols):
            raise ValueError(f"ModelConfig.dep_columns: got {cols!r}, expected a list of column numbers")
        object.__setattr__(self, "dep_columns", tuple(cols))
        self._validate()

    def _validate(self) -> None:
        if self.encoder not in ENCODERS:
            raise ValueError(f"ModelConfig.encoder: got {self.encoder!r}, expected one of {ENCODERS}")
        for name in ("hidden", "n_points", "n_classes", "n_predicates", "d_ind_dim", "d_dep_dim",
                     "d_uni_dim", "gnn_heads", "fsoe_patches", "fsoe_k", "fsoe_dim", "fsoe_layers", "fsoe_heads"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"ModelConfig.{name}: got {value!r}, expected a positive int")
        for name in ("dropout", "lambda_obj", "lambda_rel", "lambda_orth", "lambda_aux", "beta"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value) \
                    or value < 0:
                raise ValueError(f"ModelConfig.{name}: got {value!r}, expected a finite number >= 0")
        for name in ("specialize", "oage", "shared_relation_gnn", "pair_prior"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"ModelConfig.{name}: got {getattr(self, name)!r}, expected true or false")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"ModelConfig.dropout: got {self.dropout!r}, expected 0 <= dropout < 1")
        if self.bce_reduction not in BCE_REDUCTIONS:
            raise ValueError(f"ModelConfig.bce_reduction: got {self.bce_reduction!r}, expected one of {BCE_REDUCTIONS}")
        if self.dep_head not in DEP_HEADS:
            raise ValueError(f"ModelConfig.dep_head: got {self.dep_head!r}, expected one of {DEP_HEADS}")
        if self.dep_head != "plain" and not (self.specialize and self.oage):
            raise ValueError(f"ModelConfig.dep_head: {self.dep_head!r} needs specialize=True and oage=True (it turns "
                             "the observer-dependent pathway's d_dep)")
        if self.shared_relation_gnn and not self.specialize:
            raise ValueError("ModelConfig.shared_relation_gnn: needs specialize=True (two pathways to share weights)")
        cols = self.dep_columns
        if len(set(cols)) != len(cols) or not cols or min(cols) < 0 or max(cols) >= self.n_predicates:
            raise ValueError(f"ModelConfig.dep_columns: got {cols!r}, expected distinct columns in "
                             f"0..{self.n_predicates - 1}")
        if self.fsoe_patches > self.n_points or self.fsoe_k > self.n_points:
            raise ValueError(f"ModelConfig.fsoe_patches/fsoe_k: got {self.fsoe_patches}/{self.fsoe_k}, "
                             f"expected both <= n_points={self.n_points}")
        if self.hidden % self.gnn_heads or self.fsoe_dim % self.fsoe_heads:
            raise ValueError(f"ModelConfig: hidden={self.hidden} / fsoe_dim={self.fsoe_dim} must be divisible "
                             f"by gnn_heads={self.gnn_heads} / fsoe_heads={self.fsoe_heads}")

    @property
    def ind_columns(self) -> tuple[int, ...]:
        """The observer-independent columns (C_ind), ascending: the order of ``aux_ind``."""
        return other_columns(self.dep_columns, self.n_predicates)

    @classmethod
    def from_vocabulary(cls, vocab: Vocabulary, **fields) -> ModelConfig:
        """The config for a vocabulary (e.g. ``Vocabulary(manifest["classes"], manifest["relationships"])``):
        its class and predicate counts and observer-dependent columns, plus ``fields``."""
        return cls(n_classes=vocab.n_classes, n_predicates=vocab.n_predicates, dep_columns=vocab.dep_columns,
                   **fields)

    @classmethod
    def from_manifest(cls, manifest: Mapping[str, Any], **fields) -> ModelConfig:
        """The config for the shards of ``manifest`` (their manifest.json): its vocabulary (``from_vocabulary``) and
        points per object, plus ``fields``."""
        return cls.from_vocabulary(_vocabulary(manifest), n_points=manifest["config"]["points"], **fields)

    def check_vocabulary(self, manifest: Mapping[str, Any], where: str) -> None:
        """Refuse shards (``manifest``, named ``where``) of another vocabulary: class and predicate counts and
        directional columns must be this config's (ValueError; ``from_manifest`` builds a config that fits)."""
        vocab = _vocabulary(manifest)
        if (vocab.n_classes, vocab.n_predicates, vocab.dep_columns) != \
                (self.n_classes, self.n_predicates, self.dep_columns):
            raise ValueError(f"{where}: shards have {vocab.n_classes} classes, {vocab.n_predicates} predicates and "
                             f"directional columns {vocab.dep_columns}; expected the model's {self.n_classes}, "
                             f"{self.n_predicates} and {self.dep_columns} (build it with "
                             "pipelines.training.config.model_config)")

    @classmethod
    def from_dict(cls, values: Mapping[str, Any], source: str = "<dict>") -> ModelConfig:
        """Build from a mapping (a checkpoint's ``model_cfg``); unknown keys raise, naming ``source``; absent ones take
        the default (which fields a checkpoint records, and what an absent one meant: pipelines.training.run_folder)."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"{source}: unknown ModelConfig keys {unknown}, expected a subset of {sorted(known)}")
        return cls(**dict(values))

    def to_dict(self) -> dict[str, Any]:
        """Every field as a plain, JSON-ready value (tuples as lists)."""
        out = dataclasses.asdict(self)
        out["dep_columns"] = list(self.dep_columns)
        return out


def _vocabulary(manifest: Mapping[str, Any]) -> Vocabulary:
    return Vocabulary(classes=tuple(manifest["classes"]), relationships=tuple(manifest["relationships"]))
