"""How the scene's x and y axes differ, in labels and in geometry: are the horizontal axes exchangeable?

    python bench/analyses/axis_statistics.py [--real FILE.json ...] [--scans 120 --seed 0 --density 0.05]
        [--heading entrance|uniform] [--symmetric-rule R] [--rscan-json 3RScan.json]
        [--dataset RSCAN_DIR SSG_DIR ...] [--keep DIR]

A model that drops points at 90° but not at 180° has learnt something in which x and y are not exchangeable. This
prints, per source, one table column:

- labels (any relationships JSON): rows of left/right against front/behind (as in the file, and unique
  (scan, subject, object, predicate) rows, since sub-graphs overlap), and the ordered pairs with a directional
  label: on the x axis only, on y only, on both.
- geometry (where the scans are there: a generated benchmark, or ``--dataset`` folders such as a real 3RScan +
  3DSSG download), from semseg.v2.json boxes moved into the reference frame with 3RScan.json:
  * object yaw against the scene axes: the box's horizontal axis, folded to its deviation from the nearest of
    x / y (0-45°; uniform yaw gives a third in each 15° bin; walls-along-the-axes rooms give 0-15° only);
  * yaw of pairs of objects of one scan against each other (the same fold): how much a room's furniture shares
    one set of axes, whatever the scene frame;
  * the direction of each directional relation (box centre of subject minus object): its angle from the x axis
    (0° along x, 90° along y), separately for left/right and front/behind rows, and its deviation from the
    object's own box axes (0-45°: relations that run along the furniture);
  * the share of objects whose longer horizontal side runs nearer x than y (50 % when the geometry is
    exchangeable; a 180° turn keeps it, a 90° turn gives 100 % minus it);
  * the extents: mean abs(Δx) and abs(Δy) over all ordered object pairs of a sub-graph (equal when the geometry is
    exchangeable), and the scan extents along x and y;
  * 3RScan.json rescan -> reference rotations: the yaw of each, folded as above (scans captured at any heading
    give a uniform fold), and by the nearest quadrant (0 / 90 / 180 / 270°: a quarter each when the scans of a
    room start at independent headings; the real file has 43 % near 0°, see oar_samplegen/heading.py).

The default sources: the real validation slice in tests/data/real (labels only: no meshes ship with the tests)
and a benchmark generated with `oar make-samples` (--scans/--seed/--density, into a temporary folder unless
--keep). Box centres stand in for the vertex centroids the labels are computed from, so angles near a
threshold are approximate. Nothing here changes the generator's code (--symmetric-rule swaps its labelling rule
in this process only).
"""
from __future__ import annotations

import argparse
import contextlib
import json
import math
import shutil
import sys
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np

from oar_data.ids import check_scan_id
from oar_data.layout import RSCAN_DIR, RSCAN_JSON, SEMSEG, SSG_DIR, relationships_file
from oar_data.registry import HEADINGS
from oar_data.rscan import read_3rscan_json, read_semseg, transforms_by_scan

ROOT = Path(__file__).resolve().parents[2]

REAL = ROOT / "tests" / "data" / "real" / SSG_DIR / relationships_file("validation")
REAL_RSCAN = ROOT / "tests" / "data" / "real" / RSCAN_DIR / RSCAN_JSON
X_PREDICATES, Y_PREDICATES = ("left", "right"), ("front", "behind")
STRUCTURE = ("floor", "wall", "ceiling")
BINS = (0.0, 15.0, 30.0, 45.0 + 1e-9)
AXIS_BINS = (0.0, 30.0, 60.0, 90.0 + 1e-9)


# ----------------------------------------------------------------------------------------------- angles
def fold45(deg: np.ndarray) -> np.ndarray:
    """Angles (degrees) -> deviation from the nearest multiple of 90°, in [0, 45]."""
    r = np.mod(deg, 90.0)
    return np.minimum(r, 90.0 - r)


def from_x_axis(d: np.ndarray) -> np.ndarray:
    """(N, 2) displacements -> angle from the x axis in [0, 90] (0: along x, 90: along y)."""
    return np.degrees(np.arctan2(np.abs(d[:, 1]), np.abs(d[:, 0])))


def box_yaw(axes: np.ndarray) -> float:
    """(3, 3) box axes as columns (reference frame) -> yaw (degrees) of the most horizontal of them."""
    horiz = np.linalg.norm(axes[:2], axis=0)
    k = int(np.argmax(horiz))
    return math.degrees(math.atan2(axes[1, k], axes[0, k]))


def shares(values, bins) -> list[float]:
    """% of values in each [bins[i], bins[i + 1])."""
    values = np.asarray(values, dtype=np.float64)
    if not len(values):
        return [float("nan")] * (len(bins) - 1)
    counts, _ = np.histogram(values, bins=bins)
    return list(100.0 * counts / len(values))


# ----------------------------------------------------------------------------------------------- labels
def label_stats(path: Path) -> dict:
    """Directional row counts and pair classes of one relationships JSON (read as plain JSON)."""
    data = json.loads(path.read_text(encoding="utf-8"))
    rows, unique = Counter(), Counter()
    pairs: dict[tuple, set] = {}
    seen = set()
    for entry in data["scans"]:
        scan = check_scan_id(path, "scan", entry["scan"])
        for s, o, _idx, name in entry["relationships"]:
            rows[name] += 1
            key = (scan, s, o, name)
            if key not in seen:
                seen.add(key)
                unique[name] += 1
                if name in X_PREDICATES + Y_PREDICATES:
                    pairs.setdefault((scan, s, o), set()).add(name)
    x_only = sum(1 for p in pairs.values() if p & set(X_PREDICATES) and not p & set(Y_PREDICATES))
    y_only = sum(1 for p in pairs.values() if p & set(Y_PREDICATES) and not p & set(X_PREDICATES))
    both = len(pairs) - x_only - y_only
    return {"subgraphs": len(data["scans"]), "rows": rows, "unique": unique, "pairs": len(pairs), "x_only": x_only,
            "y_only": y_only, "both": both, "pair_labels": pairs}


def x_shares(pairs: dict[tuple, set], min_rows: int = 10) -> np.ndarray:
    """Per scan with >= min_rows directional rows: the share of them that are left/right. A labelling rule that
    treats x and y alike, on scans captured at unrelated headings, puts many scans below 0.5; a rule that favours
    one axis puts nearly all of them above."""
    per: dict[str, list[int]] = {}
    for (scan, _s, _o), names in pairs.items():
        c = per.setdefault(scan, [0, 0])
        c[0] += len(names & set(X_PREDICATES))
        c[1] += len(names & set(Y_PREDICATES))
    return np.array([x / (x + y) for x, y in per.values() if x + y >= min_rows])


def rescan_agreement(pairs: dict[tuple, set], rscan_json: Path) -> list[tuple[int, float, int]]:
    """For rescans and their reference in the same labels: the share of their common directional pairs (>= 5)
    with the same labels, per rescan -> reference yaw quadrant (0..3) as (quadrant, mean share, rescans). Labels in
    each scan's own frame would agree near 0° only (left and right swap at 180°); labels in the reference frame
    agree alike at every yaw."""
    envs = read_3rscan_json(rscan_json)
    transforms = transforms_by_scan(envs)
    reference = {rid: env.reference for env in envs for rid in env.rescans}
    by_scan: dict[str, dict] = {}
    for (scan, s, o), names in pairs.items():
        by_scan.setdefault(scan, {})[(s, o)] = names
    shares_by_q: dict[int, list[float]] = {}
    for scan, labels in by_scan.items():
        ref = by_scan.get(reference.get(scan, ""))
        if ref is None or transforms.get(scan) is None:
            continue
        common = set(labels) & set(ref)
        if len(common) >= 5:
            t = transforms[scan]
            q = int(quadrants(math.degrees(math.atan2(t[1, 0], t[0, 0]))))
            shares_by_q.setdefault(q, []).append(float(np.mean([labels[p] == ref[p] for p in common])))
    return [(q, float(np.mean(v)), len(v)) for q, v in sorted(shares_by_q.items())]


# ----------------------------------------------------------------------------------------------- geometry
def reference_boxes(rscan: Path, scan: str, transform: np.ndarray) -> dict[int, tuple]:
    """objectId -> (label, centre (3,), axes (3, 3) columns, axes lengths (3,)), in the reference frame."""
    boxes = {}
    for oid, b in read_semseg(rscan / scan / SEMSEG).items():
        centre = transform[:3, :3] @ np.asarray(b.centroid) + transform[:3, 3]
        boxes[oid] = (b.label, centre, transform[:3, :3] @ np.asarray(b.axes), np.asarray(b.axes_lengths))
    return boxes


def long_side_from_x(axes: np.ndarray, lengths: np.ndarray) -> float:
    """Angle (degrees, 0-90) of a box's longer horizontal side from the x axis (0: along x, 90: along y), the
    direction taken modulo 180°: a 180° turn keeps it, a 90° turn maps a to 90 - a."""
    horiz = np.argsort(-np.linalg.norm(axes[:2], axis=0))[:2]  # the two most horizontal box axes
    k = horiz[int(np.argmax(lengths[horiz]))]
    return float(from_x_axis(axes[:2, k][None])[0])


def geometry_stats(rscan: Path, ssg: Path) -> dict:
    """The geometric statistics of the module docstring over the train and validation sub-graphs."""
    transforms = transforms_by_scan(read_3rscan_json(rscan / RSCAN_JSON))
    yaw, pair_yaw, extents, long_side = [], [], [], []
    dirs = {"x": [], "y": []}
    along_object = {"x": [], "y": []}
    abs_dx, abs_dy = [], []
    done_scans = set()
    for split in ("train", "validation"):
        path = ssg / relationships_file(split)
        if not path.exists():
            continue
        for entry in json.loads(path.read_text(encoding="utf-8"))["scans"]:
            scan = check_scan_id(path, "scan", entry["scan"])
            transform = transforms.get(scan)
            if transform is None or not (rscan / scan / SEMSEG).exists():
                continue
            boxes = reference_boxes(rscan, scan, transform)
            members = [int(k) for k in entry["objects"] if int(k) in boxes]
            if scan not in done_scans:  # per scan: yaw of every object, pairs of objects, extents
                done_scans.add(scan)
                items = [k for k, b in boxes.items() if b[0] not in STRUCTURE]
                y = [box_yaw(boxes[k][2]) for k in items]
                long_side += [long_side_from_x(boxes[k][2], boxes[k][3]) for k in items]
                yaw += y
                pair_yaw += [float(fold45(np.array(a - b))) for i, a in enumerate(y) for b in y[i + 1:]]
                centres = np.array([boxes[k][1] for k in items]) if items else np.zeros((0, 3))
                if len(centres) > 1:
                    extents.append(centres.max(0)[:2] - centres.min(0)[:2])
            for i in members:
                for j in members:
                    if i != j and boxes[i][0] not in STRUCTURE and boxes[j][0] not in STRUCTURE:
                        d = boxes[i][1] - boxes[j][1]
                        abs_dx.append(abs(d[0]))
                        abs_dy.append(abs(d[1]))
            for s, o, _idx, name in entry["relationships"]:
                if s not in boxes or o not in boxes or name not in X_PREDICATES + Y_PREDICATES:
                    continue
                axis = "x" if name in X_PREDICATES else "y"
                d = (boxes[s][1] - boxes[o][1])[:2]
                dirs[axis].append(float(from_x_axis(d[None])[0]))
                along_object[axis].append(float(fold45(np.array(math.degrees(math.atan2(d[1], d[0]))
                                                                 - box_yaw(boxes[o][2])))))
    rot = [math.degrees(math.atan2(t[1, 0], t[0, 0])) for t in transforms.values() if t is not None]
    ext = np.array(extents) if extents else np.zeros((0, 2))
    return {"scans": len(done_scans), "yaw": fold45(np.array(yaw)), "pair_yaw": np.array(pair_yaw), "dirs": dirs,
            "along_object": along_object, "abs_dx": float(np.mean(abs_dx)) if abs_dx else float("nan"),
            "abs_dy": float(np.mean(abs_dy)) if abs_dy else float("nan"), "extent": ext, "long_side": long_side,
            "rescan_yaw": np.array([r for r in rot if abs(r) > 1e-6])}


def rescan_yaws(rscan_json: Path) -> np.ndarray:
    """Yaw (degrees) of every rescan -> reference rotation of a 3RScan.json."""
    rot = [math.degrees(math.atan2(t[1, 0], t[0, 0])) for t in transforms_by_scan(read_3rscan_json(rscan_json)).values()
           if t is not None and not np.allclose(t, np.eye(4))]
    return np.array(rot)


def quadrants(deg: np.ndarray) -> np.ndarray:
    """Yaws (degrees) -> the nearest of 0 / 90 / 180 / 270 (as 0..3): independent headings give a quarter each."""
    return np.floor(np.mod(np.asarray(deg) + 45.0, 360.0) / 90.0)


def rescan_rows(rescan: np.ndarray | None) -> list[tuple[str, str]]:
    folded = [] if rescan is None else fold45(rescan)
    quad = [] if rescan is None else quadrants(rescan)
    return [("rescan→reference yaw, from nearest axis: 0-15 / 15-30 / 30-45°", fmt_shares(folded, BINS)),
            ("rescan→reference yaw, nearest of 0 / 90 / 180 / 270°", fmt_shares(quad, (0, 1, 2, 3, 4)))]


# ----------------------------------------------------------------------------------------------- the table
def fmt_shares(values, bins) -> str:
    if not len(values):
        return "–"
    return " / ".join(f"{v:.0f}" for v in shares(values, bins)) + f" % (n={len(values)})"


def label_rows(st: dict) -> list[tuple[str, str]]:
    r, u = st["rows"], st["unique"]
    x, y = sum(r[n] for n in X_PREDICATES), sum(r[n] for n in Y_PREDICATES)
    ux, uy = sum(u[n] for n in X_PREDICATES), sum(u[n] for n in Y_PREDICATES)
    p = max(st["pairs"], 1)
    xs = x_shares(st["pair_labels"])
    return [("sub-graphs", f"{st['subgraphs']}"),
            ("rows: left / right / front / behind", " / ".join(str(r[n]) for n in X_PREDICATES + Y_PREDICATES)),
            ("rows: left+right vs front+behind (ratio)", f"{x} vs {y} ({x / max(y, 1):.2f})"),
            ("unique rows: left+right vs front+behind (ratio)", f"{ux} vs {uy} ({ux / max(uy, 1):.2f})"),
            ("directional pairs: x only / y only / both", f"{100 * st['x_only'] / p:.0f} / {100 * st['y_only'] / p:.0f}"
             f" / {100 * st['both'] / p:.0f} % (n={st['pairs']})"),
            ("per scan: share of directional rows on x, median (10-90 %)",
             f"{np.median(xs):.2f} ({np.percentile(xs, 10):.2f}-{np.percentile(xs, 90):.2f}, n={len(xs)})"
             if len(xs) else "–"),
            ("scans with more front/behind than left/right rows",
             f"{100 * (xs < 0.5).mean():.0f} %" if len(xs) else "–")]


def agreement_row(pairs: dict[tuple, set], rscan_json: Path | None) -> tuple[str, str]:
    name = "rescan vs reference: same directional labels on common pairs, yaw near 0 / 90 / 180 / 270°"
    got = rescan_agreement(pairs, rscan_json) if rscan_json is not None else []
    by_q = {q: (m, n) for q, m, n in got}
    text = " / ".join(f"{by_q[q][0]:.2f} ({by_q[q][1]})" if q in by_q else "–" for q in range(4))
    return name, text if got else "–"


def geometry_rows(g: dict | None, rescan: np.ndarray | None) -> list[tuple[str, str]]:
    if g is None:
        return [(name, "– (no meshes)") for name, _ in geometry_rows(EMPTY, None)][:-2] + rescan_rows(rescan)
    ext = g["extent"]
    return [("scans with geometry", f"{g['scans']}"),
            ("object yaw from nearest scene axis: 0-15 / 15-30 / 30-45°", fmt_shares(g["yaw"], BINS)),
            ("yaw between objects of a scan, folded: 0-15 / 15-30 / 30-45°", fmt_shares(g["pair_yaw"], BINS)),
            ("left/right rows, angle from x: 0-30 / 30-60 / 60-90°", fmt_shares(g["dirs"]["x"], AXIS_BINS)),
            ("front/behind rows, angle from x: 0-30 / 30-60 / 60-90°", fmt_shares(g["dirs"]["y"], AXIS_BINS)),
            ("left/right rows closer to y than to x", _over(g["dirs"]["x"], 45.0)),
            ("front/behind rows closer to x than to y", _under(g["dirs"]["y"], 45.0)),
            ("directional rows, from the object's box axes: 0-15 / 15-30 / 30-45°",
             fmt_shares(g["along_object"]["x"] + g["along_object"]["y"], BINS)),
            ("directional rows whose 90° label no 0° row at that angle has", _inconsistent_at_90(g["dirs"])),
            ("objects whose longer side runs nearer x than y", _under(g["long_side"], 45.0)),
            ("object pairs: mean abs Δx vs abs Δy (m)", f"{g['abs_dx']:.2f} vs {g['abs_dy']:.2f}"),
            ("scan extent x vs y (m, mean)",
             f"{ext[:, 0].mean():.2f} vs {ext[:, 1].mean():.2f}" if len(ext) else "–")] + rescan_rows(g["rescan_yaw"])


def _inconsistent_at_90(dirs: dict) -> str:
    """Rotated by 90°, a left/right row at angle a from x becomes a front/behind row at angle a from y (its label
    re-indexed by Π_90), and vice versa. The share of rows that land beyond the widest angle (99th percentile) at
    which the 0° labels put that axis's predicates: labels no frame-0 labelling at that angle has, so a model
    that learnt the 0° labels exactly still misses them at 90° (0 % when the labelling is exchangeable in x, y)."""
    x, y = np.asarray(dirs["x"]), 90.0 - np.asarray(dirs["y"])  # angle from own axis: x rows from x, y rows from y
    if not len(x) or not len(y):
        return "–"
    wide_x, wide_y = np.percentile(x, 99), np.percentile(y, 99)
    bad = int((x > wide_y).sum() + (y > wide_x).sum())
    return (f"{100 * bad / (len(x) + len(y)):.0f} % (left/right up to {wide_x:.0f}° from x, front/behind up to "
            f"{wide_y:.0f}° from y)")


def _over(values, t) -> str:
    v = np.asarray(values)
    return f"{100 * (v > t).mean():.0f} % (max {v.max():.0f}°)" if len(v) else "–"


def _under(values, t) -> str:
    v = np.asarray(values)
    return f"{100 * (v < t).mean():.0f} % (min {v.min():.0f}°)" if len(v) else "–"


EMPTY = {"scans": 0, "yaw": [], "pair_yaw": [], "dirs": {"x": [], "y": []}, "along_object": {"x": [], "y": []},
         "abs_dx": float("nan"), "abs_dy": float("nan"), "extent": np.zeros((0, 2)), "long_side": [],
         "rescan_yaw": []}


def print_table(columns: list[tuple[str, list[tuple[str, str]]]]) -> None:
    names = [n for n, _ in columns[0][1]]
    print("| statistic | " + " | ".join(c for c, _ in columns) + " |")
    print("|---|" + "---|" * len(columns))
    for k, name in enumerate(names):
        print(f"| {name} | " + " | ".join(rows[k][1] for _, rows in columns) + " |")


@contextlib.contextmanager
def sample_benchmark(keep: str | None, prefix: str, **config):
    """The folder of a fresh `oar make-samples` benchmark (``config``: SampleConfig fields): ``keep``, or a
    temporary folder removed on exit."""
    from oar_samplegen import SampleConfig, make_samples

    out = Path(keep) if keep else Path(tempfile.mkdtemp(prefix=prefix))
    try:
        make_samples(SampleConfig(out=str(out), overwrite=True, progress=False, **config))
        yield out
    finally:
        if not keep:
            shutil.rmtree(out, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--real", nargs="*", default=[str(REAL)], help="relationships JSON files (labels only)")
    ap.add_argument("--scans", type=int, default=120)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--density", type=float, default=0.05)
    ap.add_argument("--axis-aligned", action="store_true", help="generate with walls along x / y")
    ap.add_argument("--heading", default="entrance", choices=HEADINGS,
                    help="generate with this scan heading (oar make-samples --heading)")
    ap.add_argument("--symmetric-rule", type=float, default=None, metavar="R",
                    help="generate with one dominance ratio R for both axes (the generator's labelling rule uses "
                         "0.19 for x and 0.8 for y): how labels would look if the real rule treated x and y alike")
    ap.add_argument("--rscan-json", default=str(REAL_RSCAN),
                    help="the 3RScan.json whose rescan yaws and transforms go beside the --real labels "
                         "(default: the slice in tests)")
    ap.add_argument("--dataset", nargs=2, action="append", default=[], metavar=("RSCAN", "SSG"),
                    help="a 3RScan folder and its 3DSSG_subset folder (geometry and labels)")
    ap.add_argument("--keep", default=None, help="generate into this folder and keep it")
    a = ap.parse_args(argv)
    columns = []
    for f in a.real:
        rescan = rescan_yaws(Path(a.rscan_json))  # the 3RScan.json beside the labels (default: the slice)
        st = label_stats(Path(f))
        agree = agreement_row(st["pair_labels"], Path(a.rscan_json))
        columns.append((f"labels of {Path(f).name} ({'the real slice' if Path(f) == REAL else f})",
                        label_rows(st) + [agree] + geometry_rows(None, rescan)))
    datasets = [(Path(r), Path(s), f"{r}") for r, s in a.dataset]
    with contextlib.ExitStack() as stack:
        if a.scans > 0:
            if a.symmetric_rule is not None:
                from oar_samplegen import relations

                relations.DIR_RATIO_X = relations.DIR_RATIO_Y = a.symmetric_rule
            out = stack.enter_context(sample_benchmark(a.keep, "axis-stats-", scans=a.scans, seed=a.seed,
                                                       density=a.density, axis_aligned=a.axis_aligned,
                                                       heading=a.heading))
            datasets.append((out / RSCAN_DIR, out / SSG_DIR, f"generated: {a.scans} scans, seed {a.seed}"
                             + (", axis-aligned" if a.axis_aligned else f", heading {a.heading}")
                             + (f", symmetric rule {a.symmetric_rule}" if a.symmetric_rule is not None else "")))
        for rscan, ssg, name in datasets:
            lab = [label_stats(ssg / f"relationships_{s}.json") for s in ("train", "validation")
                   if (ssg / f"relationships_{s}.json").exists()]
            merged = {"subgraphs": sum(x["subgraphs"] for x in lab), "rows": sum((x["rows"] for x in lab), Counter()),
                      "unique": sum((x["unique"] for x in lab), Counter()),
                      **{k: sum(x[k] for x in lab) for k in ("pairs", "x_only", "y_only", "both")},
                      "pair_labels": {k: v for x in lab for k, v in x["pair_labels"].items()}}
            agree = agreement_row(merged["pair_labels"], rscan / RSCAN_JSON)
            columns.append((name, label_rows(merged) + [agree] + geometry_rows(geometry_stats(rscan, ssg), None)))
    print_table(columns)
    return 0


if __name__ == "__main__":
    sys.exit(main())
