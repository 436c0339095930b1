"""Where generated and real object pairs differ, as OAGE describes them: each descriptor term, per predicate.

    python bench/analyses/descriptor_gap.py --set generated=SHARDS --set dev=REAL_SHARDS [--split all] [--min 3]

Each SET is `oar preprocess` output; the first is the reference (the generated set a model trained on). For every
labelled ordered pair (an edge with at least one predicate) in the reference frame it reads the stored d_ind (17
terms, oar_data.descriptors: ρ, d3D, Δz, r^v, r^l, the two objects' η), grouped by predicate (an edge with several
predicates counts in each); d_dep's other terms (Δx, Δy, cos φ, sin φ) turn with the observer.

For each predicate with at least ``--min`` pairs in every set and each term it prints the median per set and the
shift of every other set against the reference, ``(median - reference median) / reference IQR``: how far, in
the reference's own spread, the pairs a model meets moved from the pairs it learnt. Terms whose sign turns with the
observer (Δx, Δy, cos φ, sin φ) are left out: their medians say where the scans' objects happen to stand. Figures on
generated sets are figures of the generator; a real set is named by its NAME.
"""
from __future__ import annotations

import argparse

import numpy as np

from oar_data.descriptors import D_DEP, D_IND
from oar_data.schema import SPLITS
from oar_data.stream import ShardSet

ETA = ("log L1", "log L2", "log σz", "log r_max", "log h", "σ2/σ1")
IND_TERMS = ("ρ", "d3D", "Δz", "r^v", "r^l", *(f"{t} (subject)" for t in ETA), *(f"{t} (object)" for t in ETA))
# d_dep's yaw-invariant terms repeat d_ind's (Δz, r^v, r^l); its planar ones turn with the observer.
assert len(IND_TERMS) == D_IND and D_DEP == 7


def set_pairs(root: str, split: str) -> tuple[tuple[str, ...], np.ndarray, np.ndarray]:
    """(predicate names, labels (E, R) uint8, d_ind (E, 17)) of every labelled edge of the split, frame 0."""
    splits = ("train", "validation") if split == "all" else (split,)
    labels, terms, predicates = [], [], None
    for s in splits:
        shardset = ShardSet(root, s)
        predicates = shardset.predicates
        for it in shardset.items(range(len(shardset)), 0):
            keep = it["rel_labels"].any(1)
            labels.append(it["rel_labels"][keep])
            terms.append(it["d_ind"][keep])
    if not labels:
        raise SystemExit(f"{root}: no {split} sub-graphs")
    return predicates, np.concatenate(labels), np.concatenate(terms).astype(np.float64)


def shifts(sets: dict[str, tuple], min_count: int) -> list[dict]:
    """One entry per (predicate, term) present in every set: medians per set and shifts against the first."""
    names = list(sets)
    predicates = sets[names[0]][0]
    for name in names[1:]:
        if sets[name][0] != predicates:
            raise SystemExit(f"set {name!r}: its predicates differ from those of {names[0]!r}")
    rows = []
    for r, predicate in enumerate(predicates):
        picked = {n: sets[n][2][sets[n][1][:, r] > 0] for n in names}
        if min(len(v) for v in picked.values()) < min_count:
            continue
        ref = picked[names[0]]
        q1, med, q3 = np.percentile(ref, [25, 50, 75], axis=0)
        iqr = np.maximum(q3 - q1, 1e-9)
        for t, term in enumerate(IND_TERMS):
            medians = {n: float(np.median(picked[n][:, t])) for n in names}
            rows.append({"predicate": predicate, "term": term, "pairs": {n: len(picked[n]) for n in names},
                         "median": medians,
                         "shift": {n: (medians[n] - med[t]) / iqr[t] for n in names[1:]}})
    return rows


def table(rows: list[dict], names: list[str], top: int | None) -> list[str]:
    """Markdown: the rows by the largest |shift| first (``top`` of them per predicate, None: all)."""
    head = ["predicate", "pairs", "term", *(f"median {n}" for n in names), *(f"shift {n}" for n in names[1:])]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for predicate in dict.fromkeys(r["predicate"] for r in rows):
        mine = sorted((r for r in rows if r["predicate"] == predicate),
                      key=lambda r: -max(abs(v) for v in r["shift"].values()))[:top]
        for r in mine:
            pairs = " / ".join(str(r["pairs"][n]) for n in names)
            out.append("| " + " | ".join([predicate, pairs, r["term"], *(f"{r['median'][n]:.2f}" for n in names),
                                          *(f"{r['shift'][n]:+.2f}" for n in names[1:])]) + " |")
    return out


def main(argv=None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--set", action="append", required=True, metavar="NAME=SHARDS",
                   help="a shard folder and its name; the first is the reference (at least two)")
    p.add_argument("--split", default="all", choices=(*SPLITS, "all"))
    p.add_argument("--min", type=int, default=3, help="pairs a predicate needs in every set to be shown")
    p.add_argument("--top", type=int, default=5, help="terms per predicate, largest shift first (0: all)")
    args = p.parse_args(argv)
    named = [s.partition("=") for s in args.set]
    if len(named) < 2 or any(not n or not root for n, _, root in named):
        raise SystemExit("--set NAME=SHARDS, at least two")
    sets = {n: set_pairs(root, args.split) for n, _, root in named}
    rows = shifts(sets, args.min)
    print("\n".join(table(rows, list(sets), args.top or None)))
    return rows


if __name__ == "__main__":
    main()
