"""`oar train --lr-scaling` and `--warmup-steps`: the learning rate a step uses, and the identities of older runs."""
import dataclasses
import json
import math

import pytest
from click.testing import CliRunner

from cli import main
from pipelines.train import TrainConfig
from pipelines.training.checkpoint import load
from pipelines.training.lr_schedule import lr_factor, scaled_lr
from pipelines.training.run_folder import recorded


@pytest.mark.parametrize("rule, batch, world, factor", [("none", 64, 1, 1.0), ("linear", 32, 1, 4.0),
                                                         ("linear", 8, 2, 2.0), ("sqrt", 32, 1, 2.0),
                                                         ("sqrt", 4, 1, math.sqrt(0.5))])
def test_the_learning_rate_scales_with_the_global_batch(rule, batch, world, factor):
    cfg = TrainConfig(shards="s", out="o", lr=1e-3, batch_size=batch, lr_scaling=rule)
    assert scaled_lr(cfg, world) == pytest.approx(1e-3 * factor, rel=1e-12)


def test_a_warmup_in_steps_is_exact_whatever_the_epoch_length():
    f = [lr_factor(s, 7, 3, 0.0, warmup_steps=4) for s in range(21)]
    assert f[:4] == [0.25, 0.5, 0.75, 1.0] and f[4] == 1.0 and f[20] < 0.01
    assert [lr_factor(s, 7, 3, 0.5) for s in range(21)] == [lr_factor(s, 7, 3, 0.0, 4) for s in range(21)]


def test_the_warmup_is_given_one_way_and_the_rule_must_be_known():
    with pytest.raises(ValueError, match=r"warmup_steps = 3 and warmup_epochs = 1.0; expected one of them 0"):
        TrainConfig(shards="s", out="o", warmup_steps=3)
    with pytest.raises(ValueError, match=r"lr_scaling = 'cubic'; expected one of \('none', 'linear', 'sqrt'\)"):
        TrainConfig(shards="s", out="o", lr_scaling="cubic")
    with pytest.raises(ValueError, match=r"warmup_steps = -1; expected an integer >= 0"):
        TrainConfig(shards="s", out="o", warmup_steps=-1, warmup_epochs=0)


def test_the_new_options_at_their_defaults_stay_out_of_run_identities():
    kept = recorded("train", dataclasses.asdict(TrainConfig(shards="s", out="o", precision="fp32")))
    assert "lr_scaling" not in kept and "warmup_steps" not in kept
    chosen = dataclasses.asdict(TrainConfig(shards="s", out="o", lr_scaling="sqrt", warmup_epochs=0, warmup_steps=9))
    kept = recorded("train", chosen)
    assert (kept["lr_scaling"], kept["warmup_steps"], kept["warmup_epochs"]) == ("sqrt", 9, 0)


def test_train_scales_the_rate_and_warms_up_in_steps(tiny_shards, tmp_path):
    out = tmp_path / "run"
    r = CliRunner().invoke(main, ["train", "--shards", str(tiny_shards), "--out", str(out), "--epochs", "3",
                                  "--lr", "1e-3", "--batch-size", "32", "--lr-scaling", "linear",
                                  "--warmup-steps", "2", "--threads", "1"])
    assert r.exit_code == 0, r.output
    saved = load(out / "last.pt")["train_cfg"]
    assert (saved["warmup_epochs"], saved["warmup_steps"], saved["lr_scaling"]) == (0.0, 2, "linear")
    lrs = [rec["lr"] for rec in map(json.loads, (out / "log.jsonl").read_text().splitlines()) if rec["kind"] == "step"]
    # one step per epoch (1 train sub-graph): half the peak of 1e-3 x 32 / 8, the peak, the cosine's first step
    assert lrs == pytest.approx([4e-3 * 0.5, 4e-3, 4e-3], rel=1e-12)


def test_both_warmups_given_are_refused_by_the_command(tiny_shards, tmp_path):
    r = CliRunner().invoke(main, ["train", "--shards", str(tiny_shards), "--out", str(tmp_path / "run"),
                                  "--warmup-steps", "2", "--warmup-epochs", "1"])
    assert r.exit_code != 0 and "expected one of them 0" in r.output
    assert not (tmp_path / "run" / "last.pt").exists()
