"""Training objective: L = l_obj CE + l_rel (BCE + l_orth L_orth + l_aux (L_aux_ind + beta L_aux_dep))."""
from __future__ import annotations

from collections.abc import Mapping

import torch
import torch.nn.functional as F

from oar_model.config import ModelConfig


def orth_loss(z_ind: torch.Tensor, z_dep: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """Mean |cos(z_ind, z_dep)| over edges (the paper's L_orth). z_ind, z_dep: (E, D) -> scalar."""
    if z_ind.shape[0] == 0:
        return z_ind.sum() * 0.0
    dot = (z_ind * z_dep).sum(dim=-1)
    return (dot / (z_ind.norm(dim=-1) * z_dep.norm(dim=-1) + eps)).abs().mean()


def _bce(logits: torch.Tensor, target: torch.Tensor, reduction: str = "mean") -> torch.Tensor:
    """Binary cross-entropy over (E, C) entries: the mean over all of them ("mean"), or per edge the sum over its
    C predicates, averaged over edges ("sum" = C x "mean"); 0 (with a graph) for no edges."""
    if logits.numel() == 0:
        return logits.sum() * 0.0
    mean = F.binary_cross_entropy_with_logits(logits, target)
    return mean * logits.shape[-1] if reduction == "sum" else mean


def compute_loss(out: Mapping[str, torch.Tensor], batch: Mapping[str, torch.Tensor],
                 cfg: ModelConfig) -> tuple[torch.Tensor, dict[str, float]]:
    """Total loss and its parts {"obj", "bce", "orth", "aux"} as floats (orth/aux are 0 when unspecialised).

    out: the model's forward output; batch: obj_labels (K,) int64, rel_labels (E, n_predicates) multi-hot.
    BCE is averaged over all entries (edges x predicates), or summed over an edge's predicates and averaged over
    edges when cfg.bce_reduction == "sum"; CE over objects.
    """
    device = out["obj_logits"].device
    obj_labels = batch["obj_labels"].to(device)
    rel_labels = batch["rel_labels"].to(device=device, dtype=out["rel_logits"].dtype)
    obj = F.cross_entropy(out["obj_logits"], obj_labels)
    bce = _bce(out["rel_logits"], rel_labels, cfg.bce_reduction)
    rel = bce
    orth = aux = torch.zeros((), device=device)
    if "z_ind" in out:
        orth = orth_loss(out["z_ind"], out["z_dep"])
        aux_ind = _bce(out["aux_ind"], rel_labels[:, list(cfg.ind_columns)], cfg.bce_reduction)
        aux_dep = _bce(out["aux_dep"], rel_labels[:, list(cfg.dep_columns)], cfg.bce_reduction)
        aux = aux_ind + cfg.beta * aux_dep
        rel = bce + cfg.lambda_orth * orth + cfg.lambda_aux * aux
    loss = cfg.lambda_obj * obj + cfg.lambda_rel * rel
    parts = {name: float(value.detach()) for name, value in (("obj", obj), ("bce", bce), ("orth", orth), ("aux", aux))}
    return loss, parts
