"""`oar predict` on a whole scan: one graph of all objects, or overlapping sub-graphs of the training size?

The model is trained on 3DSSG sub-graphs of 5-9 neighbouring objects; a user's scan holds 20-80. This script
scores, on the ground-truth pairs of every sub-graph of generated scans the model never saw, three ways of
predicting them:
  given      the ground-truth sub-graph itself (what `oar export-graphs` does; a user has no such sub-graphs)
  whole      all objects of the scan in one graph (`oar predict --context whole`)
  subgraphs  every object's 9-object neighbourhood, merged per pair (`oar predict --context subgraphs`)
and prints PredCls R@50 / mR@50 (observer-dependent and -independent), SGCls R@50, Predicate R@1 and Object R@1
per frame, with the seconds spent predicting.

Usage (from the repository root; keep it on one core on a shared machine):
    OMP_NUM_THREADS=1 python bench/analyses/predict_whole_vs_subgraphs.py --checkpoint RUN/best.pt \\
        [--eval DIR | --scans 16 --seed 1] [--frames 0,90,180,270]
RUN: e.g. `oar train --shards SHARDS --out RUN --epochs 80 --lr 1e-3 --warmup-epochs 1 --threads 1` on
`oar preprocess --rscan samples/3RScan --ssg samples/3DSSG_subset --out SHARDS` (the `oar demo` settings).
Without --eval, scans are generated into a temporary folder with `oar make-samples` (seed != 0: not the samples).
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from oar_data.convert import multi_hot, sample_scan_objects
from oar_data.descriptors import all_pairs
from oar_data.frames import permute_labels
from oar_data.layout import RSCAN_DIR, RSCAN_JSON, SSG_DIR
from oar_data.rscan import read_3rscan_json, transforms_by_scan
from oar_data.scan import load_scan
from oar_data.ssg import filter_to_classes, read_relationships
from oar_data.vocab import read_vocabulary
from pipelines.evaluate import frame_metrics
from pipelines.predict_scan import forward_items, frame_item, predict_subgraphs, predict_whole
from pipelines.training.checkpoint import load_model

MODES = ("given", "whole", "subgraphs")


def generate(out: Path, scans: int, seed: int) -> Path:
    from oar_samplegen import SampleConfig
    from pipelines.make_samples import run

    run(SampleConfig(out=str(out), scans=scans, seed=seed, density=0.03, progress=False))
    return out


def scan_items(model, rscan: Path, scan: str, subgraphs, vocab, transforms, theta: int, seconds: dict,
               points: int, seed: int) -> dict[str, list[dict]]:
    """Per mode, one metrics item per ground-truth sub-graph of ``scan`` (its objects with vertices, all pairs)."""
    ply = load_scan(rscan, scan, transforms)
    ids = [int(i) for i in np.unique(ply.object_ids) if i >= 1]
    pts = sample_scan_objects(ply, scan, ids, points, seed)
    ids = [i for i in ids if i in pts]
    points0 = np.stack([pts[i] for i in ids])
    row = {oid: k for k, oid in enumerate(ids)}
    t = time.perf_counter()
    whole_obj, whole_rel, _ = predict_whole(model, points0, theta)
    seconds["whole"] += time.perf_counter() - t
    t = time.perf_counter()
    sub_obj, sub_rel, _, covered = predict_subgraphs(model, points0, theta)
    seconds["subgraphs"] += time.perf_counter() - t
    k = len(ids)
    out = {m: [] for m in MODES}
    for sg in subgraphs:
        members = [i for i in sg.objects if i in row]
        if len(members) < 2:
            continue
        local = {oid: n for n, oid in enumerate(members)}
        edges = all_pairs(len(members))
        gt = permute_labels(multi_hot(sg, local, edges, vocab.n_predicates), theta, vocab.predicates)
        gt_obj = np.array([vocab.classes.index(sg.objects[i]) for i in members])
        glob = np.array([row[i] for i in members])
        # all_pairs(k) row of global pair (s, o): s (k - 1) + o - (o > s)
        pair_row = glob[edges[:, 0]] * (k - 1) + glob[edges[:, 1]] - (glob[edges[:, 1]] > glob[edges[:, 0]])
        t = time.perf_counter()
        g_obj, g_rel = forward_items(model, [frame_item(points0[glob], theta)])[0]
        seconds["given"] += time.perf_counter() - t
        seconds["covered"] += int(covered[pair_row].sum())
        seconds["pairs"] += len(edges)
        for mode, obj, rel in (("given", g_obj, g_rel), ("whole", whole_obj[glob], whole_rel[pair_row]),
                               ("subgraphs", sub_obj[glob], sub_rel[pair_row])):
            out[mode].append({"obj_probs": obj, "rel_probs": rel, "edges": edges, "gt_obj": gt_obj, "gt_rel": gt})
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--eval", default=None, help="A sample set (3RScan/ + 3DSSG_subset/); default: generated.")
    ap.add_argument("--scans", type=int, default=16)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--frames", default="0,90,180,270")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    model, ck = load_model(args.checkpoint)
    points = int(ck["model_cfg"]["n_points"])
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.eval) if args.eval else generate(Path(tmp) / "eval", args.scans, args.seed)
        rscan, ssg = root / RSCAN_DIR, root / SSG_DIR
        vocab = read_vocabulary(ssg)
        transforms = transforms_by_scan(read_3rscan_json(rscan / RSCAN_JSON))
        by_scan: dict[str, list] = {}
        for name in ("train", "validation"):
            for sg in read_relationships(ssg / f"relationships_{name}.json", vocab):
                by_scan.setdefault(sg.scan, []).append(filter_to_classes(sg, vocab)[0])
        n_sg = sum(len(v) for v in by_scan.values())
        print(f"{len(by_scan)} generated scans, {n_sg} ground-truth sub-graphs ({root}); checkpoint {args.checkpoint}")
        header = (f"{'frame':>5} {'mode':<10} {'PredCls R@50':>12} {'mR@50':>7} {'dep mR@50':>9} {'ind mR@50':>9} "
                  f"{'SGCls R@50':>10} {'Pred R@1':>8} {'Obj R@1':>7} {'seconds':>7}")
        print(header)
        for theta in [int(t) for t in args.frames.split(",")]:
            seconds = {m: 0.0 for m in MODES} | {"covered": 0, "pairs": 0}
            items = {m: [] for m in MODES}
            with torch.no_grad():
                for scan, sgs in by_scan.items():
                    for mode, its in scan_items(model, rscan, scan, sgs, vocab, transforms, theta, seconds,
                                                points, 0).items():
                        items[mode] += its
            for mode in MODES:
                m = frame_metrics(items[mode], vocab.predicates)
                print(f"{theta:>5} {mode:<10} {m['predcls']['R@50']:>12.2f} {m['predcls']['mR@50']:>7.2f} "
                      f"{m['dep_mR@50']:>9.2f} {m['ind_mR@50']:>9.2f} {m['sgcls']['R@50']:>10.2f} "
                      f"{m['predicate']['R@1']:>8.2f} {m['object']['R@1']:>7.2f} {seconds[mode]:>7.2f}")
            print(f"      ground-truth pairs inside some 9-object neighbourhood: {seconds['covered']} of "
                  f"{seconds['pairs']}")


if __name__ == "__main__":
    main()
