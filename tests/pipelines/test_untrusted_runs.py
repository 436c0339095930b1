"""Issue #21 on runs and checkpoints: data identity by content, restartable and diverged runs, NaN and mistyped
weights, non-finite outputs, one writer per output folder."""
from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from tiny_dataset import small_model

from oar_data.errors import FolderError, NonFiniteError
from pipelines.common.errors import CheckpointError
from pipelines.evaluate import EvaluateConfig
from pipelines.evaluate import run as evaluate
from pipelines.export_graphs import ExportConfig
from pipelines.export_graphs import run as export
from pipelines.train import TrainConfig
from pipelines.train import run as train
from pipelines.training.checkpoint import load

SMALL = small_model()
ROOT = Path(__file__).resolve().parents[2]


def train_cfg(shards, out, **kw) -> TrainConfig:
    return TrainConfig(shards=str(shards), out=str(out), progress=False, **({"epochs": 1, "warmup_epochs": 0} | kw))


def export_cfg(checkpoint, shards, out, **kw) -> ExportConfig:
    return ExportConfig(checkpoint=str(checkpoint), shards=str(shards), out=str(out), progress=False, **kw)


def other_data(tiny_dataset, out: Path) -> Path:
    """Shards of the tiny dataset less one relationship row: other data, the same preprocessing options."""
    from pipelines.preprocess import PreprocessConfig
    from pipelines.preprocess import run as preprocess

    rscan, ssg = tiny_dataset
    path = ssg / "relationships_train.json"
    rels = json.loads(path.read_text())
    rels["scans"][0]["relationships"].pop()
    path.write_text(json.dumps(rels))
    preprocess(PreprocessConfig(rscan=str(rscan), ssg=str(ssg), out=str(out), progress=False))
    return out


def test_resume_onto_other_data_with_the_same_options_is_refused(tiny_shards, tiny_dataset, tmp_path):
    from oar_data.manifest import data_digest, read_manifest

    run_dir = tmp_path / "run"
    train(train_cfg(tiny_shards, run_dir), SMALL)
    other = other_data(tiny_dataset, tmp_path / "other")
    mine, theirs = read_manifest(tiny_shards), read_manifest(other)
    assert mine["config_hash"] == theirs["config_hash"] and data_digest(mine) != data_digest(theirs)
    assert load(run_dir / "last.pt")["shards_digest"] == data_digest(mine)
    with pytest.raises(CheckpointError, match=rf"last\.pt: shards data digest '{data_digest(mine)}' in the checkpoint: "
                                              rf"expected '{data_digest(theirs)}' of .*other/manifest\.json"):
        train(train_cfg(other, run_dir, resume=True), SMALL)


def test_inspect_shows_the_data_digest(tiny_shards):
    from oar_data.manifest import data_digest, read_manifest
    from pipelines.inspect_shards import InspectConfig
    from pipelines.inspect_shards import run as inspect

    digest = data_digest(read_manifest(tiny_shards))
    assert json.loads(inspect(InspectConfig(str(tiny_shards), as_json=True)))["data_digest"] == digest
    assert f"data {digest}" in inspect(InspectConfig(str(tiny_shards)))


def test_evaluation_groups_keep_runs_on_other_data_apart(tiny_checkpoint, tiny_shards, tmp_path):
    from pipelines.training.run_folder import identity_key

    ck = load(tiny_checkpoint)
    assert identity_key(ck) != identity_key(ck | {"shards_digest": "0" * 16})
    older = {k: v for k, v in ck.items() if k != "shards_digest"}  # a run of an older oar: grouped as before
    assert json.loads(identity_key(older)).keys() == {"model", "train", "shards"}


@pytest.mark.parametrize("resume", [False, True])
def test_a_run_folder_without_a_checkpoint_starts_anew(tiny_shards, tmp_path, resume):
    out = tmp_path / "run"
    out.mkdir()
    (out / "log.jsonl").write_text('{"kind": "step", "epoch": 0, "step": 1, "loss": 3.0}\n')  # killed in epoch 0
    train(train_cfg(tiny_shards, out, max_steps_per_epoch=1, resume=resume), SMALL)
    assert load(out / "last.pt")["epoch"] == 0
    steps = [json.loads(x) for x in (out / "log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in steps if r["kind"] == "step"] == [1]


def test_a_diverged_run_stops_at_the_first_non_finite_loss(tiny_shards, tmp_path):
    out = tmp_path / "run"
    with pytest.raises(NonFiniteError, match=r"log\.jsonl: (loss (nan|inf) at|weights \S+ after|validation after) "
                                             r"step \d+ \(epoch 1\).*: expected finite values: the run diverged"):
        train(train_cfg(tiny_shards, out, lr=1e30), SMALL)
    assert not (out / "last.pt").exists()
    for line in (out / "log.jsonl").read_text().splitlines():  # strict JSON: no NaN literal in the log
        json.loads(line, parse_constant=lambda c: pytest.fail(f"{c} in log.jsonl"))


def test_an_unreadable_log_line_on_resume_names_the_file_and_line(tiny_shards, tmp_path):
    from oar_data.errors import JSONFormatError

    out = tmp_path / "run"
    train(train_cfg(tiny_shards, out, epochs=2, max_steps_per_epoch=1), SMALL)
    (out / "log.jsonl").write_text('{"epoch": 0}\n{not json\n')
    ck = load(out / "last.pt")
    torch.save(ck | {"epoch": 0}, out / "last.pt")
    with pytest.raises(JSONFormatError, match=r"log\.jsonl: line 2 \('\{not json'\): expected a JSON record"):
        train(train_cfg(tiny_shards, out, epochs=2, max_steps_per_epoch=1, resume=True), SMALL)


# ----------------------------------------------------------------------------------------------- weights
def doctored(tiny_checkpoint, tmp_path, change) -> Path:
    ck = load(tiny_checkpoint)
    key = next(k for k, v in ck["model"].items() if v.is_floating_point())
    ck["model"][key] = change(ck["model"][key])
    path = tmp_path / "doctored.pt"
    torch.save(ck, path)
    return path, key


@pytest.mark.parametrize("change, says", [
    (lambda t: torch.full_like(t, float("nan")), "holds {n} NaN or infinite value"),
    (lambda t: t.to(torch.int64), "of dtype torch.int64: expected torch.float32"),
    (lambda t: t.to(torch.complex64), "of dtype torch.complex64: expected torch.float32"),
])
def test_bad_weights_are_refused_at_load_naming_the_tensor(tiny_checkpoint, tiny_shards, tmp_path, change, says):
    path, key = doctored(tiny_checkpoint, tmp_path, change)
    n = load(path)["model"][key].numel()
    out = tmp_path / "out"
    with pytest.raises(CheckpointError, match=rf"doctored\.pt: model weights: {key.replace('.', r'[.]')} "
                                              + says.format(n=n).replace("(", r"\(").replace(".", r"\.")):
        export(export_cfg(path, tiny_shards, out))
    with pytest.raises(CheckpointError, match="doctored.pt: model weights"):
        evaluate(EvaluateConfig(checkpoints=(str(path),), shards=str(tiny_shards), progress=False))
    assert not out.exists()


def test_non_finite_outputs_stop_export_naming_checkpoint_and_subgraph(tiny_checkpoint, tiny_shards, tmp_path,
                                                                       monkeypatch):
    import pipelines.graphs.predict_shards as predict

    real = predict.predict_batches

    def poisoned(*a, **k):
        for batch in real(*a, **k):
            for items in batch.values():
                items[0]["obj_probs"] = np.full_like(items[0]["obj_probs"], np.nan)
            yield batch

    monkeypatch.setattr(predict, "predict_batches", poisoned)
    out = tmp_path / "out"
    with pytest.raises(NonFiniteError, match=r"best\.pt: obj_probs of sub-graph \S+_\d+ in frame 0: \d+ NaN or "
                                             r"infinite: expected finite probabilities"):
        export(export_cfg(tiny_checkpoint, tiny_shards, out))
    assert not out.exists()
    with pytest.raises(NonFiniteError, match=r"best\.pt: obj_probs of sub-graph \S+_\d+ at 0°"):
        evaluate(EvaluateConfig(checkpoints=(str(tiny_checkpoint),), shards=str(tiny_shards), out=str(out),
                                progress=False))
    assert not out.exists()


def test_the_same_checkpoint_under_two_names_is_one_checkpoint(tiny_checkpoint, monkeypatch):
    monkeypatch.chdir(tiny_checkpoint.parent.parent)
    run_dir = tiny_checkpoint.parent.name
    with pytest.raises(ValueError, match="distinct files"):
        EvaluateConfig(checkpoints=(f"{run_dir}/best.pt", f"./{run_dir}/best.pt"), shards="s")


def test_metrics_json_that_is_a_folder_is_refused_before_any_work(tiny_checkpoint, tiny_shards, tmp_path,
                                                                  monkeypatch):
    import pipelines.evaluate as ev

    (tmp_path / "metrics.json").mkdir()
    monkeypatch.setattr(ev, "evaluate_model", lambda *a, **k: pytest.fail("evaluated"))
    with pytest.raises(FolderError, match=r"metrics\.json: a folder: expected a file"):
        evaluate(EvaluateConfig(checkpoints=(str(tiny_checkpoint),), shards=str(tiny_shards), out=str(tmp_path),
                                progress=False))


# ----------------------------------------------------------------------------------------------- one writer
HOLDER = """
import sys
sys.path.insert(0, {root!r})
from oar_data.folders import owned_folder
with owned_folder({out!r}, "oar export-graphs"):
    print("locked", flush=True)
    sys.stdin.read()
"""


@pytest.mark.parametrize("command", ["export-graphs", "evaluate", "train"])
def test_a_second_writer_into_one_folder_is_refused_by_name(tiny_checkpoint, tiny_shards, tmp_path, command):
    out = tmp_path / "out"
    holder = subprocess.Popen([sys.executable, "-c", HOLDER.format(root=str(ROOT), out=str(out))],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline() == "locked\n"
        with pytest.raises(FolderError, match=rf"out/\.lock: held by `oar export-graphs`, pid {holder.pid}"):
            if command == "export-graphs":
                export(export_cfg(tiny_checkpoint, tiny_shards, out))
            elif command == "evaluate":
                evaluate(EvaluateConfig(checkpoints=(str(tiny_checkpoint),), shards=str(tiny_shards), out=str(out),
                                        progress=False))
            else:
                train(train_cfg(tiny_shards, out), SMALL)
        assert sorted(p.name for p in out.iterdir()) == [".lock"]
    finally:
        holder.stdin.close()
        holder.wait()


@pytest.mark.parametrize("name", ["log.jsonl", "curves.png"])
def test_a_run_file_linking_outside_is_refused_and_its_target_kept(tiny_shards, tmp_path, name):
    outside = tmp_path / "theirs.txt"
    outside.write_text("theirs")
    out = tmp_path / "run"
    out.mkdir()
    (out / name).symlink_to(outside)
    with pytest.raises(FolderError, match=rf"run/{name.replace('.', '[.]')}: a symbolic link"):
        train(train_cfg(tiny_shards, out, max_steps_per_epoch=1), SMALL)
    assert outside.read_text() == "theirs" and (out / name).is_symlink()


@pytest.mark.parametrize("field", ["dropout", "model_cfg", "train_cfg", "dep_columns", "hidden"])
def test_malformed_checkpoint_configs_are_named_errors(tiny_checkpoint, tiny_shards, tmp_path, field):
    ck = load(tiny_checkpoint)
    if field == "dropout":
        ck["model_cfg"] = ck["model_cfg"] | {"dropout": "0.4"}
    elif field == "dep_columns":
        ck["model_cfg"] = ck["model_cfg"] | {"dep_columns": None}
    elif field == "hidden":
        ck["model_cfg"] = ck["model_cfg"] | {"hidden": 2**20, "gnn_heads": 8}
    else:
        ck[field] = [1, 2]
    path = tmp_path / "bad.pt"
    torch.save(ck, path)
    with pytest.raises(CheckpointError, match=r"bad\.pt: "):
        export(export_cfg(path, tiny_shards, tmp_path / "out"))
    if field == "train_cfg":
        with pytest.raises(CheckpointError, match=r"bad\.pt: "):
            evaluate(EvaluateConfig(checkpoints=(str(path),), shards=str(tiny_shards), progress=False))


def test_resume_keeps_the_shards_folder_free_to_move(tiny_shards, tmp_path, monkeypatch):
    """The shards' path is no part of a run (run_folder.FREE_ON_RESUME; their content is, by digest): a run killed
    after its first epoch resumes on a copy elsewhere and ends as the uninterrupted run on the original does."""
    import shutil

    import pipelines.train as tr
    from pipelines.training.checkpoint import load

    cfg = train_cfg(tiny_shards, tmp_path / "full", epochs=2, max_steps_per_epoch=1)
    train(cfg, SMALL)
    real = tr.end_epoch

    def killed_after_first_epoch(r, epoch, rec):
        real(r, epoch, rec)
        raise KeyboardInterrupt

    monkeypatch.setattr(tr, "end_epoch", killed_after_first_epoch)
    run_dir = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        train(replace(cfg, out=str(run_dir)), SMALL)
    monkeypatch.setattr(tr, "end_epoch", real)
    moved = tmp_path / "moved-shards"
    shutil.copytree(tiny_shards, moved)
    resumed = train(replace(cfg, shards=str(moved), out=str(run_dir), resume=True), SMALL)
    full, part = load(tmp_path / "full" / "last.pt"), load(run_dir / "last.pt")
    assert resumed["steps"] == 2 and part["epoch"] == 1 and part["train_cfg"]["shards"] == str(moved)
    assert all(torch.equal(full["model"][k], part["model"][k]) for k in full["model"])


def test_torch_short_write_on_a_full_disk_is_a_disk_full_error(tiny_shards, tmp_path, monkeypatch):
    from oar_data.errors import DiskFullError

    def short(obj, f, *a, **k):
        Path(f).write_bytes(b"PK")  # what torch's zip writer leaves when the disk fills as it closes the archive
        raise RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos 576 vs 534")

    monkeypatch.setattr(torch, "save", short)
    out = tmp_path / "run"
    with pytest.raises(DiskFullError, match=r"run/(best|last)\.pt: writing: expected free disk space"):
        train(train_cfg(tiny_shards, out, max_steps_per_epoch=1), SMALL)
    assert not list(out.glob("*.pt*"))
