"""Run a model over a split in one or more frames: per-sub-graph predictions (what metrics and export read).

A model with a class-pair prior (ModelConfig.pair_prior) gives two sets of predicate probabilities per sub-graph:
``rel_probs``, combined with the prior at its own predicted classes (the graph it makes, SGCls), and
``predcls_rel_probs``, at the sub-graph's given classes (PredCls, whose objects are given; oar_eval.items).
"""
from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from oar_data.frames import CARDINAL, column_permutation
from oar_data.stream import ShardSet, collate
from oar_eval.items import GIVEN


def probabilities(res: dict) -> tuple[np.ndarray, np.ndarray]:
    """A forward's outputs -> (object softmax (K, n_classes), predicate sigmoid (E, n_predicates)) as numpy."""
    import torch

    return torch.softmax(res["obj_logits"], -1).cpu().numpy(), torch.sigmoid(res["rel_logits"]).cpu().numpy()


def turns_of(theta: float) -> tuple[float, ...]:
    """The four frames a frame average at θ reads: θ, θ + 90°, θ + 180°, θ + 270° (modulo 360)."""
    return tuple((theta + t) % 360 for t in CARDINAL)


def average_turns(turns: list[tuple[np.ndarray, np.ndarray]], predicates: tuple[str, ...]) -> tuple[np.ndarray,
                                                                                                     np.ndarray]:
    """The C4 frame average: ``turns[k]`` = probabilities of the input turned by 90k° more (``turns_of``), each
    mapped back to frame θ by Π_90k (its column c at θ is column Π_90k(c) of turn k), then the mean.

    The result at θ + 90° is exactly Π_90 of the result at θ, for any model: both average the same four turns.
    """
    obj = np.mean([o for o, _ in turns], axis=0)
    rel = np.mean([r[:, column_permutation(t, predicates)] for t, (_, r) in zip(CARDINAL, turns)], axis=0)
    return obj, rel


def pair_table(model) -> np.ndarray | None:
    """The model's class-pair prior table (C, C, R) as numpy, None for a model without one."""
    table = getattr(model, "pair_log_odds", None)
    return None if table is None else table.detach().cpu().numpy()


def _items(raw: list[dict], res: dict, theta, keep_points: bool, table: np.ndarray | None = None,
           given: bool = True) -> list[dict]:
    """Split one batch's outputs back into per-sub-graph dicts (see ``predict_items``)."""
    return _split(raw, *probabilities(res), theta, keep_points, table, given)


def with_prior(obj: np.ndarray, rel: np.ndarray, edges: np.ndarray, gt_obj: np.ndarray, table: np.ndarray,
                given: bool) -> dict:
    """A sub-graph's predicate probabilities combined with the prior ``table``: at its predicted classes, and at its
    given ones unless there are none (``given`` False: a scan of a user's, its classes unknown)."""
    from oar_eval.pair_prior import fused

    s, o = np.asarray(edges, np.int64).reshape(-1, 2).T
    predicted = obj.argmax(1) if len(obj) else np.zeros(0, np.int64)
    # In the model's dtype: an export of them (float32) is then scored as the checkpoint is, to the bit.
    out = {"rel_probs": fused(rel, table, predicted[s], predicted[o]).astype(rel.dtype)}
    if given:
        gt = np.asarray(gt_obj, np.int64)
        out[GIVEN] = fused(rel, table, gt[s], gt[o]).astype(rel.dtype)
    return out


def _split(raw: list[dict], obj: np.ndarray, rel: np.ndarray, theta, keep_points: bool,
           table: np.ndarray | None = None, given: bool = True) -> list[dict]:
    out, k, e = [], 0, 0
    for it in raw:
        nk, ne = len(it["obj_labels"]), len(it["edges"])
        item = {"obj_probs": obj[k:k + nk], "rel_probs": rel[e:e + ne], "edges": it["edges"],
                "gt_obj": it["obj_labels"], "gt_rel": it["rel_labels"].astype(np.int64),
                "object_ids": it["object_ids"], "scan": it["scan"], "sg_number": it["sg_number"],
                "split": it["split"], "theta": theta, "cardinal": it["cardinal"]}
        if table is not None:
            item |= with_prior(item["obj_probs"], item["rel_probs"], it["edges"], it["obj_labels"], table, given)
        if "rule_labels" in it:  # a generated benchmark's rule labels at θ (oar_data.stream.ShardSet.item)
            item["gt_rel_rule"] = it["rule_labels"].astype(np.int64)
        if keep_points:
            item["points"] = it["points"]
        out.append(item)
        k, e = k + nk, e + ne
    return out


def predict_batches(model, shardset: ShardSet, thetas, batch_size: int = 8, keep_points: bool = False,
                    frame_average: bool = False) -> Iterator[dict]:
    """Per batch of ``batch_size`` sub-graphs (in shard order), ``{θ: [item, ...]}`` for every θ in ``thetas``.

    The sub-graphs of a batch are predicted in all frames together (``OARModel.forward_frames``), so what the
    model's switches make frame-invariant (object encoding, node GNN, the observer-independent pathway) is
    computed once per batch instead of once per frame. ``frame_average``: each θ's predictions are the
    ``average_turns`` of the four turns of θ (for cardinal θ those are the cardinal frames: no extra pass).
    A model's class-pair prior is applied after the average (the module docstring).
    """
    import torch

    thetas = tuple(thetas)
    table = pair_table(model)
    angles = tuple(dict.fromkeys(a for t in thetas for a in turns_of(t))) if frame_average else thetas
    model.eval()
    with torch.no_grad():
        for start in range(0, len(shardset), batch_size):
            idx = range(start, min(start + batch_size, len(shardset)))
            raws = dict(zip(angles, (shardset.items(idx, a) for a in angles)))
            batches = [collate(r) for r in raws.values()]
            # Any nn.Module with the model's outputs works (tests use oracles); only OARModel shares work.
            outs = model.forward_frames(batches, angles) if hasattr(model, "forward_frames") \
                else [model(b) for b in batches]
            if not frame_average:
                yield {t: _items(raws[t], o, t, keep_points, table) for t, o in zip(thetas, outs)}
                continue
            probs = {a: probabilities(o) for a, o in zip(angles, outs)}
            averaged = {t: average_turns([probs[a] for a in turns_of(t)], shardset.predicates) for t in thetas}
            yield {t: _split(raws[turns_of(t)[0]], *averaged[t], t, keep_points, table) for t in thetas}


def predict_items(model, shardset: ShardSet, theta: float = 0, batch_size: int = 8,
                  keep_points: bool = False, frame_average: bool = False) -> list[dict]:
    """One dict per sub-graph, in shard order: obj_probs (K, 160) softmax, rel_probs (E, 26) sigmoid (with a
    class-pair prior: combined with it, and predcls_rel_probs beside them; see the module docstring), edges (E, 2)
    local, gt_obj (K,), gt_rel (E, 26) re-indexed for θ, object_ids, scan, sg_number, split, theta, cardinal
    (and points (K, P, 3) in frame θ with ``keep_points``; frame-averaged predictions with ``frame_average``)."""
    return [it for b in predict_batches(model, shardset, (theta,), batch_size, keep_points, frame_average)
            for it in b[theta]]
