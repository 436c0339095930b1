"""Real vs generated relationship statistics, generation speed and directional agreement of sampled points.

    python bench/analyses/sample_stats.py --scans 60 --seed 0 [--density 1.0] [--out bench/out/samples]
        [--real PATH/3DSSG_subset/relationships_validation.json]

real = a 3DSSG relationships file: by default the excerpt in tests/data/real/ (73 sub-graphs of the first 25
validation scans); docs/sample-statistics.md was made with --real on the full official file (548 sub-graphs of
157 scans), so its "real" column differs from the default's. generated = the train and validation files of a
fresh sample set. Prints a markdown table.
"""
from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

import numpy as np

from oar_data.layout import ALIGNED, RSCAN_DIR, SSG_DIR, relationships_file
from oar_data.ply import read_ply
from oar_data.sampling import faces_by_object, sample_surface
from oar_samplegen import SampleConfig, make_samples
from oar_samplegen.stats import RelStats, relationship_stats

ROOT = Path(__file__).resolve().parents[2]

REAL = ROOT / "tests" / "data" / "real" / SSG_DIR / relationships_file("validation")  # the excerpt
SIDE = {"left": (0, -1), "right": (0, 1), "front": (1, -1), "behind": (1, 1)}


def _rows(r: RelStats, g: RelStats) -> list[tuple[str, str, str]]:
    pct = lambda a, b: f"{100 * a / max(b, 1):.1f} %"  # noqa: E731
    out = [("sub-graphs / scans", f"{r.subgraphs} / {r.scans}", f"{g.subgraphs} / {g.scans}"),
           ("sub-graphs per scan", f"{r.subgraphs / r.scans:.2f}", f"{g.subgraphs / g.scans:.2f}"),
           ("objects per sub-graph (mean)", f"{r.objects_mean:.2f}", f"{g.objects_mean:.2f}"),
           ("sub-graphs with 9 objects", pct(r.objects_hist.get(9, 0), r.subgraphs),
            pct(g.objects_hist.get(9, 0), g.subgraphs)),
           ("relationship rows per sub-graph", f"{r.rows / r.subgraphs:.1f}", f"{g.rows / g.subgraphs:.1f}"),
           ("share of `none` pairs", pct(r.pairs - r.labelled, r.pairs), pct(g.pairs - g.labelled, g.pairs))]
    for s in ("floor", "wall", "ceiling"):
        per = [f"{x.structure.get(s, 0) / x.subgraphs:.2f}" for x in (r, g)]
        out.append((f"{s} per sub-graph", *per))
    out.append(("walls per scan (distinct, in its sub-graphs)", f"{r.walls_mean:.2f}", f"{g.walls_mean:.2f}"))
    out.append(("scans with 7 or more walls", *[pct(sum(v for k, v in x.walls_hist.items() if k >= 7), x.scans)
                                                for x in (r, g)]))
    for k in (1, 2, 3, 4, 5):
        out.append((f"labelled pairs with {k} label(s)", *[pct(x.labels_hist.get(k, 0), x.labelled) for x in (r, g)]))
    for name in r.cooccur:
        out.append((f"labelled pairs: {name}", *[pct(x.cooccur.get(name, 0), x.labelled) for x in (r, g)]))
    out.append(("symmetric rows with their reverse", f"{100 * r.reverse_ok:.1f} %", f"{100 * g.reverse_ok:.1f} %"))
    for name in list(r.predicates) + [p for p in g.predicates if p not in r.predicates]:
        out.append((f"rows: {name}", pct(r.predicates.get(name, 0), r.rows), pct(g.predicates.get(name, 0), g.rows)))
    return out


def table(r: RelStats, g: RelStats) -> str:
    lines = ["| statistic | real (validation) | generated |", "|---|---|---|"]
    return "\n".join(lines + [f"| {a} | {b} | {c} |" for a, b, c in _rows(r, g)])


def sampled_agreement(out: Path, n_points: int, seed: int = 0) -> tuple[int, int]:
    """Directional rows whose sign holds for centroids of n area-weighted surface points (aligned frames)."""
    rng = np.random.default_rng(seed)
    ok = total = 0
    for split in ("train", "validation"):
        data = json.loads((out / SSG_DIR / relationships_file(split)).read_text())
        for sg in data["scans"]:
            scan = read_ply(out / RSCAN_DIR / sg["scan"] / ALIGNED)
            groups = faces_by_object(scan.object_ids.astype(np.int64), scan.faces)
            cent = {int(k): sample_surface(scan.vertices, groups[int(k)][0], n_points, rng).mean(0)
                    for k in sg["objects"]}
            for s, o, _, name in sg["relationships"]:
                if name in SIDE:
                    axis, sign = SIDE[name]
                    total += 1
                    ok += np.sign(cent[s][axis] - cent[o][axis]) == sign
    return ok, total


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scans", type=int, default=60)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--density", type=float, default=1.0)
    ap.add_argument("--out", default=str(ROOT / "bench" / "out" / "samples"))
    ap.add_argument("--real", default=str(REAL), help="the real relationships JSON to compare with")
    args = ap.parse_args()
    out = Path(args.out)
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    summary = make_samples(SampleConfig(out=str(out), scans=args.scans, seed=args.seed, density=args.density))
    dt = time.perf_counter() - t0
    v = np.array(summary.vertices)
    print(f"generated {len(v)} scans in {dt:.1f} s: {len(v) / dt:.2f} scans/s, {dt / len(v):.3f} s/scan; "
          f"vertices per scan median {int(np.median(v))} (min {v.min()}, max {v.max()})")
    gen = {"scans": []}
    for split in ("train", "validation"):
        gen["scans"] += json.loads((out / SSG_DIR / relationships_file(split)).read_text())["scans"]
    real = relationship_stats(json.loads(Path(args.real).read_text()))
    print(table(real, relationship_stats(gen)))
    for n in (128, 1024):
        ok, total = sampled_agreement(out, n)
        print(f"directional rows whose sign holds for centroids of {n} sampled surface points: "
              f"{ok}/{total} = {100 * ok / total:.2f} %")


if __name__ == "__main__":
    main()
