"""The dense sweep's directional metrics where a generated benchmark's rule gives labels at the angle.

Each item may carry ``gt_rel_rule``: its (E, 26) ground truth with the directional columns the rule's at the
item's θ (oar_data/rule_labels.py). Real data has no such labels: there the sweep measures C_ind only.
"""
from __future__ import annotations

from collections.abc import Sequence

from oar_eval.metrics import mean_recall_over, scene_recall


def has_rule_labels(items: list[dict]) -> bool:
    """Every item carries the rule's ground truth (and there is at least one item)."""
    return bool(items) and all("gt_rel_rule" in it for it in items)


def rule_metrics(items: list[dict], dep: Sequence[int]) -> dict:
    """{"rule_R@50", "rule_dep_mR@50"} (percent, NaN = no directional class occurs): graph-constrained PredCls
    R@50 and the mean R@50 over the ``dep`` columns, scored against ``gt_rel_rule``; {} unless every item has it."""
    if not has_rule_labels(items):
        return {}
    r = scene_recall([dict(it, gt_rel=it["gt_rel_rule"]) for it in items], "predcls", (50,), 1)
    return {"rule_R@50": r["R@50"], "rule_dep_mR@50": mean_recall_over(r["per_predicate_R@50"], dep)}
