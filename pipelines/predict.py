"""Run a model over a split in one or more frames: per-sub-graph predictions (what metrics and export read)."""
from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from oar_data.stream import ShardSet, collate


def _items(raw: list[dict], res: dict, theta, keep_points: bool) -> list[dict]:
    """Split one batch's outputs back into per-sub-graph dicts (see ``predict_items``)."""
    import torch

    obj = torch.softmax(res["obj_logits"], -1).cpu().numpy()
    rel = torch.sigmoid(res["rel_logits"]).cpu().numpy()
    out, k, e = [], 0, 0
    for it in raw:
        nk, ne = len(it["obj_labels"]), len(it["edges"])
        item = {"obj_probs": obj[k:k + nk], "rel_probs": rel[e:e + ne], "edges": it["edges"],
                "gt_obj": it["obj_labels"], "gt_rel": it["rel_labels"].astype(np.int64),
                "object_ids": it["object_ids"], "scan": it["scan"], "sg_number": it["sg_number"],
                "split": it["split"], "theta": theta, "cardinal": it["cardinal"]}
        if "rule_labels" in it:  # a generated benchmark's rule labels at θ (oar_data.stream.ShardSet.item)
            item["gt_rel_rule"] = it["rule_labels"].astype(np.int64)
        if keep_points:
            item["points"] = it["points"]
        out.append(item)
        k, e = k + nk, e + ne
    return out


def predict_batches(model, shardset: ShardSet, thetas, batch_size: int = 8,
                    keep_points: bool = False) -> Iterator[dict]:
    """Per batch of ``batch_size`` sub-graphs (in shard order), ``{θ: [item, ...]}`` for every θ in ``thetas``.

    The sub-graphs of a batch are predicted in all frames together (``OARModel.forward_frames``), so what the
    model's switches make frame-invariant (object encoding, node GNN, the observer-independent pathway) is
    computed once per batch instead of once per frame.
    """
    import torch

    thetas = tuple(thetas)
    model.eval()
    with torch.no_grad():
        for start in range(0, len(shardset), batch_size):
            idx = range(start, min(start + batch_size, len(shardset)))
            raws = [shardset.items(idx, t) for t in thetas]
            batches = [collate(r) for r in raws]
            # Any nn.Module with the model's outputs works (tests use oracles); only OARModel shares work.
            outs = model.forward_frames(batches) if hasattr(model, "forward_frames") else [model(b) for b in batches]
            yield {t: _items(r, o, t, keep_points) for t, r, o in zip(thetas, raws, outs)}


def predict_items(model, shardset: ShardSet, theta: float = 0, batch_size: int = 8,
                  keep_points: bool = False) -> list[dict]:
    """One dict per sub-graph, in shard order: obj_probs (K, 160) softmax, rel_probs (E, 26) sigmoid, edges (E, 2)
    local, gt_obj (K,), gt_rel (E, 26) re-indexed for θ, object_ids, scan, sg_number, split, theta, cardinal
    (and points (K, P, 3) in frame θ with ``keep_points``)."""
    return [it for b in predict_batches(model, shardset, (theta,), batch_size, keep_points) for it in b[theta]]
