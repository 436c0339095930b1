"""Where generated and real objects differ, as the model sees them: statistics of each object's sampled points.

    python bench/analyses/geometry_gap.py --set generated=SHARDS --set dev=REAL_SHARDS [--split all] [--min 2]

Each SET is `oar preprocess` output (the points the model reads: 128 per object, stored in the reference frame).
For every object it measures, from those points alone:

- ``log_L``: log of the object's largest yaw-invariant box length (``oar_data.descriptors``), its size;
- ``flat``: Lz / max(L1, L2), how flat or tall it is;
- ``bottom``: share of points in the lowest tenth of its height; a scanner rarely sees undersides and floor
  contacts, a closed generated mesh has them;
- ``offset``: distance of the points' xy centroid from the centre of their xy extent, over that extent; one-sided
  (partly seen) objects sit off centre;
- ``repeats``: share of repeated points (objects with fewer vertices than points, on vertex-only scans);
- ``spacing_cv``: coefficient of variation of each point's nearest-neighbour distance, how unevenly the surface is
  sampled;
- ``thickness_mm``: the smallest principal standard deviation of the points, in millimetres: how far a flat
  object's points (a floor, a wall, a picture) stray from their plane.

It prints the median of each per class (classes with at least ``--min`` objects in every set) and per class
family (the generator's catalog categories). Figures on generated sets are figures of the generator; a real set
is named by its NAME.
"""
from __future__ import annotations

import argparse
from collections import defaultdict

import numpy as np

from oar_data.descriptors import object_stats
from oar_data.schema import SPLITS
from oar_data.stream import ShardSet
from oar_samplegen.catalog import family

STATS = ("log_L", "flat", "bottom", "offset", "repeats", "spacing_cv", "thickness_mm")


def point_stats(points: np.ndarray) -> dict[str, np.ndarray]:
    """points: (K, P, 3) -> each of STATS, (K,) per object."""
    eta = object_stats(points)["eta"]
    l1, l2, lz = np.exp(eta[:, 0]), np.exp(eta[:, 1]), np.exp(eta[:, 4])
    z = points[..., 2]
    z0, h = z.min(1, keepdims=True), np.maximum(np.ptp(z, 1, keepdims=True), 1e-6)
    lo, hi = points[..., :2].min(1), points[..., :2].max(1)
    extent = np.maximum(np.linalg.norm(hi - lo, axis=1), 1e-6)
    offset = np.linalg.norm(points[..., :2].mean(1) - (lo + hi) / 2, axis=1) / extent
    d = np.linalg.norm(points[:, :, None] - points[:, None], axis=-1)
    d[:, np.arange(points.shape[1]), np.arange(points.shape[1])] = np.inf
    nn = d.min(2)
    repeats = (nn == 0).mean(1)
    # over the distinct points (a repeat's distance 0 says nothing of the spacing); nan with fewer than 2 of them
    nz = np.where(nn > 0, nn, np.nan)
    valid = (nn > 0).sum(1) >= 2
    with np.errstate(invalid="ignore", divide="ignore"):
        cv = np.where(valid, np.nanstd(np.where(valid[:, None], nz, 1.0), 1)
                      / np.nanmean(np.where(valid[:, None], nz, 1.0), 1), np.nan)
    c = points.astype(np.float64) - points.mean(1, keepdims=True)
    smallest = np.linalg.eigvalsh(np.einsum("kpi,kpj->kij", c, c) / points.shape[1])[:, 0]
    return {"log_L": np.log(np.maximum(np.maximum(l1, lz), 1e-3)), "flat": lz / np.maximum(np.maximum(l1, l2), 1e-3),
            "bottom": ((z - z0) < 0.1 * h).mean(1), "offset": offset, "repeats": repeats, "spacing_cv": cv,
            "thickness_mm": 1000 * np.sqrt(np.maximum(smallest, 0.0))}


def set_objects(root: str, split: str) -> tuple[list[str], np.ndarray, dict[str, np.ndarray]]:
    """Every object of the split's sub-graphs once per (scan, instance): (classes, class ids, STATS arrays)."""
    seen, pts, cls = set(), [], []
    names: list[str] = []
    for name in SPLITS if split == "all" else (split,):
        s = ShardSet(root, name)
        names = list(s.manifest["classes"])
        for i in range(len(s)):
            it = s.item(i)
            for k, (c, inst) in enumerate(zip(it["obj_labels"], it["object_ids"])):
                key = (it["scan"], int(inst))
                if key not in seen:
                    seen.add(key)
                    pts.append(it["points"][k])
                    cls.append(int(c))
    cls_arr = np.array(cls, np.int64)
    stacked = np.stack(pts).astype(np.float64)
    parts = [point_stats(stacked[k:k + 512]) for k in range(0, len(stacked), 512)]  # (512, P, P) distances at most
    return names, cls_arr, {key: np.concatenate([p[key] for p in parts]) for key in STATS}


def table(sets: dict[str, tuple], min_count: int, key) -> list[str]:
    """Markdown rows: per group (``key`` maps a class name to its group), each set's object count and STATS medians."""
    groups: dict[str, dict[str, list[int]]] = defaultdict(dict)
    for set_name, (names, cls, _) in sets.items():
        for j, c in enumerate(cls):
            groups[key(names[c])].setdefault(set_name, []).append(j)
    head = "| group | set | objects | " + " | ".join(STATS) + " |"
    out = [head, "|" + "---|" * (3 + len(STATS))]
    for g in sorted(groups):
        if any(len(groups[g].get(s, [])) < min_count for s in sets):
            continue
        for set_name, (_, _, st) in sets.items():
            idx = groups[g][set_name]
            med = " | ".join(f"{np.nanmedian(st[k][idx]):.2f}" for k in STATS)
            out.append(f"| {g} | {set_name} | {len(idx)} | {med} |")
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--set", action="append", required=True, metavar="NAME=SHARDS")
    ap.add_argument("--split", default="all", choices=(*SPLITS, "all"))
    ap.add_argument("--min", type=int, default=2, help="objects a class needs in every set to be listed")
    a = ap.parse_args(argv)
    sets = {}
    for spec in a.set:
        name, _, root = spec.partition("=")
        sets[name] = set_objects(root, a.split)
    print("## per class family (medians)\n")
    print("\n".join(table(sets, 1, family)))
    print("\n## per class (medians)\n")
    print("\n".join(table(sets, a.min, lambda n: n)))


if __name__ == "__main__":
    main()
