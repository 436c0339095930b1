"""Scene-level recall of the 3DSSG benchmark: SGCls / PredCls R@K and mR@K (docs/metrics.md).

Per item: each edge keeps its best ``topk_each`` candidates (1 = graph constraint), all kept candidates are
pooled and sorted by score, and a GT *pair* (edge with a non-empty G(e)) is hit at K when one of the first
K candidates belongs to it and is correct. R@K averages item recalls; mR@K averages per-class recalls
(a hit pair credits every predicate of G(e)) over the items where the class occurs, then over classes.
Ties are broken deterministically: in the pool by edge order, within an edge by candidate order
(PredCls: predicate index; SGCls: lexicographic in sorted-rank space, then class index).
Functions take an ``ItemBatch`` (oar_eval.items) and return percentages.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from oar_eval.items import ItemBatch
from oar_eval.ranking import rank_product_grid

_EDGE_CHUNK = 4096  # edges per block for no-graph-constraint SGCls, whose grid has ~1335 tuples at k = 100


def _predcls_candidates(batch: ItemBatch, k: int):
    """(E, k) scores and correctness of each edge's top-k predicates. O(E * R log R)."""
    order = np.argsort(-batch.predcls_rel_probs, axis=1, kind="stable")[:, :k]
    scores = np.take_along_axis(batch.predcls_rel_probs, order, 1)
    return scores, np.take_along_axis(batch.gt_rel, order, 1)


def _sgcls_candidates(batch: ItemBatch, k: int):
    """(E, k) scores and correctness of each edge's top-k triplets p_o[s][a] * p_o[o][b] * p_r[e][r].

    The top-k of a product of descending factors lies in rank_product_grid(k) (1 tuple for k = 1: the
    three argmaxes; 1335 for k = 100), so the cost is O(N C log C + E R log R + E * |grid| log |grid|)
    instead of O(E * C^2 R).
    """
    po, rp = batch.obj_probs, batch.rel_probs
    obj_order = np.argsort(-po, axis=1, kind="stable")
    rel_order = np.argsort(-rp, axis=1, kind="stable")
    obj_sorted, rel_sorted = np.take_along_axis(po, obj_order, 1), np.take_along_axis(rp, rel_order, 1)
    grid, _ = rank_product_grid(k, (po.shape[1], po.shape[1], rp.shape[1]))
    n_edges = len(batch.subj)
    scores, correct = np.empty((n_edges, k)), np.empty((n_edges, k), dtype=bool)
    for lo in range(0, n_edges, _EDGE_CHUNK):
        e = np.arange(lo, min(lo + _EDGE_CHUNK, n_edges))
        s, o = batch.subj[e], batch.obj[e]
        vals = (obj_sorted[s][:, grid[:, 0]] * obj_sorted[o][:, grid[:, 1]]) * rel_sorted[e][:, grid[:, 2]]
        top = np.argsort(-vals, axis=1, kind="stable")[:, :k]  # stable: grid order breaks ties
        ia, ib, ir = (grid[top, c] for c in range(3))  # (chunk, k) sorted ranks
        scores[e] = np.take_along_axis(vals, top, 1)
        correct[e] = (
            (np.take_along_axis(obj_order[s], ia, 1) == batch.gt_obj[s, None])
            & (np.take_along_axis(obj_order[o], ib, 1) == batch.gt_obj[o, None])
            & np.take_along_axis(batch.gt_rel[e], np.take_along_axis(rel_order[e], ir, 1), 1)
        )
    return scores, correct


def first_hit_position(batch: ItemBatch, scores: np.ndarray, correct: np.ndarray) -> np.ndarray:
    """(E,) 0-based position, in its item's pooled ranking, of the edge's first correct candidate (inf if none).

    scores, correct: (E, k) per-edge candidates in per-edge rank order. One lexsort: O(E k log(E k)).
    """
    n_edges, k = scores.shape
    item = np.repeat(batch.edge_item, k)
    order = np.lexsort((np.arange(n_edges * k), -scores.ravel(), item))  # item, then score desc, then edge
    item_sorted = item[order]
    pos = np.arange(len(order)) - np.searchsorted(item_sorted, item_sorted, side="left")
    hit = correct.ravel()[order]
    first = np.full(n_edges, np.inf)
    np.minimum.at(first, order[hit] // k, pos[hit])
    return first


def _per_item_sum(values: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(E, ...) bool -> (I, ...) float64 counts over each item's contiguous edges; offsets (I + 1,) with
    offsets[-1] == E; empty items give 0. One pass of integer sums (exact), no prefix-sum array as large as values."""
    if values.dtype != bool or offsets[-1] != len(values):
        raise ValueError(f"_per_item_sum: got {values.dtype} values, {len(values)} rows, offsets ending at "
                         f"{offsets[-1]}; expected bool values and offsets ending at the row count")
    out = np.zeros((len(offsets) - 1,) + values.shape[1:])
    starts = offsets[:-1]
    full = offsets[1:] > starts
    # Between two non-empty items' starts lie only the first one's edges; the last runs to the end (offsets[-1]).
    if full.any():
        out[full] = np.add.reduceat(values, starts[full], axis=0, dtype=np.int64)
    return out


def _recalls_at(batch: ItemBatch, hits: np.ndarray) -> list[tuple[float, float, list[float]]]:
    """R, mR and per-predicate recall (%) per column of hits: (E, n_K) bool of pairs hit at each K.

    The counts that do not depend on K (pairs and classes per item) are summed once; all the sums are of 0/1
    values, so they are exact whatever their order."""
    gt, offsets = batch.gt_rel, batch.edge_offsets
    is_pair = gt.any(1)
    n_pairs = _per_item_sum(is_pair, offsets)  # (I,)
    n_cls = _per_item_sum(gt, offsets)  # (I, R)
    hit_pairs = hits & is_pair[:, None]  # (E, n_K)
    n_hits = _per_item_sum(hit_pairs, offsets)  # (I, n_K)
    hit_cls = np.stack([_per_item_sum(gt & hit_pairs[:, j, None], offsets) for j in range(hits.shape[1])], 1)
    has = n_pairs > 0
    occurs = n_cls > 0
    n_items = occurs.sum(0)
    out = []
    for j in range(hits.shape[1]):
        recall = float((n_hits[has, j] / n_pairs[has]).mean() * 100) if has.any() else float("nan")
        item_cls = np.where(occurs, hit_cls[:, j] / np.where(occurs, n_cls, 1), 0.0)
        per_pred = np.where(n_items > 0, item_cls.sum(0) / np.maximum(n_items, 1) * 100, np.nan)
        mean = float(np.nanmean(per_pred)) if (n_items > 0).any() else float("nan")
        out.append((recall, mean, [float(v) for v in per_pred]))
    return out


def scene_recall(batch: ItemBatch, mode: str = "predcls", ks: Sequence[int] = (20, 50, 100),
                 topk_each: int | None = 1) -> dict:
    """{"R@K", "mR@K", "per_predicate_R@K"} for each K in ks; topk_each=None keeps all candidates.

    Only the first max(ks) pooled candidates matter, so an edge never needs more than max(ks) of its own:
    topk_each is clipped to min(topk_each, max(ks), #candidates per edge) without changing any result.
    """
    if mode not in ("predcls", "sgcls"):
        raise ValueError(f"mode: expected 'predcls' or 'sgcls', got {mode!r}")
    if topk_each is not None and topk_each < 1:
        raise ValueError(f"topk_each: expected an integer >= 1 or None, got {topk_each}")
    if len(ks) == 0 or min(ks) < 1:
        raise ValueError(f"ks: expected positive integers, got {ks}")
    n_cls, n_pred = batch.obj_probs.shape[1], batch.rel_probs.shape[1]
    n_cand = n_pred if mode == "predcls" else n_cls * n_cls * n_pred
    k = min(topk_each or n_cand, max(ks), n_cand)
    make = _predcls_candidates if mode == "predcls" else _sgcls_candidates
    first = first_hit_position(batch, *make(batch, k))
    out: dict = {}
    for K, (r, mr, per) in zip(ks, _recalls_at(batch, first[:, None] < np.asarray(ks)[None, :])):
        out[f"R@{K}"], out[f"mR@{K}"], out[f"per_predicate_R@{K}"] = r, mr, per
    return out
