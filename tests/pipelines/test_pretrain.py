"""`oar pretrain` on the tiny shards: labels never reach the loss, the encoder stays yaw-invariant, resume is the
uninterrupted run, the run folder is the trainer's; `oar train --init` refuses what does not fit, by name."""
import json
import math

import numpy as np
import pytest
import torch
from tiny_dataset import SMALL_MODEL

import pipelines.pretrain as pt
from oar_data.frames import rotate_points
from oar_model.fsoe import FSOEncoder
from pipelines.common.errors import CheckpointError
from pipelines.training.checkpoint import load
from pipelines.training.config import model_config
from pipelines.training.encoder_init import ENCODER_KIND


def _cfg(shards, out, **kw):
    return pt.PretrainConfig(shards=str(shards), out=str(out), **({"epochs": 2, "warmup_epochs": 1.0,
                                                                   "progress": False, "batch_size": 2} | kw))


def _records(folder):
    rows = [json.loads(x) for x in (folder / "log.jsonl").read_text().splitlines()]
    return [{k: v for k, v in r.items() if k != "seconds"} for r in rows]


@pytest.fixture(scope="module")
def pretrained(tiny_shards, tmp_path_factory):
    """A 2-epoch pretraining run of the small FSOE on the tiny shards' 4 train objects."""
    out = tmp_path_factory.mktemp("pre")
    res = pt.run(_cfg(tiny_shards, out), model_config(tiny_shards, **SMALL_MODEL))
    return out, res


def test_run_folder_holds_encoder_checkpoint_log_and_curves(pretrained):
    out, res = pretrained
    assert {p.name for p in out.iterdir()} >= {"encoder.pt", "last.pt", "log.jsonl", "curves.png"}
    assert res["objects"] == 4 and len(res["probe_acc"]) == 2
    rows = _records(out)
    assert rows[0]["kind"] == "val" and rows[0]["epoch"] == -1  # the random encoder's probe
    assert [r["step"] for r in rows if r["kind"] == "step"] == [1, 2, 3, 4]
    assert all(0 <= r["probe_acc"] <= 100 for r in rows if r["kind"] == "val")
    enc = load(out / "encoder.pt")
    assert enc["kind"] == ENCODER_KIND and enc["epoch"] == 1


def test_labels_never_reach_the_loss(tiny_shards, tmp_path, monkeypatch, pretrained):
    """Other labels (the probe's only input from them) leave every loss and weight as they were."""
    real, calls = pt.object_labels, []

    def other_labels(shards, split, manifest=None):
        calls.append(split)
        return (real(shards, split, manifest) * 7 + 3) % 160

    monkeypatch.setattr(pt, "object_labels", other_labels)
    pt.run(_cfg(tiny_shards, tmp_path / "other"), model_config(tiny_shards, **SMALL_MODEL))
    assert calls  # the probe did read them
    a, b = load(pretrained[0] / "last.pt"), load(tmp_path / "other" / "last.pt")
    assert all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])
    steps = lambda rows: [r for r in rows if r["kind"] == "step"]  # noqa: E731
    assert steps(_records(pretrained[0])) == steps(_records(tmp_path / "other"))


def test_encoder_is_yaw_invariant_before_and_after_pretraining(tiny_shards, pretrained):
    points = torch.from_numpy(pt.split_objects(tiny_shards, "train"))
    rotated = {d: torch.from_numpy(rotate_points(points.numpy(), d)).float() for d in (33.3, 90, 217.0)}
    mc = model_config(tiny_shards, **SMALL_MODEL)
    torch.manual_seed(0)
    scratch = FSOEncoder(mc.hidden, mc.fsoe_patches, mc.fsoe_k, mc.fsoe_dim, mc.fsoe_layers, mc.fsoe_heads)
    after = FSOEncoder(mc.hidden, mc.fsoe_patches, mc.fsoe_k, mc.fsoe_dim, mc.fsoe_layers, mc.fsoe_heads)
    after.load_state_dict(load(pretrained[0] / "encoder.pt")["model"])
    assert any(not torch.equal(a, b) for a, b in zip(scratch.state_dict().values(), after.state_dict().values()))
    for enc in (scratch.eval(), after.eval()):
        with torch.no_grad():
            base = enc(points)
            assert max((base - enc(r)).abs().max().item() for r in rotated.values()) <= 1e-5


def test_resume_after_a_kill_gives_the_uninterrupted_run(tiny_shards, tmp_path, monkeypatch, pretrained):
    real, drawn = pt.plot_curves, []

    def killed_after_first_epoch(*a, **kw):
        real(*a, **kw)
        drawn.append(1)
        raise KeyboardInterrupt

    monkeypatch.setattr(pt, "plot_curves", killed_after_first_epoch)
    with pytest.raises(KeyboardInterrupt):
        pt.run(_cfg(tiny_shards, tmp_path / "part"), model_config(tiny_shards, **SMALL_MODEL))
    assert load(tmp_path / "part" / "last.pt")["epoch"] == 0
    monkeypatch.setattr(pt, "plot_curves", real)
    pt.run(_cfg(tiny_shards, tmp_path / "part", resume=True), model_config(tiny_shards, **SMALL_MODEL))
    a, b = load(pretrained[0] / "last.pt"), load(tmp_path / "part" / "last.pt")
    assert b["epoch"] == 1 and all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])
    assert _records(pretrained[0]) == _records(tmp_path / "part")


def test_an_existing_run_is_not_overwritten_and_resume_refuses_other_options(tiny_shards, pretrained):
    out = pretrained[0]
    with pytest.raises(ValueError, match="holds a run"):
        pt.run(_cfg(tiny_shards, out), model_config(tiny_shards, **SMALL_MODEL))
    with pytest.raises(CheckpointError, match=r"mask_ratio: 0.75 in the checkpoint, 0.5 now"):
        pt.run(_cfg(tiny_shards, out, resume=True, mask_ratio=0.5), model_config(tiny_shards, **SMALL_MODEL))


@pytest.mark.parametrize("field,value,expected", [("mask_ratio", 1.0, "mask_ratio"), ("epochs", 0, "epochs"),
                                                  ("lr", 0.0, "lr"), ("device", "tpu", "device")])
def test_pretrain_config_refuses_bad_values_by_name(field, value, expected):
    with pytest.raises(ValueError, match=f"pretrain: {expected} = "):
        pt.PretrainConfig(shards="s", out="o", **{field: value})


def test_probe_is_a_fitted_logistic_regression():
    gen = torch.Generator().manual_seed(0)
    centres = torch.randn(3, 8, generator=gen) * 4
    y = torch.arange(60) % 3
    x = centres[y] + torch.randn(60, 8, generator=gen)
    assert pt.probe_accuracy(x[:40], y[:40].numpy(), x[40:], y[40:].numpy()) == 100.0
    assert pt.probe_accuracy(x[:40], y[:40].numpy(), x[40:], (y[40:] + 1).numpy() % 3) == 0.0
    assert math.isnan(pt.probe_accuracy(x[:40], y[:40].numpy(), x[:0], np.zeros(0)))


def test_oar_pretrain_reads_the_manifest_once(tiny_shards, tmp_path, manifest_reads):
    from click.testing import CliRunner

    from cli import main

    result = CliRunner().invoke(main, ["pretrain", "--shards", str(tiny_shards), "--out", str(tmp_path / "pre"),
                                       "--epochs", "1", "--threads", "1"])
    assert result.exit_code == 0, result.output
    assert len(manifest_reads) == 1, manifest_reads
