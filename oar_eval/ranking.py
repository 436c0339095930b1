"""Ranking in "sorted-rank space", shared by the per-edge and the scene-level metrics.

Triplet ranks and the no-graph-constraint SGCls candidates never materialise the C * C * R confidences of an
edge: they count rank tuples of sorted factors (``rank_product_grid``). Also the sort-and-subtract rule for
several ground-truth entries of one edge, and percentages at k.
"""
from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np

_FEW_RANKS = 8  # up to this many rank tuples, _products indexes them directly instead of gathering whole rows
_CHUNK = 512  # queries per block: (512, ~1450) float64 products, 6 MB, stay in cache (larger blocks do not)


@functools.lru_cache(maxsize=32)
def rank_product_grid(n: int, dims: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Rank tuples for the product of len(dims) non-negative factors, each sorted descending.

    Returns (inner, frontier), 0-based rank tuples in lexicographic order:
      inner:    (M, D) tuples whose 1-based ranks multiply to <= n,
      frontier: (F, D) minimal tuples (every predecessor is inner) whose 1-based ranks multiply to > n.
    Why: with descending factors, the tuple at 1-based ranks (i, j, l) is <= every tuple it dominates
    coordinate-wise, so >= i*j*l tuples score at least as high. Hence the top-n products lie in ``inner``
    (ties broken lexicographically), and if no frontier tuple beats a threshold then no tuple outside
    ``inner`` does (each dominates some frontier tuple). For n = 100, dims = (160, 160, 26): M = 1335, F = 113.
    """
    axes = [np.arange(1, min(d, n + 1) + 1) for d in dims]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, len(dims))
    prod = grid.prod(1)
    pred_ok = np.ones(len(grid), dtype=bool)
    for k in range(len(dims)):
        # the predecessor along axis k is inner, or there is none (rank 1)
        pred_ok &= (grid[:, k] == 1) | (prod // grid[:, k] * (grid[:, k] - 1) <= n)
    inner, frontier = grid[prod <= n] - 1, grid[(prod > n) & pred_ok] - 1
    inner.setflags(write=False)
    frontier.setflags(write=False)
    return inner, frontier


def _products(sorted_factors: Sequence[np.ndarray], rows: Sequence[np.ndarray], ranks: np.ndarray) -> np.ndarray:
    """(Q, M) products ((f0 * f1) * f2 ...) of sorted_factors[k][rows[k], ranks[:, k]]; fixed order, so a
    threshold computed in the same order is bit-identical to its own tuple. For many ranks, rows are gathered
    first, then the ranks along axis 1 with one 1-D index (faster than one broadcast (Q, M) fancy index);
    for a few (the first-rank screen over all queries) the broadcast index reads only those. Same values."""
    if len(ranks) <= _FEW_RANKS:
        out = sorted_factors[0][rows[0][:, None], ranks[None, :, 0]]
        for k in range(1, len(sorted_factors)):
            out = out * sorted_factors[k][rows[k][:, None], ranks[None, :, k]]
        return out
    out = np.take(sorted_factors[0][rows[0]], ranks[:, 0], axis=1)
    for k in range(1, len(sorted_factors)):
        out *= np.take(sorted_factors[k][rows[k]], ranks[:, k], axis=1)
    return out


def count_products_above(
    sorted_factors: Sequence[np.ndarray], rows: Sequence[np.ndarray], thresholds: np.ndarray, n: int, strict: bool
) -> np.ndarray:
    """Per query q, #tuples whose product > thresholds[q] (>= when not strict), exact when <= n, else n + 1.

    sorted_factors[k]: (P_k, d_k) descending rows; rows[k]: (Q,) row of factor k used by query q.
    Cost O(Q * (M + F)) with the rank_product_grid sizes, instead of O(Q * prod(d_k)).
    """
    inner, frontier = rank_product_grid(n, tuple(f.shape[1] for f in sorted_factors))
    beats = np.greater if strict else np.greater_equal
    counts = np.zeros(len(thresholds), dtype=np.int64)
    # The largest product is the first-rank tuple (inner[0], or frontier[0] when n = 0); a query it does not beat
    # counts 0, and most do not (none edges against a 0.5 threshold): only the others are counted on the grid.
    first = (inner if len(inner) else frontier)[:1]
    todo = np.flatnonzero(beats(_products(sorted_factors, rows, first)[:, 0], thresholds))
    for lo in range(0, len(todo), _CHUNK):
        q = todo[lo:lo + _CHUNK]
        r, t = [x[q] for x in rows], thresholds[q, None]
        c = beats(_products(sorted_factors, r, inner), t).sum(1)
        over = beats(_products(sorted_factors, r, frontier), t).any(1)
        counts[q] = np.where(over, n + 1, c)
    return counts


def sort_and_subtract(edge: np.ndarray, ranks: np.ndarray) -> np.ndarray:
    """Entries of one edge sorted ascending, the j-th (0-based) minus j: GT predicates of an edge do not
    push each other down. edge, ranks: (M,) -> (M,) adjusted ranks, grouped by edge."""
    order = np.lexsort((ranks, edge))
    edge, ranks = edge[order], ranks[order]
    first = np.searchsorted(edge, edge, side="left")
    return ranks - (np.arange(len(edge)) - first)


def percent_at(ranks: np.ndarray, ks: Sequence[int]) -> dict:
    """{"R@k": % of entries with rank <= k} (NaN when there are no entries)."""
    return {f"R@{k}": float((ranks <= k).mean() * 100) if len(ranks) else float("nan") for k in ks}
