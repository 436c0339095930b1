"""Time oar_eval.metrics.evaluate_all on random items of real 3DSSG size.

Default: 4 observer frames x 548 sub-graphs of 9 objects and all 72 ordered edges (39,456 edges per
frame), 160 classes, 26 predicates. The evaluate command's goal is <= 60 s for all 4 frames.

    python bench/bench_metrics.py [--frames 4] [--items 548] [--seed 0] [--no-constraint]
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from oar_eval import metrics


def random_items(rng: np.random.Generator, n_items: int, n_obj: int = 9, n_cls: int = 160, n_pred: int = 26):
    """Items shaped like the model's output: float32 softmax/sigmoid, ~1.5 % GT predicate density."""
    edges = np.array([(i, j) for i in range(n_obj) for j in range(n_obj) if i != j], dtype=np.int64)
    items = []
    for _ in range(n_items):
        gt_obj = rng.integers(0, n_cls, n_obj)
        logits = rng.normal(size=(n_obj, n_cls)) * 2
        logits[np.arange(n_obj), gt_obj] += rng.normal(3.0, 2.0, n_obj)  # partly right, like a trained model
        obj_probs = np.exp(logits - logits.max(1, keepdims=True))
        obj_probs /= obj_probs.sum(1, keepdims=True)
        gt_rel = (rng.random((len(edges), n_pred)) < 0.015).astype(np.int64)
        rel_logits = rng.normal(-3.0, 2.0, gt_rel.shape) + 3.0 * gt_rel
        items.append(dict(obj_probs=obj_probs.astype(np.float32), gt_obj=gt_obj, edges=edges,
                          rel_probs=(1 / (1 + np.exp(-rel_logits))).astype(np.float32), gt_rel=gt_rel))
    return items


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=4)
    ap.add_argument("--items", type=int, default=548)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-constraint", action="store_true", help="also time topk_each=None SGCls/PredCls")
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    frames = [random_items(rng, args.items) for _ in range(args.frames)]
    n_edges = sum(len(it["edges"]) for it in frames[0])
    total = 0.0
    for f, items in enumerate(frames):
        t0 = time.perf_counter()
        res = metrics.evaluate_all(items)
        dt = time.perf_counter() - t0
        total += dt
        print(f"frame {f}: evaluate_all {dt:.2f} s ({len(items)} items, {n_edges} edges); "
              f"PredCls R@50 {res['predcls']['R@50']:.2f}, SGCls R@50 {res['sgcls']['R@50']:.2f}, "
              f"Triplet R@100 {res['triplet']['R@100']:.2f}")
    print(f"total evaluate_all over {args.frames} frames: {total:.2f} s")
    if args.no_constraint:
        for mode in ("predcls", "sgcls"):
            t0 = time.perf_counter()
            metrics.scene_recall(frames[0], mode, topk_each=None)
            print(f"{mode} topk_each=None, one frame: {time.perf_counter() - t0:.2f} s")


if __name__ == "__main__":
    main()
