"""The dense sweep's rule-label metrics (oar_eval.dense): hand-computed on one sub-graph."""
import numpy as np
import pytest

from oar_eval.dense import has_rule_labels, rule_metrics
from oar_eval.metrics import scene_recall

DEP = [1, 2, 3, 4]  # left, right, front, behind in this test's columns


def item_with(gt_sets, rule_sets):
    """Three edges among three objects; each edge's best predicate: left, front, column 7."""
    rel = np.full((3, 26), 0.01)
    rel[0, 1], rel[1, 3], rel[2, 7] = 0.9, 0.8, 0.7
    gt, rule = np.zeros((3, 26), np.int64), np.zeros((3, 26), np.int64)
    for e, (g, r) in enumerate(zip(gt_sets, rule_sets)):
        gt[e, list(g)], rule[e, list(r)] = 1, 1
    return {"edges": np.array([[0, 1], [1, 2], [2, 0]]), "gt_obj": np.zeros(3, np.int64), "gt_rel": gt,
            "gt_rel_rule": rule, "obj_probs": np.full((3, 160), 1 / 160), "rel_probs": rel}


def test_scored_against_the_rule_labels_not_the_permuted_ones():
    # Permuted labels: edge 0 left, edge 2 column 7 -> both hit: R@50 100, directional mR@50 = R(left) = 100.
    # Rule labels: edge 0 front (its top candidate, left, misses), edge 1 front (hit), edge 2 column 7 (hit):
    # R@50 = 2 / 3; directional classes that occur: front only, 1 of 2 -> 50.
    item = item_with([{1}, set(), {7}], [{3}, {3}, {7}])
    assert scene_recall([item], "predcls", (50,), 1)["R@50"] == 100.0
    m = rule_metrics([item], DEP)
    assert m["rule_R@50"] == pytest.approx(200 / 3) and m["rule_dep_mR@50"] == 50.0


def test_no_directional_class_is_nan_and_missing_labels_give_nothing():
    item = item_with([set(), set(), {7}], [set(), set(), {7}])
    m = rule_metrics([item], DEP)
    assert m["rule_R@50"] == 100.0 and np.isnan(m["rule_dep_mR@50"])
    plain = {k: v for k, v in item.items() if k != "gt_rel_rule"}
    assert rule_metrics([item, plain], DEP) == {} and rule_metrics([], DEP) == {}
    assert has_rule_labels([item]) and not has_rule_labels([item, plain])
