"""`oar evaluate --dense --dense-step 15` on a generated benchmark with rule labels, and on shards without them."""
import json

import numpy as np
import pytest
from test_evaluate import Oracle, cfg_for
from tiny_dataset import small_model

from oar_data.frames import CARDINAL
from oar_data.rule_labels import RULE_ANGLES
from oar_data.stream import ShardSet
from pipelines.evaluate import EvaluateConfig, evaluate_model, run


def test_perfect_rule_oracle_scores_100_at_every_15_degrees(rule_benchmark):
    shards = rule_benchmark[2]
    cfg = cfg_for(frames=CARDINAL, dense=True, dense_step=15)
    rule_set = ShardSet(shards, "train", directional="rule")  # the oracle reads the rule's labels at every angle
    res = evaluate_model(Oracle("perfect", rule_set.predicates), rule_set, cfg, {})
    assert list(res["dense"]) == [str(a) for a in RULE_ANGLES]
    for a, d in res["dense"].items():
        assert d["rule_R@50"] == 100.0 and d["rule_dep_mR@50"] == 100.0 and d["cind_R@50"] == 100.0, a
    assert all(res["frames"][str(t)]["predcls"]["R@50"] == 100.0 for t in CARDINAL)  # the rule's Table 3
    # The paper's protocol (Π_θ of the reference labels at the cardinal frames): a perfect oracle of it is perfect
    # at the cardinal frames and off them, where the rule is its ground truth too.
    plain = ShardSet(shards, "train")
    res = evaluate_model(Oracle("perfect", plain.predicates), plain, cfg, {})
    assert all(res["frames"][str(t)]["predcls"]["R@50"] == 100.0 for t in CARDINAL)
    assert all(res["dense"][str(a)]["rule_R@50"] == 100.0 for a in RULE_ANGLES if a not in CARDINAL)


def test_dense_step_that_misses_rule_angles_scores_them_c_ind_only(rule_benchmark):
    s = ShardSet(rule_benchmark[2], "validation")
    res = evaluate_model(Oracle("perfect", s.predicates), s, cfg_for(frames=(0,), dense=True, dense_step=10), {})
    for a, d in res["dense"].items():
        assert ("rule_R@50" in d) == (int(a) % 15 == 0), a


@pytest.fixture(scope="module")
def rule_checkpoint(rule_benchmark, tmp_path_factory):
    from pipelines.train import TrainConfig
    from pipelines.train import run as train

    out = tmp_path_factory.mktemp("rule_run")
    train(TrainConfig(shards=str(rule_benchmark[2]), out=str(out), epochs=1, warmup_epochs=0, progress=False,
                      precision="fp32"), small_model())  # fp32: labels name other precisions
    return out / "best.pt"


def test_run_reports_the_rule_sweep_and_says_so(rule_benchmark, rule_checkpoint, tmp_path):
    res = run(EvaluateConfig(checkpoints=(str(rule_checkpoint),), shards=str(rule_benchmark[2]), frames=(0, 90),
                             dense=True, dense_step=15, out=str(tmp_path), progress=False))
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["dense_labels"] == "rule" and saved["dense_angles"] == list(RULE_ANGLES)
    dense = saved["checkpoints"][str(rule_checkpoint)]["dense"]
    assert all(d["rule_R@50"] is not None and 0 <= d["rule_R@50"] <= 100 for d in dense.values())
    tables = (tmp_path / "tables.txt").read_text()
    assert "against the generator's rule labels" in tables and "labels: the generator's rule" in tables
    row = next(line for line in tables.splitlines() if "directional mR@50" in line and line.startswith("OAR"))
    assert len(row.split()) >= 2 + 24 + 2
    head = (tmp_path / "dense.csv").read_text().splitlines()
    assert head[0].endswith("rule_R@50,rule_dep_mR@50") and len(head) == 1 + 24
    assert res["groups"]["OAR"]["mean"]["dense"]["15"]["rule_R@50"] == dense["15"]["rule_R@50"]


def test_without_rule_labels_the_sweep_is_c_ind_only_and_says_so(tiny_checkpoint, tiny_shards, tmp_path):
    res = run(EvaluateConfig(checkpoints=(str(tiny_checkpoint),), shards=str(tiny_shards), frames=(0,), dense=True,
                             dense_step=15, out=str(tmp_path), progress=False))
    assert res["dense_labels"] == "none"
    dense = res["checkpoints"][str(tiny_checkpoint)]["dense"]
    assert not any(k.startswith("rule_") for d in dense.values() for k in d)
    assert set(dense["15"]) == {"cind_R@50", "cind_mR@50"} and np.isfinite(dense["15"]["cind_R@50"])
    tables = (tmp_path / "tables.txt").read_text()
    assert "no rule labels" in tables and "only the 22 C_ind predicates" in tables
    assert "against the generator's rule labels" not in tables
