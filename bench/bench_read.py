"""Reading training items: from the shards vs re-parsing each item's PLY as the anchor codebases do.

    python bench/bench_read.py --data WORK/samples-400-0 --shards WORK/sh-j2

(WORK: the --work folder of bench/bench_preprocess.py, which generates and preprocesses these.)

Shards: every train sub-graph via ShardSet.item + collate in batches of 8 (what the trainer streams).
Anchors: per item, load the scan's PLY (trimesh.load(process=False), as the anchors do, and our read_ply), select the
sub-graph's objects and sample 128 points each. Both in this one run; the ratio is printed.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np


def anchor_item(folder: Path, sg, use_trimesh: bool, rng) -> list[np.ndarray]:
    from oar_data.ply import read_ply

    path = folder / sg.scan / "labels.instances.align.annotated.v2.ply"
    if use_trimesh:
        import trimesh

        mesh = trimesh.load(path, process=False)
        v = np.asarray(mesh.vertices)
        ids = np.asarray(mesh.metadata["_ply_raw"]["vertex"]["data"]["objectId"]).ravel()
    else:
        s = read_ply(path)
        v, ids = s.vertices, s.object_ids
    out = []
    for oid in sg.objects:
        pts = v[ids == oid]
        if len(pts):
            out.append(pts[rng.choice(len(pts), 128, replace=len(pts) < 128)])
    return out


def main() -> None:
    from oar_data.ssg import read_relationships
    from oar_data.stream import ShardSet, collate
    from oar_data.vocab import bundled_vocabulary

    ap = argparse.ArgumentParser()
    ap.add_argument("--data", required=True)
    ap.add_argument("--shards", required=True)
    ap.add_argument("--anchor-items", type=int, default=40)
    a = ap.parse_args()
    s = ShardSet(a.shards, "train")
    t = time.perf_counter()
    for start in range(0, len(s), 8):
        collate([s.item(i, 0) for i in range(start, min(start + 8, len(s)))])
    shard_per_item = (time.perf_counter() - t) / len(s)
    sgs = read_relationships(Path(a.data) / "3DSSG_subset" / "relationships_train.json", bundled_vocabulary())
    sgs = sgs[: a.anchor_items]
    rng = np.random.default_rng(0)
    res = {}
    for name, tm in (("trimesh", True), ("read_ply", False)):
        t = time.perf_counter()
        for sg in sgs:
            anchor_item(Path(a.data) / "3RScan", sg, tm, rng)
        res[name] = (time.perf_counter() - t) / len(sgs)
    print(f"shards: {shard_per_item * 1e3:.3f} ms per item over {len(s)} train sub-graphs (first epoch, cold cache)")
    for name, v in res.items():
        print(f"re-parse PLY per item ({name}): {v * 1e3:.1f} ms per item over {len(sgs)} items "
              f"-> shards {v / shard_per_item:.0f}x faster")


if __name__ == "__main__":
    main()
