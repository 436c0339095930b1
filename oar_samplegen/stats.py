"""Statistics of any 3DSSG relationships JSON (real or generated), to calibrate and check the generator."""
from __future__ import annotations

import json
import os
from collections import Counter, defaultdict
from dataclasses import dataclass

REVERSE = {"left": "right", "right": "left", "front": "behind", "behind": "front", "close by": "close by",
           "bigger than": "smaller than", "smaller than": "bigger than", "higher than": "lower than",
           "lower than": "higher than", "same as": "same as"}
STRUCTURE = ("floor", "wall", "ceiling")


@dataclass(frozen=True)
class RelStats:
    """Counts over all sub-graphs of one file; ``pairs`` are ordered pairs (i != j) of a sub-graph's objects."""

    subgraphs: int
    scans: int
    objects_hist: dict  # objects per sub-graph -> number of sub-graphs
    rows: int
    predicates: dict  # predicate -> rows
    pairs: int
    labels_hist: dict  # labels per labelled pair -> pairs
    cooccur: dict  # named co-occurrences -> labelled pairs
    structure: dict  # floor / wall / ceiling -> occurrences in sub-graphs
    reverse_ok: float  # share of symmetric-predicate rows whose reverse row is there
    walls_hist: dict  # distinct wall instances a scan's sub-graphs hold -> scans (how broken real walls are)

    @property
    def labelled(self) -> int:
        return sum(self.labels_hist.values())

    @property
    def none_share(self) -> float:
        return 1.0 - self.labelled / max(self.pairs, 1)

    @property
    def walls_mean(self) -> float:
        return sum(k * v for k, v in self.walls_hist.items()) / max(self.scans, 1)

    @property
    def objects_mean(self) -> float:
        return sum(k * v for k, v in self.objects_hist.items()) / max(self.subgraphs, 1)


def relationship_stats(data: dict) -> RelStats:
    """data: a parsed relationships_*.json ({"scans": [...]})."""
    sgs = data["scans"]
    objects_hist, predicates, labels_hist, cooccur, structure = Counter(), Counter(), Counter(), Counter(), Counter()
    pairs = rows = rev_total = rev_ok = 0
    walls = defaultdict(set)
    for sg in sgs:
        walls[sg["scan"]].update(i for i, label in sg["objects"].items() if label == "wall")
        n = len(sg["objects"])
        objects_hist[n] += 1
        pairs += n * (n - 1)
        for label in sg["objects"].values():
            if label in STRUCTURE:
                structure[label] += 1
        per_pair = defaultdict(set)
        for s, o, _, name in sg["relationships"]:
            per_pair[(s, o)].add(name)
            predicates[name] += 1
            rows += 1
        for (s, o), names in per_pair.items():
            labels_hist[len(names)] += 1
            _cooccurrences(names, cooccur)
            for name in names & REVERSE.keys():
                rev_total += 1
                rev_ok += REVERSE[name] in per_pair.get((o, s), ())
    return RelStats(len(sgs), len({sg["scan"] for sg in sgs}), dict(sorted(objects_hist.items())), rows,
                    dict(predicates.most_common()), pairs, dict(sorted(labels_hist.items())), dict(cooccur),
                    dict(structure), rev_ok / max(rev_total, 1),
                    dict(sorted(Counter(len(w) for w in walls.values()).items())))


def _cooccurrences(names: set, out: Counter) -> None:
    lr, fb = bool(names & {"left", "right"}), bool(names & {"front", "behind"})
    out["directional"] += lr or fb
    out["left/right"] += lr
    out["front/behind"] += fb
    out["left/right + front/behind"] += lr and fb
    out["directional + close by"] += (lr or fb) and "close by" in names
    out["close by, no directional"] += "close by" in names and not (lr or fb)
    out["comparison + directional"] += bool(names & {"higher than", "bigger than", "same as", "lower than",
                                                      "smaller than"}) and (lr or fb)


def load_stats(path: str | os.PathLike) -> RelStats:
    with open(path, "rb") as fh:
        return relationship_stats(json.load(fh))
