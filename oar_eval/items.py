"""Evaluated sub-graphs ("items"): their validation, and their stacking into one ``ItemBatch``.

An item is a dict of numpy arrays, for K objects, E directed edges, C object classes, R predicates:
    obj_probs: (K, C) softmax probabilities       rel_probs: (E, R) sigmoid probabilities
    edges:     (E, 2) local (subject, object)     gt_obj:    (K,) class ids in [0, C)
    gt_rel:    (E, R) {0, 1} multi-hot; an all-zero row is ``none``
Column c of ``rel_probs``/``gt_rel`` is predicate rel_idx c + 1 of relationships.txt (0 = none is not a column).
Optional: predcls_rel_probs (E, R), the predicates given the objects' GT classes, for a model whose predicates
depend on the classes (a class-pair prior: pipelines.graphs.predict_shards). PredCls and the predicate recall, whose
objects are given, read it; SGCls reads rel_probs, the predicates at the model's own classes. Absent: rel_probs.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

_KEYS = ("obj_probs", "rel_probs", "edges", "gt_obj", "gt_rel")
GIVEN = "predcls_rel_probs"


@dataclass(frozen=True)
class ItemBatch:
    """All items stacked; objects and edges of item i are contiguous, edge endpoints are global rows.

    obj_probs: (N, C) float64   gt_obj: (N,) int64
    rel_probs: (E, R) float64   gt_rel: (E, R) bool   predcls_rel_probs: (E, R) float64 (GIVEN, else rel_probs)
    subj, obj: (E,) int64 rows of obj_probs   edge_item: (E,) int64   edge_offsets: (I + 1,) int64
    """

    obj_probs: np.ndarray
    gt_obj: np.ndarray
    rel_probs: np.ndarray
    gt_rel: np.ndarray
    subj: np.ndarray
    obj: np.ndarray
    edge_item: np.ndarray
    edge_offsets: np.ndarray
    predcls_rel_probs: np.ndarray

    @property
    def n_items(self) -> int:
        return len(self.edge_offsets) - 1


def _fail(i: int, key: str, expected: str, got: object) -> None:
    raise ValueError(f"items[{i}]['{key}']: expected {expected}, got {got}")


def _check_item(i: int, item: Mapping[str, np.ndarray], n_cls: int, n_pred: int) -> None:
    """Raise ValueError naming the item, the array and what was expected."""
    for key in _KEYS:
        if key not in item:
            _fail(i, key, "a numpy array", "no such key")
    op, rp, ed, go, gr = (np.asarray(item[k]) for k in _KEYS)
    k, e = (op.shape[0] if op.ndim else -1), (rp.shape[0] if rp.ndim else -1)
    if op.shape != (k, n_cls) or not np.isfinite(op).all():
        _fail(i, "obj_probs", f"finite (K, {n_cls}) probabilities", op.shape)
    if rp.shape != (e, n_pred) or not np.isfinite(rp).all():
        _fail(i, "rel_probs", f"finite (E, {n_pred}) probabilities", rp.shape)
    given = [(GIVEN, np.asarray(item[GIVEN]))] if GIVEN in item else []
    for key, a in given:
        if a.shape != (e, n_pred) or not np.isfinite(a).all():
            _fail(i, key, f"finite (E, {n_pred}) probabilities, as rel_probs", a.shape)
    for key, a in (("obj_probs", op), ("rel_probs", rp), *given):  # logits or log-probabilities would rank wrongly
        if a.size and (a.min() < 0 or a.max() > 1):
            _fail(i, key, "probabilities in [0, 1] (softmax / sigmoid outputs, not logits)",
                  f"values in [{a.min():.4g}, {a.max():.4g}]")
    if ed.shape != (e, 2) or not np.issubdtype(ed.dtype, np.integer) or (e and (ed.min() < 0 or ed.max() >= k)):
        _fail(i, "edges", f"({e}, 2) integer local indices in [0, {k})", f"{ed.dtype} {ed.shape}")
    if go.shape != (k,) or not np.issubdtype(go.dtype, np.integer) or (k and (go.min() < 0 or go.max() >= n_cls)):
        _fail(i, "gt_obj", f"({k},) integer class ids in [0, {n_cls})", f"{go.dtype} {go.shape}")
    if gr.shape != (e, n_pred) or not np.isin(gr, (0, 1)).all():
        _fail(i, "gt_rel", f"({e}, {n_pred}) multi-hot of 0/1", gr.shape)


def stack_items(items: Sequence[Mapping[str, np.ndarray]]) -> ItemBatch:
    """Validate and concatenate items (class and predicate counts are taken from the first item)."""
    if len(items) == 0:
        raise ValueError("items: expected at least one evaluated sub-graph, got an empty list")
    first = items[0]
    n_cls = np.asarray(first["obj_probs"]).shape[-1] if "obj_probs" in first else 0
    n_pred = np.asarray(first["rel_probs"]).shape[-1] if "rel_probs" in first else 0
    for i, item in enumerate(items):
        _check_item(i, item, n_cls, n_pred)
    n_obj = np.array([len(it["gt_obj"]) for it in items], dtype=np.int64)
    n_edge = np.array([len(it["edges"]) for it in items], dtype=np.int64)
    obj_offsets = np.concatenate([[0], np.cumsum(n_obj)])
    edges = np.concatenate([np.asarray(it["edges"], np.int64).reshape(-1, 2) for it in items])
    edges = edges + np.repeat(obj_offsets[:-1], n_edge)[:, None]
    rel = np.concatenate([np.asarray(it["rel_probs"], np.float64) for it in items]).reshape(-1, n_pred)
    given = rel if not any(GIVEN in it for it in items) else np.concatenate(  # no copy when there is nothing else
        [np.asarray(it.get(GIVEN, it["rel_probs"]), np.float64) for it in items]).reshape(-1, n_pred)
    return ItemBatch(
        obj_probs=np.concatenate([np.asarray(it["obj_probs"], np.float64) for it in items]).reshape(-1, n_cls),
        gt_obj=np.concatenate([np.asarray(it["gt_obj"], np.int64) for it in items]),
        rel_probs=rel,
        gt_rel=np.concatenate([np.asarray(it["gt_rel"]) for it in items]).reshape(-1, n_pred).astype(bool),
        subj=edges[:, 0].copy(),
        obj=edges[:, 1].copy(),
        edge_item=np.repeat(np.arange(len(items), dtype=np.int64), n_edge),
        edge_offsets=np.concatenate([[0], np.cumsum(n_edge)]),
        predcls_rel_probs=given,
    )
