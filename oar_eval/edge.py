"""Per-edge family of the 3DSSG benchmark: Object R@k, Predicate R@k, Triplet R@k and mR@k (docs/metrics.md).

All three pool their rank entries over every item (an object in two overlapping sub-graphs counts twice).
Functions take an ``ItemBatch`` (oar_eval.items) and return percentages.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from oar_eval.items import ItemBatch
from oar_eval.ranking import count_products_above, percent_at, sort_and_subtract


def object_ranks(batch: ItemBatch) -> np.ndarray:
    """(N,) rank of the GT class = 1 + #classes with strictly higher probability (ties favour the GT)."""
    gt_p = np.take_along_axis(batch.obj_probs, batch.gt_obj[:, None], 1)
    return 1 + (batch.obj_probs > gt_p).sum(1)


def object_recall(batch: ItemBatch, ks: Sequence[int] = (1, 5)) -> dict:
    """Object R@k pooled over all objects. O(N * C)."""
    return percent_at(object_ranks(batch), ks)


def predicate_ranks(batch: ItemBatch, rank_cap: int | None = None, threshold: float = 0.5) -> np.ndarray:
    """Predicate rank entries: a none edge gives 1 + #predicates with p >= threshold; an edge with GT
    predicates gives per g: 1 + #predicates with p > p[g] (optionally capped), then sort-and-subtract.
    O(E * R^2) comparisons on (E_gt, R) blocks. The objects are given: the predicates at their GT classes."""
    rp, gt = batch.predcls_rel_probs, batch.gt_rel
    e_gt, g = np.nonzero(gt)
    ranks = 1 + (rp[e_gt] > rp[e_gt, g][:, None]).sum(1)
    if rank_cap is not None:
        ranks = np.minimum(ranks, rank_cap)
    none_ranks = 1 + (rp[~gt.any(1)] >= threshold).sum(1)
    return np.concatenate([sort_and_subtract(e_gt, ranks), none_ranks])


def predicate_recall(batch: ItemBatch, ks=(1, 3), rank_cap: int | None = None, threshold: float = 0.5) -> dict:
    """Predicate R@k pooled over all entries. rank_cap=None follows docs/metrics.md (no cap); the VL-SAT code
    calls with topk=6, i.e. rank_cap=7, which differs only for edges with >= 5 GT predicates at k = 3."""
    return percent_at(predicate_ranks(batch, rank_cap, threshold), ks)


def triplet_rank_entries(batch: ItemBatch, rank_cap: int = 102,
                         threshold: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Triplet rank entries and, per entry, the predicate column it ranks: ((Q,) ranks, (Q,) columns, -1 = none).

    Over the C * C * R confidences p_o[s][a] * p_o[o][b] * p_r[e][r] of each edge:
    GT triplet (o_s, o_o, g): min(1 + #strictly higher, rank_cap), then sort-and-subtract per edge; the adjusted
    rank stays with the predicate g whose raw rank it came from (the j-th smallest raw rank of an edge gets
    j subtracted and keeps its own g). none edge: min(1 + #confidences >= threshold, rank_cap) (the reference counts
    within its top 101), column -1.
    Only counts below rank_cap matter, so counting runs on rank_product_grid(rank_cap - 2): O(Q * ~1450)
    for Q = #GT predicates + #none edges at the default cap, independent of C * C * R = 665,600.
    """
    if rank_cap < 2:
        raise ValueError(f"rank_cap: expected an integer >= 2 (the reference's topk + 1), got {rank_cap}")
    po, rp, gt = batch.obj_probs, batch.rel_probs, batch.gt_rel
    obj_sorted, rel_sorted = -np.sort(-po, axis=1), -np.sort(-rp, axis=1)
    factors, n = (obj_sorted, obj_sorted, rel_sorted), rank_cap - 2
    e_gt, g = np.nonzero(gt)
    s, o = batch.subj[e_gt], batch.obj[e_gt]
    t_gt = (po[s, batch.gt_obj[s]] * po[o, batch.gt_obj[o]]) * rp[e_gt, g]
    gt_ranks = np.minimum(1 + count_products_above(factors, (s, o, e_gt), t_gt, n, strict=True), rank_cap)
    # Sorted by (edge, raw rank) before subtracting, so that entry j of the result is entry order[j]: its column.
    order = np.lexsort((gt_ranks, e_gt))
    gt_adjusted = sort_and_subtract(e_gt[order], gt_ranks[order])
    e_none = np.flatnonzero(~gt.any(1))
    t_none = np.full(len(e_none), threshold, dtype=np.float64)
    rows = (batch.subj[e_none], batch.obj[e_none], e_none)
    none_ranks = np.minimum(1 + count_products_above(factors, rows, t_none, n, strict=False), rank_cap)
    columns = np.concatenate([g[order], np.full(len(e_none), -1, dtype=np.int64)])
    return np.concatenate([gt_adjusted, none_ranks]), columns


def triplet_ranks(batch: ItemBatch, rank_cap: int = 102, threshold: float = 0.5) -> np.ndarray:
    """Triplet rank entries (see triplet_rank_entries), without their columns."""
    return triplet_rank_entries(batch, rank_cap, threshold)[0]


def triplet_recall(batch: ItemBatch, ks=(50, 100), rank_cap: int = 102, threshold: float = 0.5) -> dict:
    """Triplet R@k pooled over all entries (dominated by none edges, hence near 90 % on 3DSSG)."""
    return percent_at(triplet_ranks(batch, rank_cap, threshold), ks)


def mean_recall_from_entries(ranks: np.ndarray, columns: np.ndarray, n_predicates: int, ks: Sequence[int]) -> dict:
    """{"mR@k", "per_predicate_R@k"} from rank entries labelled by predicate column (-1 entries are left out).

    per_predicate_R@k[c] = % of the entries of column c with rank <= k, pooled over all items (NaN when c has
    no entry); mR@k = mean over the columns that have entries (NaN when none has).
    """
    gt = columns >= 0
    n = np.bincount(columns[gt], minlength=n_predicates).astype(np.float64)
    out: dict = {}
    for k in ks:
        hits = np.bincount(columns[gt], weights=(ranks[gt] <= k).astype(np.float64), minlength=n_predicates)
        per = np.where(n > 0, hits / np.maximum(n, 1) * 100, np.nan)
        out[f"mR@{k}"] = float(np.nanmean(per)) if (n > 0).any() else float("nan")
        out[f"per_predicate_R@{k}"] = [float(v) for v in per]
    return out


def triplet_mean_recall(batch: ItemBatch, ks=(50,), rank_cap: int = 102, threshold: float = 0.5) -> dict:
    """Triplet mR@k: per predicate, the share of its GT triplets ranked within k; averaged over the predicates.

    Entries are those of triplet_recall with GT predicates (one per (edge, g in G(e)), rank capped at 102 and
    sorted-and-subtracted within the edge, each adjusted rank credited to its own predicate g); none edges are
    left out. per_predicate_R@k[g] pools the entries of g over all items (not an item average); mR@k averages
    the predicates with at least one entry. See docs/metrics.md for where the reference code differs.
    """
    ranks, columns = triplet_rank_entries(batch, rank_cap, threshold)
    return mean_recall_from_entries(ranks, columns, batch.rel_probs.shape[1], ks)


def triplet_table(batch: ItemBatch, ks=(50, 100), mean_ks=(50,), rank_cap: int = 102, threshold: float = 0.5) -> dict:
    """{"R@k" for ks, "mR@k" for mean_ks}: triplet_recall and triplet_mean_recall from one ranking pass."""
    ranks, columns = triplet_rank_entries(batch, rank_cap, threshold)
    mean = mean_recall_from_entries(ranks, columns, batch.rel_probs.shape[1], mean_ks)
    return percent_at(ranks, ks) | {f"mR@{k}": mean[f"mR@{k}"] for k in mean_ks}
