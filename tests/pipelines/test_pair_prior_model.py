"""ModelConfig.pair_prior: `oar train` fills the model's class-pair prior from its training labels without changing
the training; PredCls reads the predicates at the given classes and SGCls those at the model's own; turned frames
stay exact; an export of such a model scores as the checkpoint does."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from test_evaluate_predictions import assert_same_metrics, only
from tiny_dataset import small_model

from oar_data.frames import column_permutation
from oar_data.stream import ShardSet
from oar_eval.metrics import scene_recall
from oar_eval.pair_prior import fit, log_odds, shard_arrays
from pipelines.evaluate import EvaluateConfig
from pipelines.evaluate import run as evaluate
from pipelines.export_graphs import ExportConfig
from pipelines.export_graphs import run as export
from pipelines.graphs.predict_shards import predict_items
from pipelines.train import TrainConfig
from pipelines.train import run as train
from pipelines.training.checkpoint import load, model_from

GIVEN = "predcls_rel_probs"


def trained(shards, out, **switches):
    train(TrainConfig(shards=str(shards), out=str(out), epochs=3, warmup_epochs=0, batch_size=4, lr=3e-3,
                      progress=False, precision="fp32", artefacts=False), small_model(**switches))
    return out / "best.pt"


@pytest.fixture(scope="module")
def runs(sample_shards, tmp_path_factory):
    """best.pt of the same run with and without the prior; the lifted head with it."""
    root = tmp_path_factory.mktemp("pair_prior")
    return {"prior": trained(sample_shards, root / "prior", pair_prior=True),
            "plain": trained(sample_shards, root / "plain"),
            "lifted": trained(sample_shards, root / "lifted", pair_prior=True, dep_head="lifted")}


def test_the_table_is_the_prior_of_the_training_labels_and_the_training_is_unchanged(runs, sample_shards):
    with_prior, plain = load(runs["prior"])["model"], load(runs["plain"])["model"]
    assert set(with_prior) - set(plain) == {"pair_log_odds"}
    for name, weights in plain.items():  # a buffer the loss never reads: the same weights, bit for bit
        assert torch.equal(weights, with_prior[name]), name
    model = model_from(load(runs["prior"]), runs["prior"])
    train_set = ShardSet(sample_shards, "train")
    expected = log_odds(fit(shard_arrays(train_set), len(train_set.manifest["classes"]), len(train_set.predicates)),
                        small_model().ind_columns)
    assert np.abs(expected).max() > 1  # the classes say something
    np.testing.assert_array_equal(model.pair_log_odds.numpy(), expected)
    assert load(runs["prior"])["model_cfg"]["pair_prior"] is True
    assert "pair_prior" not in load(runs["plain"])["model_cfg"]  # recorded only where it differs from before


def test_predcls_reads_the_given_classes_and_sgcls_the_models_own(runs, sample_shards):
    val = ShardSet(sample_shards, "validation")
    items = predict_items(model_from(load(runs["prior"]), runs["prior"]), val)
    plain = predict_items(model_from(load(runs["plain"]), runs["plain"]), val)
    assert all(GIVEN in it for it in items) and not any(GIVEN in it for it in plain)
    assert any(np.abs(it[GIVEN] - it["rel_probs"]).max() > 1e-3 for it in items)  # the two classes differ somewhere
    dep = list(small_model().dep_columns)
    for it, p in zip(items, plain):  # the directional columns are the network's alone
        np.testing.assert_array_equal(it[GIVEN][:, dep], p["rel_probs"][:, dep])
        np.testing.assert_array_equal(it["rel_probs"][:, dep], p["rel_probs"][:, dep])
    as_given = [dict(it, rel_probs=it[GIVEN]) for it in items]
    without = [{k: v for k, v in it.items() if k != GIVEN} for it in items]
    # assert_equal: NaN (a predicate no item has) equals NaN
    np.testing.assert_equal(scene_recall(items, "predcls", (50,)), scene_recall(as_given, "predcls", (50,)))
    np.testing.assert_equal(scene_recall(items, "sgcls", (50,)), scene_recall(without, "sgcls", (50,)))
    assert scene_recall(items, "predcls", (50,))["R@50"] != scene_recall(without, "predcls", (50,))["R@50"]


def test_the_lifted_head_with_the_prior_still_turns_exactly(runs, sample_shards):
    val = ShardSet(sample_shards, "validation")
    model = model_from(load(runs["lifted"]), runs["lifted"])
    a, b = predict_items(model, val, 0), predict_items(model, val, 90)
    perm = column_permutation(90, val.predicates)
    for key in ("rel_probs", GIVEN):
        assert max(np.abs(y[key][:, perm] - x[key]).max() for x, y in zip(a, b)) <= 1e-6, key
    res = evaluate(EvaluateConfig(checkpoints=(str(runs["lifted"]),), shards=str(sample_shards), progress=False))
    deltas = only(res, runs["lifted"])["delta"]
    assert sorted(deltas) == ["180", "270", "90"]
    for theta, delta in deltas.items():
        assert all(abs(v) <= 1e-9 for v in delta.values()), (theta, delta)


def test_an_export_of_a_model_with_the_prior_scores_as_its_checkpoint(runs, sample_shards, tmp_path):
    export(ExportConfig(checkpoint=str(runs["prior"]), shards=str(sample_shards), out=str(tmp_path / "x"),
                        formats="h5", progress=False))
    h5 = tmp_path / "x" / "graphs.h5"
    ref = evaluate(EvaluateConfig(checkpoints=(str(runs["prior"]),), shards=str(sample_shards), georule=True,
                                  progress=False))
    res = evaluate(EvaluateConfig(checkpoints=(), predictions=(str(h5),), shards=str(sample_shards), georule=True,
                                  progress=False))
    assert_same_metrics(only(res, h5), only(ref, runs["prior"]))
    assert_same_metrics(only(res, f"{h5} + GeoRule-Hybrid"), only(ref, f"{runs['prior']} + GeoRule-Hybrid"))


def test_attaching_the_prior_to_an_earlier_run_gives_the_run_with_it(runs, sample_shards, tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    tool = Path(__file__).resolve().parents[2] / "bench" / "tools" / "attach_pair_prior.py"
    out = tmp_path / "attached.pt"
    cmd = [sys.executable, str(tool), "--checkpoint", str(runs["plain"]), "--shards", str(sample_shards)]
    subprocess.run([*cmd, "--out", str(out)], check=True, capture_output=True)
    attached, direct = load(out), load(runs["prior"])
    assert attached["model_cfg"] == direct["model_cfg"] and attached["model"].keys() == direct["model"].keys()
    for name, weights in direct["model"].items():
        assert torch.equal(weights, attached["model"][name]), name
    again = subprocess.run([*cmd, "--out", str(out)], capture_output=True, text=True)
    assert again.returncode != 0 and "exists" in again.stderr
    twice = subprocess.run([sys.executable, str(tool), "--checkpoint", str(out), "--shards", str(sample_shards),
                            "--out", str(tmp_path / "b.pt")], capture_output=True, text=True)
    assert twice.returncode != 0 and "already has a class-pair prior" in twice.stderr


def test_resuming_a_run_from_before_the_option_names_the_switch(runs, tmp_path):
    import shutil
    from dataclasses import replace

    from pipelines.common.errors import CheckpointError

    folder = tmp_path / "old"
    shutil.copytree(runs["plain"].parent, folder)
    cfg = load(folder / "last.pt")["train_cfg"]
    resumed = replace(TrainConfig(**{k: v for k, v in cfg.items() if k in TrainConfig.__dataclass_fields__}),
                      out=str(folder), resume=True, progress=False)
    with pytest.raises(CheckpointError, match="model_cfg differs: pair_prior.*resumes with --no-pair-prior"):
        train(resumed, small_model(pair_prior=True))
