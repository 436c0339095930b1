"""`oar train --init P/encoder.pt` and `--train-fraction F`: what they refuse, what they record in the run's
identity, and that runs without them keep the identities they had."""
import argparse
import dataclasses
import hashlib
from pathlib import Path

import pytest
import torch
from tiny_dataset import SMALL_MODEL

import pipelines.pretrain as pt
from oar_data.stream import scan_subset
from pipelines.common.errors import CheckpointError
from pipelines.evaluate import model_label
from pipelines.train import TrainConfig, run, setup
from pipelines.training.checkpoint import load, save
from pipelines.training.config import model_config
from pipelines.training.run_folder import identity_key, recorded


@pytest.fixture(scope="module")
def encoder_pt(tiny_shards, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("pre")
    pt.run(pt.PretrainConfig(shards=str(tiny_shards), out=str(out), epochs=1, progress=False),
           model_config(tiny_shards, **SMALL_MODEL))
    return out / "encoder.pt"


def _train(shards, out, **kw):
    # fp32: the labels asserted below are those of one precision on every machine (auto's depends on the CPU)
    return TrainConfig(shards=str(shards), out=str(out), **({"epochs": 1, "warmup_epochs": 0.0, "progress": False,
                                                             "max_steps_per_epoch": 1, "precision": "fp32"} | kw))


def test_init_starts_the_encoder_from_the_pretrained_weights_and_records_the_file(tiny_shards, tmp_path, encoder_pt):
    r = setup(_train(tiny_shards, tmp_path / "run", init=str(encoder_pt)), model_config(tiny_shards, **SMALL_MODEL))
    weights = load(encoder_pt)["model"]
    assert all(torch.equal(v, weights[k]) for k, v in r.model.encoder.state_dict().items())
    assert r.init["sha256"] == hashlib.sha256(encoder_pt.read_bytes()).hexdigest()


def test_init_is_part_of_the_identity_and_resume_keeps_pretrained_and_scratch_apart(tiny_shards, tmp_path,
                                                                                    encoder_pt):
    mc = model_config(tiny_shards, **SMALL_MODEL)
    run(_train(tiny_shards, tmp_path / "pre", init=str(encoder_pt)), mc)
    run(_train(tiny_shards, tmp_path / "scratch"), mc)
    pre, scratch = load(tmp_path / "pre" / "last.pt"), load(tmp_path / "scratch" / "last.pt")
    assert pre["init"]["sha256"] == hashlib.sha256(encoder_pt.read_bytes()).hexdigest() and "init" not in scratch
    assert identity_key(pre) != identity_key(scratch)
    moved = dict(pre, train_cfg=pre["train_cfg"] | {"init": "/elsewhere/encoder.pt", "seed": 5})
    assert identity_key(moved) == identity_key(pre)  # the file's digest counts, not its path or the seed
    assert model_label(pre["model_cfg"], pre["train_cfg"], pre["init"]) == "OAR pretrained"
    with pytest.raises(CheckpointError, match=r"encoder init: encoder.pt with sha256 \w+ in the checkpoint, no "
                                              r"--init \(random weights\) now"):
        run(_train(tiny_shards, tmp_path / "pre", resume=True), mc)
    with pytest.raises(CheckpointError, match=r"no --init \(random weights\) in the checkpoint, encoder.pt with"):
        run(_train(tiny_shards, tmp_path / "scratch", resume=True, init=str(encoder_pt)), mc)


@pytest.mark.parametrize("field,value", [("fsoe_dim", 64), ("hidden", 64), ("encoder", "pointnet")])
def test_init_refuses_an_encoder_of_another_configuration_by_name(tiny_shards, tmp_path, encoder_pt, field, value):
    mc = model_config(tiny_shards, **(SMALL_MODEL | {field: value}))
    with pytest.raises(CheckpointError, match=rf"encoder configuration differs: {field}: .* in the encoder, "
                                              rf"{value!r} in the model"):
        run(_train(tiny_shards, tmp_path / "run", init=str(encoder_pt)), mc)
    assert not (tmp_path / "run").exists()


def test_init_refuses_another_point_count_by_name(tiny_shards, tmp_path, encoder_pt):
    ck = load(encoder_pt)
    other = tmp_path / "encoder64.pt"
    save(other, ck | {"model_cfg": ck["model_cfg"] | {"n_points": 64}})
    with pytest.raises(CheckpointError, match=r"n_points: 64 in the encoder, 128 in the model"):
        run(_train(tiny_shards, tmp_path / "run", init=str(other)), model_config(tiny_shards, **SMALL_MODEL))


def test_init_refuses_an_untrusted_file_and_a_checkpoint_of_train(tiny_shards, tmp_path, encoder_pt):
    hostile = tmp_path / "hostile.pt"
    torch.save(load(encoder_pt) | {"payload": argparse.Namespace(x=1)}, hostile)
    mc = model_config(tiny_shards, **SMALL_MODEL)
    with pytest.raises(CheckpointError, match="refused without unpickling"):
        run(_train(tiny_shards, tmp_path / "a", init=str(hostile)), mc)
    run(_train(tiny_shards, tmp_path / "b"), mc)
    with pytest.raises(CheckpointError, match=r"kind '\(absent: a checkpoint of oar train\)'"):
        run(_train(tiny_shards, tmp_path / "c", init=str(tmp_path / "b" / "last.pt")), mc)
    assert not (tmp_path / "a").exists() and not (tmp_path / "c").exists()


class _Scans:
    def __init__(self, scans):
        self._scans = scans

    def scans(self):
        return self._scans


def test_scan_subset_is_seeded_and_sized_by_the_fraction():
    scans = [f"scan{i:02d}" for i in range(20)] * 3  # a scan per sub-graph entry: repeats count once
    a = scan_subset(_Scans(scans), 0.1, 0)
    assert len(a) == 2 and a <= set(scans) and a == scan_subset(_Scans(list(reversed(scans))), 0.1, 0)
    assert len({frozenset(scan_subset(_Scans(scans), 0.1, s)) for s in range(6)}) > 1
    assert len(scan_subset(_Scans(scans), 0.01, 0)) == 1 and len(scan_subset(_Scans(scans), 1.0, 0)) == 20


def test_train_fraction_trains_on_the_subset_of_scans_and_joins_the_identity(sample_shards, tmp_path):
    mc = model_config(sample_shards, **SMALL_MODEL)
    full = setup(_train(sample_shards, tmp_path / "full"), mc)
    part = setup(_train(sample_shards, tmp_path / "part", train_fraction=0.3), mc)
    scans = set(full.stream.set.scans())
    keep = scan_subset(full.stream.set, 0.3, 0)
    assert len(scans) >= 3 and set(part.stream.set.scans()) == keep < scans
    assert len(part.stream.set) == sum(s in keep for s in full.stream.set.scans())
    assert len(part.val_set) == len(full.val_set)  # validation is never subset
    tc = dataclasses.asdict(part.cfg)
    assert model_label(mc.to_dict(), tc) == "OAR 30% scans"
    ck = {"model_cfg": mc.to_dict(), "train_cfg": tc, "shards_config_hash": "h"}
    assert identity_key(ck) != identity_key(ck | {"train_cfg": dataclasses.asdict(full.cfg)})
    with pytest.raises(ValueError, match=r"train: train_fraction = 0; expected a number in \(0, 1\]"):
        TrainConfig(shards="s", out="o", train_fraction=0)


def test_runs_without_init_or_fraction_keep_their_identity():
    # as recorded (precision never auto), every later field at the value runs had before it
    tc = dataclasses.asdict(TrainConfig(shards="s", out="o", precision="fp32", artefacts=False))
    added = ("init", "train_fraction", "precision", "lr_scaling", "warmup_steps", "artefacts")
    old = {k: v for k, v in tc.items() if k not in added}
    assert recorded("train", tc) == old
    ck = {"model_cfg": {"hidden": 256}, "shards_config_hash": "h"}
    assert identity_key(ck | {"train_cfg": tc}) == identity_key(ck | {"train_cfg": old})
    assert "init" not in identity_key(ck | {"train_cfg": tc})
