"""`oar train --precision bf16`: the training forward under bfloat16 autocast, refused where bf16 is not fast;
fp32 runs from before the option existed keep resuming and keep their identity; the default, auto, resolves to one
of the two and a run records which; --paper-schedule pins the paper's setting."""
import json

import pytest
import torch
from tiny_dataset import small_model

import pipelines.training.precision as precision
from pipelines.common.errors import CheckpointError
from pipelines.train import TrainConfig, run
from pipelines.training.checkpoint import load, save
from pipelines.training.run_folder import check_run_folder, identity_key, recorded

SMALL = small_model()
CPU = torch.device("cpu")


def test_unknown_or_slow_precision_is_refused(monkeypatch):
    with pytest.raises(ValueError, match="expected one of"):
        precision.check_precision("fp16", CPU)
    with pytest.raises(ValueError, match="precision = 'half'"):
        TrainConfig(shards="s", out="o", precision="half")
    monkeypatch.setattr(precision, "fast_bf16", lambda device: False)
    with pytest.raises(ValueError, match="--precision bf16: cpu has no bf16 arithmetic in hardware"):
        precision.check_precision("bf16", CPU)
    precision.check_precision("fp32", CPU)  # fp32 runs anywhere


def test_bf16_runs_the_forward_in_bfloat16_and_the_loss_gets_float32():
    layer = torch.nn.Linear(4, 3)
    x = torch.randn(2, 4)
    with precision.forward_context("fp32", CPU):
        assert layer(x).dtype == torch.float32
    with precision.forward_context("bf16", CPU):
        out = {"rel_logits": layer(x), "edge_index": torch.zeros(2, 1, dtype=torch.int64)}
    assert out["rel_logits"].dtype == torch.bfloat16
    back = precision.as_float(out)
    assert back["rel_logits"].dtype == torch.float32 and back["edge_index"].dtype == torch.int64
    assert torch.equal(back["rel_logits"], out["rel_logits"].float())


def _first_losses(folder) -> list[float]:
    rows = [json.loads(x) for x in (folder / "log.jsonl").read_text().splitlines()]
    return [r["loss"] for r in rows if r["kind"] == "step"]


def test_training_in_bf16_is_recorded_deterministic_and_near_fp32(tiny_shards, tmp_path, monkeypatch):
    import oar_model

    # On a CPU without bf16 hardware torch emulates it: the same results, slower. Allowed here so that the path
    # runs on every machine (the refusal itself is tested above).
    monkeypatch.setattr(precision, "fast_bf16", lambda device: True)
    real, dtypes = oar_model.compute_loss, []

    def loss_of(out, batch, cfg):
        dtypes.append(out["rel_logits"].dtype)
        return real(out, batch, cfg)

    monkeypatch.setattr(oar_model, "compute_loss", loss_of)
    base = TrainConfig(shards=str(tiny_shards), out=str(tmp_path / "fp32"), epochs=1, warmup_epochs=1,
                       progress=False, device="cpu", precision="fp32")
    half = TrainConfig(**{**base.__dict__, "out": str(tmp_path / "bf16"), "precision": "bf16"})
    run(base, SMALL)
    run(half, SMALL)
    run(TrainConfig(**{**half.__dict__, "out": str(tmp_path / "bf16-again")}), SMALL)
    assert set(dtypes) == {torch.float32}  # the losses get float32 outputs in both precisions
    ck = load(tmp_path / "bf16" / "last.pt")
    again = load(tmp_path / "bf16-again" / "last.pt")
    assert all(torch.equal(ck["model"][k], again["model"][k]) for k in ck["model"])  # deterministic, like fp32
    assert ck["train_cfg"]["precision"] == "bf16"
    a, b = _first_losses(tmp_path / "fp32"), _first_losses(tmp_path / "bf16")
    assert len(a) == len(b) and all(torch.isfinite(torch.tensor(b)))
    assert a[0] != b[0]  # autocast was on: the same weights and batch give another rounding
    assert abs(a[0] - b[0]) < 0.05 * abs(a[0])  # ... and nearly the same loss
    manifest = json.loads((tiny_shards / "manifest.json").read_text())
    with pytest.raises(CheckpointError, match="precision: 'bf16' in the checkpoint, 'fp32' now"):
        check_run_folder(TrainConfig(**{**half.__dict__, "resume": True, "precision": "fp32"}), SMALL, manifest)


def test_a_checkpoint_from_before_the_option_resumes_as_fp32_and_keeps_its_identity(tiny_shards, tmp_path):
    cfg = TrainConfig(shards=str(tiny_shards), out=str(tmp_path / "run"), epochs=1, warmup_epochs=1, progress=False,
                      precision="fp32")
    run(cfg, SMALL)
    last = tmp_path / "run" / "last.pt"
    ck = load(last)
    old = dict(ck, train_cfg={k: v for k, v in ck["train_cfg"].items() if k != "precision"})
    save(last, old)
    again = TrainConfig(**{**cfg.__dict__, "resume": True})
    manifest = json.loads((tiny_shards / "manifest.json").read_text())
    assert check_run_folder(again, SMALL, manifest)["epoch"] == 0
    with pytest.raises(CheckpointError, match="precision: 'fp32' in the checkpoint, 'bf16' now"):
        check_run_folder(TrainConfig(**{**again.__dict__, "precision": "bf16"}), SMALL, manifest)
    assert identity_key(old) == identity_key(ck)
    assert identity_key(dict(ck, train_cfg=ck["train_cfg"] | {"precision": "bf16"})) != identity_key(ck)
    assert "precision" not in recorded("train", ck["train_cfg"])
    assert recorded("train", {"precision": "bf16"}) == {"precision": "bf16"}


def test_an_experiment_trains_every_run_at_its_precision_and_a_work_folder_holds_one(tmp_path):
    import pipelines.experiment as ex
    from oar_data.vocab import bundled_vocabulary
    from pipelines.experiment.config import command_line
    from pipelines.experiment.plan import load_plan
    from pipelines.experiment.runs import plan_runs
    from pipelines.experiment.work import benchmark_spec, check_work

    plan = load_plan("paper")
    scale = plan.scales["small"]

    def spec(prec):
        return plan_runs(plan, scale, [(plan.rows["oar"], (0,))], bundled_vocabulary(), 128, "d", prec)[0]

    fp32, bf16 = spec("fp32"), spec("bf16")
    assert "precision" not in fp32.train  # fp32 hashes are those from before the option
    assert bf16.train["precision"] == "bf16" and bf16.hash != fp32.hash
    cfg = ex.ExperimentConfig(work=str(tmp_path), precision="bf16")
    assert command_line(cfg).endswith("--precision bf16")
    bench = benchmark_spec(plan, scale, cfg)
    recorded = {"plan": plan.name, "scale": "small", "benchmark": bench}  # an fp32 folder: no "precision" key
    with pytest.raises(ValueError, match="precision 'fp32'; expected 'bf16'"):
        check_work(tmp_path, recorded, plan, cfg, bench)
    check_work(tmp_path, recorded | {"precision": "bf16"}, plan, cfg, bench)
    with pytest.raises(ValueError, match="precision = 'fp16'"):
        ex.ExperimentConfig(work=str(tmp_path), precision="fp16")


def test_bf16_without_the_hardware_is_refused_before_anything_is_written(tiny_shards, tmp_path, monkeypatch):
    import pipelines.experiment as ex

    monkeypatch.setattr(precision, "fast_bf16", lambda device: False)
    with pytest.raises(ValueError, match="no bf16 arithmetic in hardware"):
        run(TrainConfig(shards=str(tiny_shards), out=str(tmp_path / "run"), precision="bf16", progress=False), SMALL)
    with pytest.raises(ValueError, match="no bf16 arithmetic in hardware"):
        ex.run(ex.ExperimentConfig(work=str(tmp_path / "work"), scale="tiny", precision="bf16", progress=False))
    assert sorted(tmp_path.iterdir()) == []


def test_a_bf16_checkpoint_is_labelled_in_evaluate_groups():
    from pipelines.evaluate import model_label

    assert model_label({}, {"precision": "bf16", "augment": "cardinal"}) == "OAR (aug) bf16"
    assert model_label({}, {}) == model_label({}, {"precision": "fp32"}) == "OAR"


def test_auto_is_bf16_on_a_cpu_with_it_in_hardware_and_fp32_elsewhere(monkeypatch):
    monkeypatch.setattr(precision, "fast_bf16", lambda device: True)
    assert precision.resolve_precision("auto", CPU) == "bf16"
    assert precision.resolve_precision("auto", torch.device("cuda")) == "fp32"  # a CPU default: GPUs not measured
    assert precision.resolve_precision("auto", CPU, resumed="fp32") == "fp32"  # a run continues as it began
    assert precision.resolve_precision("fp32", CPU) == "fp32"
    monkeypatch.setattr(precision, "fast_bf16", lambda device: False)
    assert precision.resolve_precision("auto", CPU) == "fp32"
    assert TrainConfig(shards="s", out="o").precision == "auto"


def test_a_default_run_records_what_auto_resolved_to_and_resumes_as_it_began(tiny_shards, tmp_path, monkeypatch):
    monkeypatch.setattr(precision, "fast_bf16", lambda device: False)
    cfg = TrainConfig(shards=str(tiny_shards), out=str(tmp_path / "run"), epochs=2, warmup_epochs=1, progress=False,
                      max_steps_per_epoch=2)
    first = run(TrainConfig(**{**cfg.__dict__, "epochs": 1, "out": str(tmp_path / "one")}), SMALL)
    assert load(tmp_path / "one" / "last.pt")["train_cfg"]["precision"] == "fp32"  # never "auto"
    # A run begun where auto meant fp32 resumes as fp32 where auto would mean bf16 ...
    ck = load(tmp_path / "one" / "last.pt")
    save(tmp_path / "one" / "last.pt", dict(ck, train_cfg=ck["train_cfg"] | {"epochs": 2}))
    monkeypatch.setattr(precision, "fast_bf16", lambda device: True)
    res = run(TrainConfig(**{**cfg.__dict__, "out": str(tmp_path / "one"), "resume": True}), SMALL)
    assert load(tmp_path / "one" / "last.pt")["train_cfg"]["precision"] == "fp32"
    assert res["steps"] == 2 * first["steps"]  # its second epoch ran
    # ... and a bf16 run resumed with auto where bf16 is not fast is refused, naming the run's precision.
    run(TrainConfig(**{**cfg.__dict__, "epochs": 1, "out": str(tmp_path / "half")}), SMALL)
    assert load(tmp_path / "half" / "last.pt")["train_cfg"]["precision"] == "bf16"
    monkeypatch.setattr(precision, "fast_bf16", lambda device: False)
    with pytest.raises(ValueError, match="the run being resumed trained in bf16, and cpu has no bf16 arithmetic"):
        run(TrainConfig(**{**cfg.__dict__, "epochs": 1, "out": str(tmp_path / "half"), "resume": True}), SMALL)


def test_paper_schedule_pins_the_papers_setting_and_refuses_an_option_of_it_given_otherwise(monkeypatch, tmp_path):
    from click.testing import CliRunner

    import pipelines.train as train
    from cli import main
    from pipelines.training.lr_schedule import DEFAULT_CHANGES, PAPER_SCHEDULE

    # the defaults are the paper's, but for the precision and the changes the sim-to-real runs measured
    assert {k: getattr(TrainConfig(shards="s", out="o"), k) for k in PAPER_SCHEDULE} == \
        PAPER_SCHEDULE | {"precision": "auto"} | DEFAULT_CHANGES
    seen = []
    monkeypatch.setattr(train, "run", lambda cfg, model_cfg: seen.append(cfg) or
                        {"rank": 1, "out": cfg.out, "best_sgcls_mR@50": 0.0})
    shards = tmp_path / "shards"
    shards.mkdir()
    args = ["train", "--shards", str(shards), "--out", str(tmp_path / "run")]
    for extra in ([], ["--lr", "0.0001", "--precision", "fp32"]):  # the paper's own values may be given too
        result = CliRunner().invoke(main, args + ["--paper-schedule", *extra])
        assert result.exit_code == 0, result.output
        assert {k: getattr(seen[-1], k) for k in PAPER_SCHEDULE} == PAPER_SCHEDULE
    for flag, value in (("--lr", "0.001"), ("--precision", "bf16"), ("--warmup-steps", "10"), ("--epochs", "4")):
        result = CliRunner().invoke(main, args + ["--paper-schedule", flag, value])
        assert result.exit_code != 0 and f"--paper-schedule sets {flag} " in result.output, result.output
        assert f"got {flag} {value}" in result.output
    CliRunner().invoke(main, args + ["--lr", "0.001"])  # without it, the options are the user's
    assert seen[-1].lr == 0.001 and seen[-1].precision == "auto" and len(seen) == 3


def test_an_experiment_run_is_told_its_precision_where_the_default_would_differ(tmp_path, monkeypatch):
    import pipelines.train as train
    from oar_data.vocab import bundled_vocabulary
    from pipelines.experiment import schedule
    from pipelines.experiment.plan import load_plan
    from pipelines.experiment.runs import plan_runs

    plan = load_plan("paper")
    told = []

    def stop(cfg, model_cfg):
        told.append(cfg.precision)
        raise RuntimeError("stop")

    monkeypatch.setattr(train, "run", stop)
    for prec in ("fp32", "bf16"):
        spec = plan_runs(plan, plan.scales["small"], [(plan.rows["oar"], (0,))], bundled_vocabulary(), 128, "d",
                         prec)[0]
        with pytest.raises(RuntimeError, match="stop"):
            schedule._training(tmp_path, spec, 1, False)
    assert told == ["fp32", "bf16"]  # never TrainConfig's default, auto, which differs between machines
