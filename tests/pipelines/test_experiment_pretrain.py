"""The plan's pretraining rows: one `oar pretrain` per (benchmark, encoder, options) as its own step of the
experiment, shared by the rows and seeds that start from it, resumed when killed, part of their runs' identity;
10 % rows at equal fine-tuning steps; table 5 and the summary's keys."""
from __future__ import annotations

import dataclasses
import hashlib
import json

import pytest

import pipelines.experiment as ex
import pipelines.experiment.pretraining as pretraining
from oar_data.vocab import bundled_vocabulary
from pipelines.experiment.plan import PLANS, PlanError, load_plan
from pipelines.experiment.runs import plan_runs
from pipelines.training.checkpoint import load

ROWS = ["oar", "oar_pretrained", "oar_scratch_10", "oar_pretrained_10"]


def specs(plan, scale: str = "small", rows=ROWS, seeds=(0, 1)) -> dict:
    got = plan_runs(plan, plan.scales[scale], [(plan.rows[r], seeds) for r in rows], bundled_vocabulary(), 128,
                    "data")
    return {s.key: s for s in got}


def test_one_pretraining_is_shared_by_the_pretrained_rows_and_seeds():
    runs = specs(load_plan("paper"))
    shared = {s.pretrain.hash: s.pretrain for s in runs.values() if s.pretrain is not None}
    assert len(shared) == 1
    p = shared.popitem()[1]
    assert p.options["epochs"] == 10 and p.options["mask_ratio"] == 0.75 and p.options["seed"] == 0
    assert [k for k, s in runs.items() if s.pretrain] == ["oar_pretrained/seed0", "oar_pretrained/seed1",
                                                         "oar_pretrained_10/seed0", "oar_pretrained_10/seed1"]
    assert runs["oar_pretrained/seed0"].config["pretrain"] == p.options
    assert "pretrain" not in runs["oar/seed0"].config and "pretrain" not in runs["oar_scratch_10/seed0"].config
    # the pretrained row trains as oar does, from the pretraining
    pre, oar = runs["oar_pretrained/seed0"], runs["oar/seed0"]
    assert (pre.model, pre.train) == (oar.model, oar.train) and pre.hash != oar.hash


def test_the_10_percent_rows_make_the_same_fine_tuning_steps():
    """Both 10 % rows of a seed train on the same scans for the same epochs: equal steps; about those of a
    full-label run (10 times its epochs and warm-up, validated every 10 epochs: as many validations)."""
    runs = specs(load_plan("paper"))
    scratch, pre, full = runs["oar_scratch_10/seed0"], runs["oar_pretrained_10/seed0"], runs["oar/seed0"]
    assert scratch.train == pre.train and scratch.train["train_fraction"] == 0.1
    assert scratch.train["epochs"] == 10 * full.train["epochs"] == 40
    assert scratch.train["warmup_epochs"] == pytest.approx(10 * full.train["warmup_epochs"])
    assert scratch.train["val_every"] == 10 and full.train["val_every"] == 1
    assert scratch.model == full.model and scratch.hash != pre.hash


def test_the_pretraining_options_are_part_of_the_fine_tuning_identity():
    plan = load_plan("paper")
    before = specs(plan)
    rows = dict(plan.rows)
    rows["oar_pretrained"] = dataclasses.replace(rows["oar_pretrained"], pretrain={"mask_ratio": 0.5, "seed": 0})
    masked = specs(dataclasses.replace(plan, rows=rows))
    assert masked["oar_pretrained/seed0"].hash != before["oar_pretrained/seed0"].hash
    assert masked["oar_pretrained/seed0"].pretrain.hash != masked["oar_pretrained_10/seed0"].pretrain.hash
    assert masked["oar_pretrained_10/seed0"].hash == before["oar_pretrained_10/seed0"].hash
    scales = dict(plan.scales)
    scales["small"] = dataclasses.replace(scales["small"], pretrain_epochs=5)
    longer = specs(dataclasses.replace(plan, scales=scales))
    assert longer["oar_pretrained/seed0"].pretrain.options["epochs"] == 5
    for key, s in longer.items():
        assert (s.hash == before[key].hash) == (s.pretrain is None)


def specs_of(work) -> list:
    """The runs of the pretrained rows in a tiny work folder, hashed on its shards."""
    from oar_data.manifest import read_manifest
    from pipelines.experiment.runs import manifest_vocabulary, shards_fingerprint

    manifest, plan = read_manifest(work / "shards"), load_plan("paper")
    return plan_runs(plan, plan.scales["tiny"], [(plan.rows["oar_pretrained"], (0,))], manifest_vocabulary(manifest),
                     manifest["config"]["points"], shards_fingerprint(manifest))


def write_plan(tmp_path, text: str) -> str:
    path = tmp_path / "bad.toml"
    path.write_text((PLANS / "paper.toml").read_text() + text)
    return str(path)


@pytest.mark.parametrize("extra, item", [
    ('[rows.x]\ntables = [5]\npretrain = { masks = 1 }\n', "rows.x.pretrain.masks: expected one of"),
    ('[rows.x]\ntables = [5]\npretrain = { mask_ratio = 1.5 }\n', "rows.x: expected valid switches"),
    ('[rows.x]\ntables = [5]\nmodel = { encoder = "pointnet" }\npretrain = { seed = 0 }\n',
     "rows.x.pretrain: expected a row that trains FSOE"),
    ('[rows.x]\ntables = [5]\ntrain = { train_fraction = 0 }\n', "rows.x: expected valid switches"),
])
def test_a_bad_pretraining_row_is_named_with_its_key(tmp_path, extra, item):
    with pytest.raises(PlanError, match=r"bad\.toml: " + item):
        load_plan(write_plan(tmp_path, extra))


@pytest.mark.slow  # a tiny-scale experiment: a pretraining (killed once) and two fine-tunings, then a rerun
def test_the_tiny_scale_pretrains_once_for_two_rows_resumes_a_kill_and_skips_it_when_done(tmp_path, monkeypatch):
    import pipelines.pretrain as pretrain_stage

    work = tmp_path / "work"
    cfg = ex.ExperimentConfig(work=str(work), scale="tiny", threads=1, progress=False,
                              only=("oar_pretrained", "oar_pretrained_10"))

    def killed_after_first_epoch(*a, **k):  # _run calls it right after writing last.pt
        raise KeyboardInterrupt("killed after epoch 1")
    monkeypatch.setattr(pretrain_stage, "plot_curves", killed_after_first_epoch)
    with pytest.raises(KeyboardInterrupt):
        ex.run(cfg)
    monkeypatch.undo()
    folders = list((work / "pretrain").iterdir())
    assert len(folders) == 1 and (folders[0] / "last.pt").is_file() and not list(work.glob("metrics/*/*.json"))

    res = ex.run(cfg)
    assert res["ran"] == ["oar_pretrained/seed0", "oar_pretrained_10/seed0"]
    records = list((work / "pretrain").glob("*.json"))
    assert len(records) == 1
    rec = json.loads(records[0].read_text())
    assert rec["resumed"] is True and rec["options"]["epochs"] == 2 and len(rec["probe_acc"]) == 2
    assert rec["wall_s"] > 0 and rec["epoch_seconds"] > 0 and rec["objects"] > 0
    encoder = work / rec["run_dir"] / "encoder.pt"
    sha = hashlib.sha256(encoder.read_bytes()).hexdigest()
    for row in ("oar_pretrained", "oar_pretrained_10"):
        m = json.loads((work / "metrics" / row / "seed0.json").read_text())
        assert m["train"]["pretrain"]["hash"] == rec["hash"] and m["config"]["pretrain"] == rec["options"]
        assert load(work / m["run_dir"] / "best.pt")["init"]["sha256"] == sha
    ten = json.loads((work / "metrics" / "oar_pretrained_10" / "seed0.json").read_text())["train"]
    assert ten["epochs"] == 20 and sum(v is not None for v in ten["val_sgcls_mR@50"]) == 2

    summary = json.loads((work / "report" / "results" / "summary.json").read_text())["rows"]
    assert summary["oar_pretrained"]["pretrain"]["key"] == summary["oar_pretrained_10"]["pretrain"]["key"]
    assert summary["oar_pretrained_10"]["train_fraction"] == 0.1 and "train_fraction" not in summary["oar_pretrained"]
    for row in summary.values():
        for f in row["frames"].values():
            assert 0 <= f["object_R@1"] <= 100 and 0 <= f["sgcls_R@50"] <= 100
    md = (work / "report" / "results.md").read_text()
    assert "## Table 5 (not in the paper)" in md and "On the generated benchmark" in md
    assert f"`{rec['key']}` (`oar_pretrained`, `oar_pretrained_10`): 2 epochs of `oar pretrain`" in md
    assert "Table 5: pretraining and label scarcity" in (work / "report" / "results" / "tables.txt").read_text()

    def no_pretraining(*a, **k):
        raise AssertionError("a finished pretraining was run again")
    monkeypatch.setattr(pretrain_stage, "run", no_pretraining)
    again = ex.run(dataclasses.replace(cfg, seeds=(0, 1), only=("oar_pretrained",)))
    assert again["ran"] == ["oar_pretrained/seed1"] and again["skipped"] == ["oar_pretrained/seed0"]
    m = json.loads((work / "metrics" / "oar_pretrained" / "seed1.json").read_text())
    assert m["train"]["pretrain"] == {k: rec[k] for k in rec if k != "run_dir"}
    assert pretraining.finished(work, next(s for s in specs_of(work) if s.pretrain).pretrain) == rec


def test_table5_gives_the_range_of_steps_where_the_seeds_subsets_differ():
    from pipelines.experiment.report import pretraining_lead

    def run(steps, fraction=0.1):
        return {"config": {"train": {"train_fraction": fraction}}, "train": {"steps": steps}}

    assert pretraining_lead([run(3120), run(2880), run(3000)], {}) == ["", "10 %", "2880–3120"]
    assert pretraining_lead([run(3048, 1.0), run(3048, 1.0)], {}) == ["", "100 %", "3048"]
    assert pretraining_lead([run(3048, 1.0), run(2880)], {}) == ["", "–", "2880–3048"]
