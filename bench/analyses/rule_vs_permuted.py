"""How the two protocols label a turned observer on a generated benchmark: the rule's own labels at 90 / 180 /
270° against its 0° labels re-indexed by Π_θ (oar_data.rule_labels.protocol_disagreement), per predicate.

    python bench/analyses/rule_vs_permuted.py --shards SHARDS [--split validation|train|all]

SHARDS: `oar preprocess` output of a benchmark made by `oar make-samples` (its shards hold the rule labels).
Counts run over the edges the benchmark scores (every ordered pair of every sub-graph). Prints a markdown table.
"""
from __future__ import annotations

import argparse

import numpy as np

from oar_data.rule_labels import protocol_disagreement
from oar_data.schema import RULE_ARRAY, SPLITS
from oar_data.stream import ShardSet
from oar_data.types import DIRECTIONAL


def rule_edges(shards: str, split: str) -> np.ndarray:
    """(E, 24, 4) rule labels of every edge of the split's sub-graphs (both splits with "all")."""
    out = []
    for name in SPLITS if split == "all" else (split,):
        s = ShardSet(shards, name, directional="rule")
        for shard, j in s.index:
            a = s.arrays(shard)
            out.append(a[RULE_ARRAY][a["edge_ptr"][j]:a["edge_ptr"][j + 1]])
    return np.concatenate(out)


def table(rule: np.ndarray) -> str:
    pct = lambda a, b: f"{100 * a / b:.1f} %" if b else "-"  # noqa: E731
    d = protocol_disagreement(rule)
    lines = ["| θ | predicate | Π-permuted | rule | both | disagree / labelled by either | disagree / all edges |",
             "|---|---|---|---|---|---|---|"]
    for theta, per in d.items():
        for name in DIRECTIONAL:
            c = per[name]
            either, differ = c["permuted"] + c["rule"] - c["both"], c["permuted"] + c["rule"] - 2 * c["both"]
            lines.append(f"| {theta}° | {name} | {c['permuted']} | {c['rule']} | {c['both']} | {pct(differ, either)} "
                         f"| {pct(differ, len(rule))} |")
        a = per["any"]
        lines.append(f"| {theta}° | any of the four | | | | {pct(a['differ'], a['labelled'])} "
                     f"| {pct(a['differ'], len(rule))} |")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--shards", required=True)
    p.add_argument("--split", default="validation", choices=(*SPLITS, "all"))
    args = p.parse_args()
    rule = rule_edges(args.shards, args.split)
    print(f"{len(rule)} edges ({args.split}) of {args.shards}; generated data\n")
    print(table(rule))


if __name__ == "__main__":
    main()
