"""How much each relation pathway of a trained OAR model contributes, per predicate group and frame.

With FSOE and OAGE the object states h and the observer-independent pathway z_ind are the same in every frame;
only z_dep (from d_dep) changes with θ. So every change of an observer-independent (C_ind) probability between
frames comes through z_dep and the merge. For each cardinal frame this prints, on the validation split:

- PredCls R@50, observer-dependent and -independent mR@50 of the model as it is;
- the same with z_dep frozen at its 0° value (the frame then reaches no logit at all: C_dep columns must come
  from z_ind alone, so dep mR@50 shows what z_dep carries), and with z_ind replaced by its mean over edges;
- mean |Δp| of the C_ind and C_dep probabilities against 0° (how much the frame moves each group).

    python bench/analyses/pathway_contributions.py --checkpoint RUN/best.pt --shards SHARDS [--batch-size 32]
"""
from __future__ import annotations

import argparse

import numpy as np

from oar_data.frames import CARDINAL


def pathway_logits(model, z_ind, z_dep):
    """The unified logits from given pathway states (the merge and the classifier of OARModel)."""
    import torch

    return model.rel_cls(model.merge(torch.cat([z_ind, z_dep], dim=-1)))


def predict(model, shardset, batch_size: int) -> dict:
    """{variant: {θ: [items]}} for the variants as-is / frozen-dep / mean-ind."""
    import torch

    from oar_data.stream import collate
    from pipelines.graphs.predict_shards import _items

    out = {v: {t: [] for t in CARDINAL} for v in ("model", "z_dep frozen at 0°", "z_ind mean")}
    model.eval()
    with torch.no_grad():
        for start in range(0, len(shardset), batch_size):
            idx = range(start, min(start + batch_size, len(shardset)))
            raws = {t: [shardset.item(i, t) for i in idx] for t in CARDINAL}
            batches = {t: model._prepare(collate(raws[t])) for t in CARDINAL}
            nodes = model.nodes(batches[0])
            src, dst = batches[0]["edge_index"]
            _, z_ind = model.gnn_ind(nodes["h"], model.phi_ind(model.descriptors(batches[0], model.ind_keys)),
                                     src, dst)
            z_dep = {}
            for t in CARDINAL:
                b = batches[t]
                _, z_dep[t] = model.gnn_dep(nodes["h"], model.phi_dep(model.descriptors(b, model.dep_keys)),
                                            src, dst)
            mean_ind = z_ind.mean(0, keepdim=True).expand_as(z_ind)
            for t in CARDINAL:
                for name, zi, zd in (("model", z_ind, z_dep[t]), ("z_dep frozen at 0°", z_ind, z_dep[0]),
                                     ("z_ind mean", mean_ind, z_dep[t])):
                    res = {"obj_logits": nodes["obj_logits"], "rel_logits": pathway_logits(model, zi, zd)}
                    out[name][t] += _items(raws[t], res, t, False)
    return out


def main() -> None:
    from oar_data.stream import ShardSet
    from oar_data.types import Vocabulary
    from pipelines.evaluate import frame_metrics
    from pipelines.training.checkpoint import load_model

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--shards", required=True)
    ap.add_argument("--batch-size", type=int, default=32)
    args = ap.parse_args()
    model, ck = load_model(args.checkpoint)
    if model.frame_invariant != ("nodes", "z_ind"):
        raise SystemExit(f"{args.checkpoint}: needs the full OAR switches (FSOE, OAGE, specialisation)")
    shardset = ShardSet(args.shards, "validation")
    vocab = Vocabulary(classes=tuple(ck["classes"]), relationships=tuple(ck["relationships"]))
    dep, ind = list(vocab.dep_columns), list(vocab.ind_columns)
    preds = predict(model, shardset, args.batch_size)
    print(f"{len(shardset)} validation sub-graphs; {args.checkpoint}")
    print(f"{'variant':<20} {'θ':>4} {'R@50':>6} {'dep mR@50':>10} {'ind mR@50':>10} {'|Δp| ind':>9} {'|Δp| dep':>9}")
    for name, by_frame in preds.items():
        ref = np.concatenate([it["rel_probs"] for it in by_frame[0]])
        for t in CARDINAL:
            m = frame_metrics(by_frame[t], vocab.predicates)
            p = np.concatenate([it["rel_probs"] for it in by_frame[t]])
            # C_dep columns are permuted by the frame: compare each group as a set only for C_ind
            d_ind = np.abs(p[:, ind] - ref[:, ind]).mean()
            d_dep = np.abs(np.sort(p[:, dep], 1) - np.sort(ref[:, dep], 1)).mean()
            print(f"{name:<20} {t:>4} {m['predcls']['R@50']:>6.1f} {m['dep_mR@50']:>10.1f} {m['ind_mR@50']:>10.1f} "
                  f"{d_ind:>9.4f} {d_dep:>9.4f}")


if __name__ == "__main__":
    main()
