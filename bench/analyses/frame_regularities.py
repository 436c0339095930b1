"""Frame-bound regularities of the labels: what a model that is not invariant could learn from the scene frame.

    python bench/analyses/frame_regularities.py [--real-train FILE] [--real-val FILE] [--rscan-json FILE]
        [--scans 320 --seed 2 --density 0.05 | --generated DIR] [--train-cap N] [--keep DIR]

A model that loses points at 90° but not at 180° has learnt something in which x and y are not exchangeable. This
measures, from labels and 3RScan.json transforms alone (no geometry), every such statistic of a real source and of
a generated benchmark, side by side (one table column each; docs/frame-regularities.md reads them):

- axis rates: left/right against front/behind rows (a 90° turn exchanges them: the total variation between the
  predicate distribution of a frame and of its Π_90 image), x only / y only / both on directional pairs, the
  labelling angles those shares imply if relation directions were uniform in angle, per scan and per parent (the
  object both siblings stand on, hang on, ...: floor, wall or a piece of furniture);
- learnable from classes, fitted on the train file and scored on the validation file: which axis a directional
  pair is labelled on (x only vs y only) and which sign (left vs right, front vs behind) from the ordered class
  pair, against what the global rate gives and what a frame-free guess gives (50 %);
- 3RScan.json: rescan -> reference yaws by quadrant and folded (axis_statistics.py), and how often a rescan and its
  reference agree on directional labels, per yaw quadrant;
- a label-only predictor, scored with oar_eval at 0 / 90 / 180 / 270°: P(predicate | subject class, object class)
  from the train file, frame-blind (it sees no geometry, so its output does not turn with the observer while the
  ground truth is re-indexed by Π_θ). Its loss at 90° is what the class-pair statistics of the frame are worth to a
  model that leans on them; three variants split it: the axis part (left = right, front = behind: no sign), the
  global axis rate alone (a pair's directional mass split between the axes at the global rate, no sign) and the
  sign part (each axis given half the directional mass: no axis preference). Beside it, the same loss bounded
  without a fit: a model right on the sign that takes the axis from the rate alone (blind_axis_rows).

Default sources: the excerpts in tests/data/real (small: 29 train and 73 validation sub-graphs, 30 environments)
and a benchmark made like the small scale's (`oar make-samples --scans 320 --seed 2 --density 0.05`, into a
temporary folder unless --keep). Point --real-train/--real-val/--rscan-json at a full 3DSSG / 3RScan download for
the figures of docs/frame-regularities.md. The generated train file is cut to the real train file's sub-graph
count (--train-cap) so that both priors are fitted on as many sub-graphs.
"""
from __future__ import annotations

import argparse
import contextlib
import math
import sys
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np
from axis_statistics import (
    REAL,
    REAL_RSCAN,
    X_PREDICATES,
    Y_PREDICATES,
    agreement_row,
    label_rows,
    label_stats,
    print_table,
    rescan_rows,
    rescan_yaws,
    sample_benchmark,
)

from oar_data.frames import CARDINAL, permute_labels
from oar_data.layout import RSCAN_DIR, RSCAN_JSON, SSG_DIR, relationships_file
from oar_data.rscan import read_3rscan_json
from oar_data.ssg import filter_to_classes, read_relationships
from oar_data.types import SubGraph
from oar_data.vocab import bundled_vocabulary
from oar_eval.metrics import mean_recall_over, scene_recall
from oar_samplegen.subgraphs import SUPPORT

ROOT = Path(__file__).resolve().parents[2]
REAL_TRAIN = ROOT / "tests" / "data" / "real" / "3DSSG_subset_trimmed" / relationships_file("train")
SMOOTHING = 2.0  # pseudo-counts of the global rate added to a class pair's counts (priors below)
X_ONLY, Y_ONLY, BOTH = 0, 1, 2
PREDICTORS = ("class-pair prior", "  axis part only (no sign)", "  global axis rate only (no sign, no class pair axis)",
              "  sign part only (no axis preference)")


# ----------------------------------------------------------------------------------------------- reading
def read(path: Path, cap: int | None = None) -> list[SubGraph]:
    """Sub-graphs of a relationships JSON restricted to the 160 classes, as the benchmark has them; the first
    ``cap`` in file order when given."""
    vocab = bundled_vocabulary()
    sgs = [filter_to_classes(sg, vocab)[0] for sg in read_relationships(path, vocab)]
    return sgs[:cap] if cap else sgs


def pair_labels(sg: SubGraph) -> dict[tuple[int, int], set[str]]:
    """(subject, object) -> its predicate names in one sub-graph."""
    out: dict[tuple[int, int], set[str]] = defaultdict(set)
    for s, o, _idx, name in sg.relationships:
        out[(s, o)].add(name)
    return out


def axis_of(names: set[str]) -> int | None:
    """X_ONLY / Y_ONLY / BOTH for a pair's labels, None when it has no directional label."""
    x, y = bool(names & set(X_PREDICATES)), bool(names & set(Y_PREDICATES))
    return None if not (x or y) else BOTH if x and y else X_ONLY if x else Y_ONLY


def directional_pairs(sgs: list[SubGraph]):
    """(subject class, object class, labels) of every ordered pair with a directional label, over sub-graphs."""
    for sg in sgs:
        for (s, o), names in pair_labels(sg).items():
            if axis_of(names) is not None:
                yield sg.objects[s], sg.objects[o], names


# ----------------------------------------------------------------------------------------------- axis rates
def rate_rows(sgs: list[SubGraph]) -> list[tuple[str, str]]:
    rows = Counter(name for sg in sgs for *_, name in sg.relationships)
    x, y, n = sum(rows[p] for p in X_PREDICATES), sum(rows[p] for p in Y_PREDICATES), sum(rows.values())
    cats = Counter(axis_of(names) for *_, names in directional_pairs(sgs))
    d = max(sum(cats.values()), 1)
    ax, ay = implied_angles(cats[X_ONLY] / d, cats[Y_ONLY] / d)
    return [("validation sub-graphs / rows (160 classes)", f"{len(sgs)} / {n}"),
            ("left+right vs front+behind rows (ratio)", f"{x} vs {y} ({x / max(y, 1):.2f})"),
            ("rows whose predicate a 90° turn changes in count (total variation)",
             f"{100 * abs(x - y) / max(n, 1):.1f} % of all rows, {100 * abs(x - y) / max(x + y, 1):.1f} % of the "
             "directional ones"),
            ("directional pairs: x only / y only / both",
             " / ".join(f"{100 * cats[c] / d:.0f}" for c in (X_ONLY, Y_ONLY, BOTH)) + f" % (n={d})"),
            ("labelling angles these shares imply if directions were uniform in angle: left/right up to _ from x, "
             "front/behind up to _ from y", f"{ax:.0f}° / {ay:.0f}°")] + blind_axis_rows(sgs) + parent_rows(sgs)


def blind_axis_rows(sgs: list[SubGraph]) -> list[tuple[str, str]]:
    """The bound of what the axis rate alone can cost at 90°. A labelled pair whose labels are all directional is
    hit (graph constraint) only if its one predicted predicate is directional and on a labelled axis. A model that
    knows the sign on each axis but takes the axis from the frame's rate (left/right, the more frequent) is right at
    0° on the pairs with an x label and at 90° on those with a y label (a 90° turn exchanges them); a model that
    reads the axis from geometry loses less. Shares of the labelled pairs, pooled over sub-graphs."""
    cats, labelled = Counter(), 0
    for sg in sgs:
        for names in pair_labels(sg).values():
            labelled += 1
            if names <= set(X_PREDICATES + Y_PREDICATES):
                cats[axis_of(names)] += 1
    only = max(sum(cats.values()), 1)
    at0, at90 = (cats[X_ONLY] + cats[BOTH]) / only, (cats[Y_ONLY] + cats[BOTH]) / only
    return [("labelled pairs whose labels are all directional", f"{100 * only / max(labelled, 1):.1f} % (n={only})"),
            ("  of them with an x label (right at 0° for an x guess) / a y label (right at 90°)",
             f"{100 * at0:.0f} / {100 * at90:.0f} %"),
            ("  bound of the 90° loss of an x guess, points of labelled pairs",
             f"{100 * only / max(labelled, 1) * (at0 - at90):.1f}")]


def implied_angles(x_only: float, y_only: float) -> tuple[float, float]:
    """If a pair's direction were uniform in angle and left/right were labelled up to a_x from the x axis,
    front/behind up to a_y from the y axis (a_x + a_y >= 90°, no gap), y only would be (90 - a_x) / 90 of the
    directional pairs and x only (90 - a_y) / 90: (a_x, a_y) in degrees from the two shares."""
    return 90.0 * (1.0 - y_only), 90.0 * (1.0 - x_only)


def parent_rows(sgs: list[SubGraph]) -> list[tuple[str, str]]:
    """The share of left/right among the directional labels of siblings, by the class of their common support
    parent (siblings on one wall lie along it, so their axis is the wall's direction in the frame; on the floor, the
    room's layout), over unique (scan, unordered pair, axis) labels (sub-graphs overlap; rows come in both
    directions), with 2 binomial standard errors."""
    groups: dict[str, set] = defaultdict(set)
    for sg in sgs:
        parents: dict[int, set[int]] = defaultdict(set)
        for s, o, _idx, name in sg.relationships:
            if name in SUPPORT:
                parents[s].add(o)
        for s, o, _idx, name in sg.relationships:
            if name in X_PREDICATES + Y_PREDICATES:
                label = {sg.objects[p] for p in parents[s] & parents[o]}
                group = ("floor" if "floor" in label else "wall" if "wall" in label else "other furniture" if label
                         else "no common parent")
                groups[group].add((sg.scan, min(s, o), max(s, o), name in X_PREDICATES))
    out = []
    for group in ("all", "floor", "wall", "other furniture", "no common parent"):
        keys = set().union(*groups.values()) if group == "all" else groups[group]
        n, x = len(keys), sum(k[3] for k in keys)
        p = x / max(n, 1)
        name = ("directional labels" if group == "all" else f"siblings on {group}" if group != "no common parent"
                else "directional labels without a common parent")
        out.append((f"{name}: share of left/right (unique pair labels)",
                    f"{100 * p:.1f} ± {200 * math.sqrt(p * (1 - p) / max(n, 1)):.1f} % (n={n})"))
    return out


# ----------------------------------------------------------------------------------------------- from classes
def axis_guesses(train: list[SubGraph], val: list[SubGraph]) -> tuple[dict, dict]:
    """Which axis a single-axis directional pair is labelled on, guessed from its unordered class pair (counts of
    the train file, smoothed towards the global rate) or from the global rate alone, scored on the validation file:
    ({"global", "class pair"} -> per pair 1 / 0.5 (tie) / 0, the same -> per directional pair the log2-likelihood of
    its x only / y only / both category against the axis-symmetric prior)."""
    fit = Counter(axis_of(n) for *_, n in directional_pairs(train))
    glob = np.array([fit[c] for c in (X_ONLY, Y_ONLY, BOTH)], float) + 1.0
    glob /= glob.sum()
    sym = np.array([(glob[0] + glob[1]) / 2] * 2 + [glob[2]])
    per: dict[tuple, np.ndarray] = defaultdict(lambda: np.zeros(3))
    for a, b, names in directional_pairs(train):
        per[tuple(sorted((a, b)))][axis_of(names)] += 1
    hits = {"global": [], "class pair": []}
    bits = {"global": [], "class pair": []}
    for a, b, names in directional_pairs(val):
        cat = axis_of(names)
        counts = per.get(tuple(sorted((a, b))), np.zeros(3))
        pair = (counts + SMOOTHING * glob) / (counts.sum() + SMOOTHING)
        for name, p in (("global", glob), ("class pair", pair)):
            bits[name].append(math.log2(p[cat] / sym[cat]))
            if cat != BOTH:
                hits[name].append(0.5 if p[0] == p[1] else float((p[0] > p[1]) == (cat == X_ONLY)))
    return hits, bits


def axis_prediction_rows(train: list[SubGraph], val: list[SubGraph]) -> list[tuple[str, str]]:
    hits, bits = axis_guesses(train, val)
    fmt = lambda k: (f"{100 * np.mean(hits[k]):.1f} % (n={len(hits[k])})" if hits[k] else "–")  # noqa: E731
    gain = lambda k: f"{np.mean(bits[k]):+.3f}" if bits[k] else "–"  # noqa: E731
    return [("x only vs y only pairs: axis guessed right from the global rate (frame-free guess: 50 %)", fmt("global")),
            ("the same from the class pair (train counts)", fmt("class pair")),
            ("axis category, bits per directional pair over the axis-symmetric prior: global / class pair",
             f"{gain('global')} / {gain('class pair')}")]


def sign_guesses(train: list[SubGraph], val: list[SubGraph]) -> dict[str, tuple[list, list]]:
    """The sign on each axis (left vs right, front vs behind) guessed from the ordered class pair's majority in the
    train file (a tie or an unseen pair: a coin, 0.5), scored on the validation pairs labelled on that axis:
    axis -> (per pair, per pair of two classes). The rows come in both directions, so a pair of one class is 50 %
    by construction."""
    out = {}
    for axis, (neg, pos) in (("left vs right", X_PREDICATES), ("front vs behind", Y_PREDICATES)):
        fit: dict[tuple, Counter] = defaultdict(Counter)
        for a, b, names in directional_pairs(train):
            fit[(a, b)][neg] += neg in names
            fit[(a, b)][pos] += pos in names
        scores, mixed = [], []
        for a, b, names in directional_pairs(val):
            if (neg in names) == (pos in names):
                continue
            c = fit.get((a, b), Counter())
            s = 0.5 if c[neg] == c[pos] else float((c[neg] > c[pos]) == (neg in names))
            scores.append(s)
            if a != b:
                mixed.append(s)
        out[axis] = (scores, mixed)
    return out


def sign_prediction_rows(train: list[SubGraph], val: list[SubGraph]) -> list[tuple[str, str]]:
    return [(f"sign {axis} guessed right from the ordered class pair: all pairs / pairs of two classes",
             f"{100 * np.mean(scores):.1f} % (n={len(scores)}) / {100 * np.mean(mixed):.1f} % (n={len(mixed)})"
             if mixed else "–") for axis, (scores, mixed) in sign_guesses(train, val).items()]


def crossfit_rows(train: list[SubGraph], val: list[SubGraph], rscan_json: Path) -> list[tuple[str, str]]:
    """The class-pair guesses again with more to fit on: the validation environments in two halves (a room's
    rescans stay with it, as their labels repeat), each half scored with counts of the train file plus the other
    half. A class-pair bias too weak for the train file alone shows here as a gain over the global rate."""
    env = {scan: e.reference for e in read_3rscan_json(rscan_json) for scan in (e.reference, *e.rescans)}
    refs = sorted({env.get(sg.scan, sg.scan) for sg in val})
    half = {r: k % 2 for k, r in enumerate(refs)}
    folds = [[sg for sg in val if half[env.get(sg.scan, sg.scan)] == f] for f in (0, 1)]
    axis, sign = defaultdict(list), defaultdict(list)
    for f in (0, 1):
        hits, _bits = axis_guesses(train + folds[1 - f], folds[f])
        for k, v in hits.items():
            axis[k] += v
        for k, (_all, mixed) in sign_guesses(train + folds[1 - f], folds[f]).items():
            sign[k] += mixed
    pct = lambda v: f"{100 * np.mean(v):.1f} %" if v else "–"  # noqa: E731
    return [("cross-fitted on train + half the validation environments: axis from the global rate / the class pair; "
             "sign of pairs of two classes, left vs right / front vs behind",
             f"{pct(axis['global'])} / {pct(axis['class pair'])}; {pct(sign['left vs right'])} / "
             f"{pct(sign['front vs behind'])}")]


# ----------------------------------------------------------------------------------------------- predictor
class ClassPairPrior:
    """P(predicate | subject class, object class) over every ordered pair of the train sub-graphs (none pairs
    included), smoothed towards the global rate of each predicate with SMOOTHING pseudo-pairs."""

    def __init__(self, train: list[SubGraph]):
        vocab = bundled_vocabulary()
        self.columns = {name: c for c, name in enumerate(vocab.predicates)}
        self.counts: dict[tuple[str, str], np.ndarray] = defaultdict(lambda: np.zeros(vocab.n_predicates))
        self.pairs: Counter = Counter()
        for sg in train:
            for (a, b), gt in zip(ordered_pairs(sg), label_matrix(sg, self.columns)):
                self.counts[(a, b)] += gt
                self.pairs[(a, b)] += 1
        self.rate = sum(self.counts.values()) / max(sum(self.pairs.values()), 1)

    def probs(self, sg: SubGraph, variant: int = 0) -> np.ndarray:
        """(E, R) probabilities of the sub-graph's ordered pairs; variant indexes PREDICTORS."""
        p = np.stack([(self.counts.get(k, 0) + SMOOTHING * self.rate) / (self.pairs.get(k, 0) + SMOOTHING)
                      for k in ordered_pairs(sg)]) if len(sg.objects) > 1 else np.zeros((0, len(self.rate)))
        left, right, front, behind = (p[:, self.columns[n]].copy() for n in X_PREDICATES + Y_PREDICATES)
        x, y = left + right, front + behind
        if variant == 1:  # C2-averaged: the axis preference stays, the sign goes
            new = (x / 2, x / 2, y / 2, y / 2)
        elif variant == 2:  # the pair's directional mass split between the axes at the global rate, no sign
            gx = self.rate[[self.columns[n] for n in X_PREDICATES]].sum()
            gx /= max(gx + self.rate[[self.columns[n] for n in Y_PREDICATES]].sum(), 1e-12)
            new = ((x + y) * gx / 2, (x + y) * gx / 2, (x + y) * (1 - gx) / 2, (x + y) * (1 - gx) / 2)
        elif variant == 3:  # each axis half the directional mass, in that axis's sign ratio: no axis preference
            t = (x + y) / 2
            share = lambda a, s: np.divide(a, s, out=np.full_like(a, 0.5), where=s > 0)  # noqa: E731
            new = (t * share(left, x), t * share(right, x), t * share(front, y), t * share(behind, y))
        else:
            new = (left, right, front, behind)
        for n, v in zip(X_PREDICATES + Y_PREDICATES, new):
            p[:, self.columns[n]] = v
        return p


def ordered_pairs(sg: SubGraph) -> list[tuple[str, str]]:
    ids = list(sg.objects)
    return [(sg.objects[i], sg.objects[j]) for i in ids for j in ids if i != j]


def label_matrix(sg: SubGraph, columns: dict[str, int]) -> np.ndarray:
    """(E, R) multi-hot of the sub-graph's ordered pairs (all of them, none pairs included), reference frame."""
    ids = list(sg.objects)
    index = {(i, j): e for e, (i, j) in enumerate((i, j) for i in ids for j in ids if i != j)}
    gt = np.zeros((len(index), len(columns)), dtype=np.int64)
    for s, o, _idx, name in sg.relationships:
        if (s, o) in index:
            gt[index[(s, o)], columns[name]] = 1
    return gt


def predictor_scores(prior: ClassPairPrior, val: list[SubGraph], variant: int) -> dict[int, tuple]:
    """θ -> (PredCls R@50, directional mR@50, independent mR@50, 2 standard errors of R@50 at θ minus at 0°) of the
    frame-blind prior, ground truth at θ. The error treats scans as independent (an item's recall needs only its own
    pool, so R@50 is a mean of item recalls; sub-graphs of one scan overlap, hence the scans)."""
    vocab = bundled_vocabulary()
    cls = {name: c for c, name in enumerate(vocab.classes)}
    base, scans = [], []
    for sg in val:
        if len(sg.objects) < 2:
            continue
        ids = list(sg.objects)
        k = len(ids)
        edges = np.array([(i, j) for i in range(k) for j in range(k) if i != j], dtype=np.int64)
        gt_obj = np.array([cls[sg.objects[i]] for i in ids], dtype=np.int64)
        base.append({"obj_probs": np.eye(vocab.n_classes)[gt_obj], "rel_probs": prior.probs(sg, variant),
                     "edges": edges, "gt_obj": gt_obj, "gt_rel": label_matrix(sg, prior.columns)})
        scans.append(sg.scan)
    out, item_recall = {}, {}
    for theta in CARDINAL:
        items = [it | {"gt_rel": permute_labels(it["gt_rel"], theta, vocab.predicates)} for it in base]
        r = scene_recall(items, "predcls", (50,))
        per = r["per_predicate_R@50"]
        item_recall[theta] = np.array([scene_recall([it], "predcls", (50,))["R@50"] for it in items])
        diff = item_recall[theta] - item_recall[0]
        by_scan = [np.nanmean(diff[[i for i, s in enumerate(scans) if s == scan]]) for scan in sorted(set(scans))]
        by_scan = np.array([d for d in by_scan if not np.isnan(d)])
        err = 2 * by_scan.std(ddof=1) / math.sqrt(len(by_scan)) if len(by_scan) > 1 else float("nan")
        out[theta] = (r["R@50"], mean_recall_over(per, vocab.dep_columns), mean_recall_over(per, vocab.ind_columns),
                      err)
    return out


def predictor_rows(train: list[SubGraph], val: list[SubGraph]) -> list[tuple[str, str]]:
    prior = ClassPairPrior(train)
    top = np.concatenate([prior.probs(sg).argmax(1) for sg in val if len(sg.objects) > 1])
    dep = list(bundled_vocabulary().dep_columns)
    rows = [("class-pair prior: edges whose best predicate is directional (unseen class pairs take the global "
             "rate, whose best is left)", f"{100 * np.isin(top, dep).mean():.1f} % of {len(top)}")]
    for variant, name in enumerate(PREDICTORS):
        s = predictor_scores(prior, val, variant)
        for k, metric in enumerate(("PredCls R@50", "directional mR@50", "independent mR@50")):
            ref = s[0][k]
            err = {t: f" ± {s[t][3]:.1f}" if k == 0 else "" for t in CARDINAL}
            rows.append((f"{name}: {metric} at 0° / 90° (Δ) / 180° (Δ) / 270° (Δ)",
                         f"{ref:.1f} / " + " / ".join(f"{s[t][k]:.1f} ({s[t][k] - ref:+.1f}{err[t]})"
                                                      for t in CARDINAL[1:])))
    return rows


# ----------------------------------------------------------------------------------------------- the table
def column(train: Path, val: Path, rscan_json: Path, cap: int | None) -> list[tuple[str, str]]:
    tr, va = read(train, cap), read(val)
    st = label_stats(val)
    per_scan = [r for r in label_rows(st) if r[0].startswith(("per scan", "scans with"))]
    return ([("train sub-graphs fitted on", f"{len(tr)}")] + rate_rows(va) + per_scan
            + axis_prediction_rows(tr, va) + sign_prediction_rows(tr, va) + crossfit_rows(tr, va, rscan_json)
            + rescan_rows(rescan_yaws(rscan_json)) + [agreement_row(st["pair_labels"], rscan_json)]
            + predictor_rows(tr, va))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--real-train", default=str(REAL_TRAIN), help="a real relationships_train.json")
    ap.add_argument("--real-val", default=str(REAL), help="a real relationships_validation.json")
    ap.add_argument("--rscan-json", default=str(REAL_RSCAN), help="the real 3RScan.json")
    ap.add_argument("--generated", default=None, help="an existing `oar make-samples` folder instead of generating")
    ap.add_argument("--scans", type=int, default=320)
    ap.add_argument("--seed", type=int, default=2)
    ap.add_argument("--density", type=float, default=0.05)
    ap.add_argument("--train-cap", type=int, default=-1,
                    help="generated train sub-graphs to fit on (-1: as many as the real train file; 0: all)")
    ap.add_argument("--keep", default=None, help="generate into this folder and keep it")
    a = ap.parse_args(argv)
    columns = [("real", column(Path(a.real_train), Path(a.real_val), Path(a.rscan_json), None))]
    cap = len(read(Path(a.real_train))) if a.train_cap < 0 else (a.train_cap or None)
    with contextlib.ExitStack() as stack:
        if a.generated:
            out, name = Path(a.generated), f"generated ({a.generated})"
        else:
            out = stack.enter_context(sample_benchmark(a.keep, "frame-regularities-", scans=a.scans, seed=a.seed,
                                                       density=a.density))
            name = f"generated: {a.scans} scans, seed {a.seed}, density {a.density}"
        ssg = out / SSG_DIR
        columns.append((name, column(ssg / relationships_file("train"), ssg / relationships_file("validation"),
                                     out / RSCAN_DIR / RSCAN_JSON, cap)))
    print_table(columns)
    return 0


if __name__ == "__main__":
    sys.exit(main())
