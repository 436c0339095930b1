import json

import pytest
import torch
from pictures import drawn_png
from tiny_dataset import small_model

from oar_model import ModelConfig
from pipelines.train import TrainConfig, run
from pipelines.training.checkpoint import load
from pipelines.training.lr_schedule import lr_factor


def test_schedule_warms_up_then_decays_to_zero():
    f = [lr_factor(s, 10, 10, 5) for s in range(100)]
    assert f[0] == 0.02 and f[49] == 1.0 and f[99] < 1e-3
    assert all(a <= b for a, b in zip(f[:50], f[1:50])) and all(a >= b for a, b in zip(f[50:], f[51:]))


def test_checkpoint_and_log_contents(tiny_checkpoint):
    ck = load(tiny_checkpoint)
    assert {"model", "optimizer", "scheduler", "torch_rng", "train_cfg", "model_cfg", "classes", "relationships",
            "schema_version", "epoch", "history"} <= set(ck)
    assert len(ck["classes"]) == 160 and ck["relationships"][0] == "none"
    rows = [json.loads(x) for x in (tiny_checkpoint.parent / "log.jsonl").read_text().splitlines()]
    assert all("loss" in r for r in rows if r["kind"] == "step") and any(r["kind"] == "val" for r in rows)
    assert drawn_png(tiny_checkpoint.parent / "curves.png") == (440, 1210)  # 11 x 4 inches at 110 dpi


@pytest.mark.parametrize("precision", ["fp32", "bf16"])  # both, whichever the machine's default (auto) picks
def test_resume_after_a_kill_gives_the_uninterrupted_result(tiny_shards, tmp_path, monkeypatch, precision):
    import pipelines.train as tr
    import pipelines.training.precision

    # emulated where not: same results
    monkeypatch.setattr(pipelines.training.precision, "fast_bf16", lambda device: True)
    mc = small_model()
    full = TrainConfig(shards=str(tiny_shards), out=str(tmp_path / "full"), epochs=3, warmup_epochs=1, progress=False,
                       precision=precision)
    run(full, mc)
    real = tr.end_epoch

    def killed_after_second_epoch(r, epoch, rec):
        real(r, epoch, rec)
        if epoch == 1:
            raise KeyboardInterrupt

    monkeypatch.setattr(tr, "end_epoch", killed_after_second_epoch)
    part = TrainConfig(**{**full.__dict__, "out": str(tmp_path / "part")})
    with pytest.raises(KeyboardInterrupt):
        run(part, mc)
    assert load(tmp_path / "part" / "last.pt")["epoch"] == 1
    monkeypatch.setattr(tr, "end_epoch", real)
    run(TrainConfig(**{**part.__dict__, "resume": True}), mc)
    a, b = load(tmp_path / "full" / "last.pt"), load(tmp_path / "part" / "last.pt")
    assert b["epoch"] == 2 and all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])
    steps = [json.loads(x) for x in (tmp_path / "part" / "log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in steps if r["kind"] == "step"] == [1, 2, 3]


def test_kill_mid_epoch_then_resume_leaves_the_log_of_an_uninterrupted_run(sample_shards, tmp_path, monkeypatch):
    import pytest

    import oar_model

    mc = small_model()  # 40 train sub-graphs: 5 steps/epoch
    full = TrainConfig(shards=str(sample_shards), out=str(tmp_path / "full"), epochs=3, warmup_epochs=1,
                       progress=False)
    run(full, mc)
    real, calls = oar_model.compute_loss, []

    def dies_at_step_8(*a):  # epoch 1, third batch
        calls.append(1)
        if len(calls) == 8:
            raise KeyboardInterrupt
        return real(*a)

    monkeypatch.setattr(oar_model, "compute_loss", dies_at_step_8)
    part = TrainConfig(**{**full.__dict__, "out": str(tmp_path / "part")})
    with pytest.raises(KeyboardInterrupt):
        run(part, mc)
    monkeypatch.setattr(oar_model, "compute_loss", real)
    run(TrainConfig(**{**part.__dict__, "resume": True}), mc)

    def records(run_dir):
        rows = [json.loads(x) for x in (run_dir / "log.jsonl").read_text().splitlines()]
        return [{k: v for k, v in r.items() if k not in ("data_wait_share", "items_per_s", "seconds")} for r in rows]

    a, b = records(tmp_path / "full"), records(tmp_path / "part")
    assert [r["step"] for r in b if r["kind"] == "step"] == list(range(1, 16))
    assert a == b  # same losses, metrics and learning rates, line for line
    # The logged lr is the one the step used: warm-up of 5 steps starts at 1/5 of the base rate.
    assert [r["lr"] for r in a if r["kind"] == "step"][:2] == [1e-3 * lr_factor(s, 5, 3, 1) for s in (0, 1)] \
        == [2e-4, 4e-4]


def test_model_config_must_match_the_shards_vocabulary(tiny_shards, tmp_path):
    import pytest

    cfg = TrainConfig(shards=str(tiny_shards), out=str(tmp_path / "run"), epochs=1, progress=False)
    with pytest.raises(ValueError, match=r"160 classes, 26 predicates and directional columns \(1, 2, 3, 4\); "
                                         r"expected the model's 160, 26 and \(0, 1, 2, 3\)"):
        run(cfg, ModelConfig(dep_columns=(0, 1, 2, 3)))


def test_a_file_that_is_not_a_checkpoint_is_named(tmp_path):
    import pytest

    from pipelines.common.errors import CheckpointError

    bad = tmp_path / "notes.pt"
    bad.write_text("garbage\n")
    with pytest.raises(CheckpointError, match=r"notes.pt: unreadable .*expected a .pt file written by `oar train`"):
        load(bad)
    torch.save({"weights": 1}, tmp_path / "other.pt")
    expected = r"other.pt: contents \['weights'\]: expected a checkpoint of `oar train`"
    with pytest.raises(CheckpointError, match=expected):
        load(tmp_path / "other.pt")


def test_cardinal4_shows_every_item_in_all_four_frames_per_epoch(tiny_shards, tmp_path):
    mc = small_model()
    steps = {}
    for aug in ("none", "cardinal", "cardinal4"):
        cfg = TrainConfig(shards=str(tiny_shards), out=str(tmp_path / aug), epochs=1, warmup_epochs=0, batch_size=1,
                          augment=aug, progress=False)
        run(cfg, mc)
        log = [json.loads(x) for x in (tmp_path / aug / "log.jsonl").read_text().splitlines()]
        steps[aug] = sum(r["kind"] == "step" for r in log)
    assert steps == {"none": 1, "cardinal": 1, "cardinal4": 4}  # the tiny set has one train sub-graph


def test_model_config_is_derived_from_the_shards_manifest(tiny_shards):
    from pipelines.training.config import model_config

    cfg = model_config(tiny_shards, encoder="pointnet", shared_relation_gnn=True)
    assert (cfg.n_classes, cfg.n_predicates, cfg.dep_columns, cfg.n_points) == (160, 26, (1, 2, 3, 4), 128)
    assert cfg.encoder == "pointnet" and cfg.shared_relation_gnn


def test_oar_train_reads_the_manifest_once_and_builds_the_model_config_from_it(tiny_shards, tmp_path,
                                                                                manifest_reads):
    from click.testing import CliRunner

    from cli import main

    out = tmp_path / "run"
    result = CliRunner().invoke(main, ["train", "--shards", str(tiny_shards), "--out", str(out), "--epochs", "1",
                                       "--max-steps-per-epoch", "1", "--encoder", "pointnet"])
    assert result.exit_code == 0, result.output
    assert len(manifest_reads) == 1, manifest_reads
    cfg = ModelConfig.from_dict(load(out / "last.pt")["model_cfg"])
    assert (cfg.n_classes, cfg.n_predicates, cfg.n_points, cfg.encoder) == (160, 26, 128, "pointnet")


def test_curves_are_redrawn_at_most_every_few_seconds_and_after_the_last_epoch(tiny_shards, tmp_path, monkeypatch):
    import pipelines.train as tr

    mc = small_model()
    drawn = []
    real = tr.plot_curves
    monkeypatch.setattr(tr, "plot_curves", lambda log, png: (drawn.append(png), real(log, png)))
    for every, folder in ((1e9, "rare"), (0.0, "each")):
        monkeypatch.setattr(tr, "CURVES_EVERY_S", every)
        drawn.clear()
        run(TrainConfig(shards=str(tiny_shards), out=str(tmp_path / folder), epochs=3, warmup_epochs=1,
                        progress=False), mc)
        assert len(drawn) == (2 if every else 3), folder  # rare: the first epoch and the last
    assert (tmp_path / "rare" / "curves.png").read_bytes() == (tmp_path / "each" / "curves.png").read_bytes()
