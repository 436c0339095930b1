import json

import torch

from oar_model import ModelConfig
from pipelines.checkpoint import load, lr_factor
from pipelines.train import TrainConfig, run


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
    assert (tiny_checkpoint.parent / "curves.png").stat().st_size > 1000


def test_resume_after_a_kill_gives_the_uninterrupted_result(tiny_shards, tmp_path, monkeypatch):
    import pytest

    import pipelines.train as tr

    mc = ModelConfig(hidden=32, gnn_heads=4, fsoe_dim=32, fsoe_heads=2)
    full = TrainConfig(shards=str(tiny_shards), out=str(tmp_path / "full"), epochs=3, warmup_epochs=1, progress=False)
    run(full, mc)
    real, calls = tr.plot_curves, []

    def killed_after_second_epoch(*a):
        calls.append(1)
        real(*a)
        if len(calls) == 2:
            raise KeyboardInterrupt

    monkeypatch.setattr(tr, "plot_curves", killed_after_second_epoch)
    part = TrainConfig(**{**full.__dict__, "out": str(tmp_path / "part")})
    with pytest.raises(KeyboardInterrupt):
        run(part, mc)
    assert load(tmp_path / "part" / "last.pt")["epoch"] == 1
    monkeypatch.setattr(tr, "plot_curves", real)
    run(TrainConfig(**{**part.__dict__, "resume": True}), mc)
    a, b = load(tmp_path / "full" / "last.pt"), load(tmp_path / "part" / "last.pt")
    assert b["epoch"] == 2 and all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])
    steps = [json.loads(x) for x in (tmp_path / "part" / "log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in steps if r["kind"] == "step"] == [1, 2, 3]
