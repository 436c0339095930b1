"""Run a model over a split in one frame and return per-sub-graph predictions (what metrics and export read)."""
from __future__ import annotations

import numpy as np

from oar_data.stream import ShardSet, collate


def predict_items(model, shardset: ShardSet, theta: float = 0, batch_size: int = 8,
                  keep_points: bool = False) -> list[dict]:
    """One dict per sub-graph, in shard order: obj_probs (K, 160) softmax, rel_probs (E, 26) sigmoid, edges (E, 2)
    local, gt_obj (K,), gt_rel (E, 26) re-indexed for θ, object_ids, scan, sg_number, split, theta."""
    import torch

    model.eval()
    out = []
    with torch.no_grad():
        for start in range(0, len(shardset), batch_size):
            raw = [shardset.item(i, theta) for i in range(start, min(start + batch_size, len(shardset)))]
            res = model(collate(raw))
            obj = torch.softmax(res["obj_logits"], -1).numpy()
            rel = torch.sigmoid(res["rel_logits"]).numpy()
            k = e = 0
            for it in raw:
                nk, ne = len(it["obj_labels"]), len(it["edges"])
                item = {"obj_probs": obj[k:k + nk], "rel_probs": rel[e:e + ne], "edges": it["edges"],
                        "gt_obj": it["obj_labels"], "gt_rel": it["rel_labels"].astype(np.int64),
                        "object_ids": it["object_ids"], "scan": it["scan"], "sg_number": it["sg_number"],
                        "split": it["split"], "theta": theta, "cardinal": it["cardinal"]}
                if keep_points:
                    item["points"] = it["points"]
                out.append(item)
                k, e = k + nk, e + ne
    return out
