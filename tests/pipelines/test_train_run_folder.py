"""`oar train` never overwrites a run, resumes only the same run, validates its options, and handles a full disk.

Every refusal happens before any training step and leaves the run folder byte for byte as it was.
"""
import errno
import json
import shutil
from dataclasses import replace
from pathlib import Path

import pytest
import torch
from tiny_dataset import small_model

import oar_model
from oar_data.errors import DiskFullError, MissingFileError
from pipelines.common.errors import CheckpointError
from pipelines.train import TrainConfig, run
from pipelines.training.checkpoint import load
from pipelines.training.run_folder import keep_log_before

SMALL = small_model()


class Touch:
    """Unpickling this creates ``marker`` (the harmless stand-in for os.system in a hostile checkpoint)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return open, (self.marker, "a")


@pytest.fixture(scope="module")
def interrupted(tiny_shards, tmp_path_factory):
    """(run folder, its config): a 2-epoch run killed after epoch 0 (last.pt, best.pt, log.jsonl, curves.png)."""
    import pipelines.train as tr

    out = tmp_path_factory.mktemp("interrupted") / "run"
    cfg = TrainConfig(shards=str(tiny_shards), out=str(out), epochs=2, warmup_epochs=1, progress=False)
    real = tr.plot_curves

    def killed(*a):
        real(*a)
        raise KeyboardInterrupt

    tr.plot_curves = killed
    try:
        with pytest.raises(KeyboardInterrupt):
            run(cfg, SMALL)
    finally:
        tr.plot_curves = real
    assert load(out / "last.pt")["epoch"] == 0
    return out, cfg


@pytest.fixture
def copy(interrupted, tmp_path):
    """A fresh copy of the interrupted run (in another folder: ``out`` may change on resume) and its config."""
    src, cfg = interrupted
    dst = tmp_path / "run"
    shutil.copytree(src, dst)
    return dst, replace(cfg, out=str(dst))


@pytest.fixture
def no_steps(monkeypatch):
    """Fails the test if a training step runs."""
    def step(*a, **k):
        raise AssertionError("a training step ran")

    monkeypatch.setattr(oar_model, "compute_loss", step)


def snapshot(folder: Path) -> dict:
    return {p.relative_to(folder): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_an_existing_run_is_not_overwritten_without_resume(copy, no_steps):
    out, cfg = copy
    before = snapshot(out)
    with pytest.raises(ValueError, match=rf"^{out}: holds a run \(last.pt, best.pt, log.jsonl\); expected a new or "
                                         r"empty folder: pass --resume to continue that run, or choose another --out$"):
        run(cfg, SMALL)
    assert snapshot(out) == before


def test_resume_without_last_pt_is_refused_naming_it(copy, tmp_path, no_steps):
    out, cfg = copy
    (out / "last.pt").unlink()
    before = snapshot(out)
    with pytest.raises(MissingFileError, match=rf"^{out / 'last.pt'}: checkpoint to resume: expected last.pt of an "
                                               "interrupted run"):
        run(replace(cfg, resume=True), SMALL)
    assert snapshot(out) == before
    with pytest.raises(MissingFileError, match="nowhere/last.pt"):
        run(replace(cfg, out=str(tmp_path / "nowhere"), resume=True), SMALL)
    assert not (tmp_path / "nowhere").exists()


def test_resume_with_other_model_switches_names_the_fields_and_both_values(copy, no_steps):
    out, cfg = copy
    before = snapshot(out)
    with pytest.raises(CheckpointError) as e:
        run(replace(cfg, resume=True), replace(SMALL, encoder="pointnet", oage=False))
    assert str(e.value) == (f"{out / 'last.pt'}: model_cfg differs: encoder: 'fsoe' in the checkpoint, 'pointnet' "
                            "now; oage: True in the checkpoint, False now: expected the model switches and sizes of "
                            "the run being resumed (or another --out)")
    assert snapshot(out) == before


def test_resume_on_other_shards_names_both_config_hashes(copy, tiny_dataset, tmp_path, no_steps):
    from oar_data.manifest import read_manifest
    from pipelines.preprocess import PreprocessConfig
    from pipelines.preprocess import run as preprocess

    out, cfg = copy
    rscan, ssg = tiny_dataset
    other = tmp_path / "other-shards"
    preprocess(PreprocessConfig(rscan=str(rscan), ssg=str(ssg), out=str(other), seed=1, progress=False))
    theirs, mine = read_manifest(other)["config_hash"], load(out / "last.pt")["shards_config_hash"]
    assert theirs != mine
    before = snapshot(out)
    with pytest.raises(CheckpointError, match=rf"^{out / 'last.pt'}: shards config hash '{mine}' in the checkpoint: "
                                              rf"expected '{theirs}' of {other / 'manifest.json'}: the run was "
                                              "trained on other shards"):
        run(replace(cfg, shards=str(other), resume=True), SMALL)
    assert snapshot(out) == before


@pytest.mark.parametrize("field, value, saved", [
    ("lr", 1e-2, 1e-3), ("batch_size", 4, 8), ("augment", "cardinal", "none"), ("seed", 1, 0),
    ("warmup_epochs", 2, 1), ("epochs", 3, 2), ("weight_decay", 0.0, 1e-4), ("val_every", 2, 1),
    ("max_steps_per_epoch", 1, 0),
])
def test_resume_with_other_training_options_names_them(copy, no_steps, field, value, saved):
    out, cfg = copy
    before = snapshot(out)
    with pytest.raises(CheckpointError, match=rf"^{out / 'last.pt'}: training options differ: {field}: "
                                              rf"{saved!r} in the checkpoint, {value!r} now: expected the options "
                                              "of the run being resumed"):
        run(replace(cfg, resume=True, **{field: value}), SMALL)
    assert snapshot(out) == before


def test_resume_may_move_the_folder_and_change_threads_and_progress(copy, interrupted):
    out, cfg = copy
    assert load(out / "last.pt")["train_cfg"]["out"] != str(out)  # the copy lives elsewhere
    res = run(replace(cfg, resume=True, threads=1, progress=True), SMALL)
    assert load(out / "last.pt")["epoch"] == 1 and [r["epoch"] for r in res["history"]] == [0, 1]


def test_resume_from_a_hostile_last_pt_runs_nothing_and_writes_nothing(copy, tmp_path, no_steps):
    from click.testing import CliRunner

    from cli import main as oar

    out, cfg = copy
    marker = tmp_path / "ran"
    torch.save({"model": {}, "x": Touch(marker)}, out / "last.pt")
    before = snapshot(out)
    with pytest.raises(CheckpointError, match=rf"^{out / 'last.pt'}: objects that are not tensors"):
        run(replace(cfg, resume=True), SMALL)
    res = CliRunner().invoke(oar, ["train", "--shards", cfg.shards, "--out", str(out), "--resume", "--epochs", "2"])
    assert res.exit_code == 1 and f"{out / 'last.pt'}: objects that are not tensors" in res.output
    assert not marker.exists() and snapshot(out) == before


@pytest.mark.parametrize("field, value, expected", [
    ("epochs", 0, "an integer >= 1"), ("batch_size", 0, "an integer >= 1"), ("batch_size", -1, "an integer >= 1"),
    ("val_every", 0, "an integer >= 1"), ("threads", -1, "an integer >= 0"),
    ("max_steps_per_epoch", -1, "an integer >= 0"), ("seed", -3, "an integer >= 0"), ("epochs", 2.5, "an integer >= 1"),
    ("lr", 0.0, "a finite number > 0"), ("lr", float("nan"), "a finite number > 0"),
    ("warmup_epochs", -1.0, "a finite number >= 0"), ("weight_decay", float("inf"), "a finite number >= 0"),
    ("augment", "random", "one of ('none', 'cardinal', 'cardinal4', 'yaw')"),
    ("device", "gpu", "one of ('auto', 'cpu', 'cuda')"),
])
def test_train_config_refuses_bad_values_naming_field_value_and_expectation(field, value, expected):
    with pytest.raises(ValueError) as e:
        TrainConfig(shards="s", out="o", **{field: value})
    assert str(e.value) == f"train: {field} = {value!r}; expected {expected}"


def torch_save_fails_midway(obj, f):
    with open(f, "wb") as fh:
        fh.write(b"PK\x03\x04" + b"\0" * 4096)
    raise RuntimeError("[enforce fail at inline_container.cc:664] . unexpected pos 0 vs 12345 ... file write failed")


@pytest.mark.parametrize("failing, name", [(1, "best.pt"), (2, "last.pt")])
def test_a_full_disk_while_checkpointing_names_the_file_and_leaves_no_tmp(tiny_shards, tmp_path, monkeypatch,
                                                                          failing, name):
    real, calls = torch.save, []

    def save_until_full(obj, f, *a, **k):
        calls.append(f)
        return torch_save_fails_midway(obj, f) if len(calls) == failing else real(obj, f, *a, **k)

    monkeypatch.setattr(torch, "save", save_until_full)
    out = tmp_path / "run"
    with pytest.raises(DiskFullError, match=rf"^{out / name}: writing: expected free disk space"):
        run(TrainConfig(shards=str(tiny_shards), out=str(out), epochs=1, warmup_epochs=0, progress=False), SMALL)
    assert [Path(f).name for f in calls] == ["best.pt.tmp", "last.pt.tmp"][:failing]
    assert not list(out.glob("*.tmp"))


def test_a_full_disk_while_trimming_the_log_names_it_and_keeps_the_old_log(tmp_path, monkeypatch):
    log = tmp_path / "log.jsonl"
    rows = [{"kind": "step", "epoch": e, "step": e + 1} for e in range(3)]
    log.write_text("".join(json.dumps(r) + "\n" for r in rows))
    before = log.read_bytes()
    real = Path.write_text

    def full(self, text, *a, **k):
        real(self, text[:5], *a, **k)
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Path, "write_text", full)
    with pytest.raises(DiskFullError, match=rf"^{log}: writing"):
        keep_log_before(log, 1)
    assert log.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["log.jsonl"]
    monkeypatch.setattr(Path, "write_text", real)
    keep_log_before(log, 2)
    assert [json.loads(x)["epoch"] for x in log.read_text().splitlines()] == [0, 1]


def test_a_run_checkpoint_keeps_no_numpy_objects(interrupted):
    ck = torch.load(interrupted[0] / "last.pt", weights_only=True)
    assert type(ck["best"]) is float and all(type(v) is float for r in ck["history"] for k, v in r.items()
                                             if k.startswith(("sgcls", "predcls", "object")))
