"""The plan's exact-turning rows and its converged, step-matched scale: frame-average rows that evaluate another
row's checkpoints, the lifted rows, equal optimiser steps, the convergence rule, and the published small scale
still recognised."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

import pipelines.experiment as ex
from oar_data.vocab import bundled_vocabulary
from pipelines.experiment.plan import load_plan
from pipelines.experiment.runs import plan_runs
from pipelines.experiment.schedule import converged

PUBLISHED = Path(__file__).resolve().parents[2] / "docs" / "results" / "experiment.json"


def specs(scale: str, rows: list[str], seeds=(0,)):
    plan = load_plan("paper")
    return plan_runs(plan, plan.scales[scale], [(plan.rows[r], seeds) for r in rows], bundled_vocabulary(), 128,
                     "data")


def test_the_published_small_scale_keeps_its_run_identities():
    """Today's plan gives every published run the hash it was published with: --restore skips them all."""
    rec = json.loads(PUBLISHED.read_text())
    plan = load_plan("paper")
    rows = [(plan.rows[r], tuple(s)) for r, s in rec["rows"].items()]
    got = plan_runs(plan, plan.scales[rec["scale"]], rows, bundled_vocabulary(), rec["shards"]["points"],
                    rec["shards"]["fingerprint"])
    assert {s.key: s.hash for s in got} == rec["runs"]


def test_a_frame_average_row_evaluates_its_source_run_after_it():
    runs = {s.key: s for s in specs("small", ["oar_fa"])}
    assert list(runs) == ["oar/seed0", "oar_fa/seed0"]
    source, fa = runs["oar/seed0"], runs["oar_fa/seed0"]
    assert source.source is None and fa.source == ("oar", source.hash)
    assert fa.evaluate == source.evaluate | {"frame_average": True} and fa.hash != source.hash
    assert "frame_average" not in source.evaluate  # the trained rows' hashes stay those from before the option


def test_the_medium_scale_gives_every_row_the_same_optimiser_steps():
    runs = {s.key: s for s in specs("medium", ["oar", "baseline_aug", "oar_lifted"])}
    assert runs["oar/seed0"].train["epochs"] == 24 and runs["baseline_aug/seed0"].train["epochs"] == 6
    assert runs["baseline_aug/seed0"].train["warmup_epochs"] == runs["oar/seed0"].train["warmup_epochs"] / 4
    for s in runs.values():
        assert s.train["epochs"] * s.views == 24 and s.evaluate["dense_step"] == 15
    assert runs["oar_lifted/seed0"].model["dep_head"] == "lifted"
    assert runs["oar/seed0"].evaluate["dense_step"] != specs("small", ["oar"])[0].evaluate["dense_step"]


@pytest.mark.parametrize("curve, want", [([10, 20, 30, 30.2], True), ([10, 20, 30, 31], False),
                                         ([10, 20, None, 25, 25.1, 25.2, 25.25, 25.29], True), ([1, 2, 3], None)])
def test_the_convergence_rule(curve, want):
    assert converged(curve) is want


@pytest.mark.slow  # the tiny_work fixture: a whole experiment folder
def test_a_frame_average_row_runs_on_a_finished_work_folder(tiny_work, tmp_path):
    work = tmp_path / "work"
    shutil.copytree(tiny_work[0], work)
    assert "baseline/seed0" in tiny_work[1]["ran"]
    res = ex.run(ex.ExperimentConfig(work=str(work), scale="tiny", threads=1, progress=False,
                                     only=("baseline_fa",)))
    assert res["ran"] == ["baseline_fa/seed0"] and res["skipped"] == ["baseline/seed0"]
    m = json.loads((work / "metrics" / "baseline_fa" / "seed0.json").read_text())
    src = json.loads((work / "metrics" / "baseline" / "seed0.json").read_text())
    assert m["train"]["evaluates"] == "baseline/seed0" and m["run_dir"] == src["run_dir"]
    assert m["model"]["frame_average"] is True
    for theta in ("90", "180", "270"):
        assert set(m["result"]["delta"][theta].values()) == {0.0}
    assert src["result"]["delta"]["90"] != m["result"]["delta"]["90"]
    summary = json.loads((work / "report" / "results" / "summary.json").read_text())["rows"]
    assert summary["baseline_fa"]["steps"] == summary["baseline"]["steps"] == src["train"]["steps"] > 0
    worst = summary["baseline_fa"]["cardinal"]["worst"]["predcls_R@50"]
    assert worst["value"] == summary["baseline_fa"]["frames"]["0"]["predcls_R@50"]
    assert set(summary["baseline_fa"]["dense"]["worst"]) >= {"cind_R@50"}
    assert summary["georule_hybrid"]["dense"] is None  # the plan gives it no sweep: the key is there, null


def test_a_second_benchmark_by_seed(tmp_path):
    cfg = ex.ExperimentConfig(work=str(tmp_path / "w"), scale="medium", benchmark_seed=11)
    from pipelines.experiment.config import command_line
    from pipelines.experiment.work import benchmark_spec

    assert benchmark_spec(load_plan("paper"), load_plan("paper").scales["medium"], cfg)["seed"] == 11
    assert "--benchmark-seed 11" in command_line(cfg)
    with pytest.raises(ValueError, match="benchmark_seed"):
        ex.ExperimentConfig(work="-", benchmark_seed=-1)


def test_only_the_medium_benchmark_holds_rule_labels(tmp_path):
    """The published scales' benchmarks are made as they were (no rule file: their shards, so their run identities,
    unchanged); the medium scale's has the rule's labels for its 15-degree sweep."""
    from pipelines.experiment.work import benchmark_spec, make_command

    plan = load_plan("paper")
    for name in ("tiny", "small", "full"):
        spec = benchmark_spec(plan, plan.scales[name], ex.ExperimentConfig(work="-", scale=name))
        assert "rule_labels" not in spec and make_command(plan, spec).endswith("--no-rule-labels")
    spec = benchmark_spec(plan, plan.scales["medium"], ex.ExperimentConfig(work="-", scale="medium"))
    assert spec["rule_labels"] is True and "--no-rule-labels" not in make_command(plan, spec)


def test_the_published_benchmarks_are_generator_1s_and_a_scale_may_name_another(tmp_path):
    """Generator 2 is make-samples' default; the plan's scales keep generator 1 (their published runs stand), and
    their benchmark specs, the keys of earlier work folders, do not change."""
    import tomllib

    from pipelines.experiment.plan import PlanError, _parse_scale
    from pipelines.experiment.work import benchmark_spec, make_command

    plan = load_plan("paper")
    for name, scale in plan.scales.items():
        spec = benchmark_spec(plan, scale, ex.ExperimentConfig(work="-", scale=name))
        assert scale.generator == 1 and "generator" not in spec and " --generator 1" in make_command(plan, spec)
    data = tomllib.loads(plan.path.read_text())
    data["scales"]["tiny"]["generator"] = 2
    scale = _parse_scale(plan.path, "tiny", data["scales"]["tiny"], plan.rows)
    spec = benchmark_spec(plan, scale, ex.ExperimentConfig(work="-", scale="tiny"))
    assert spec["generator"] == 2 and " --generator 2" in make_command(plan, spec)
    with pytest.raises(PlanError, match="generator = 5"):
        _parse_scale(plan.path, "tiny", data["scales"]["tiny"] | {"generator": 5}, plan.rows)


def test_make_samples_leaves_the_rule_file_out_when_asked(tmp_path):
    from oar_data.rule_labels import RULE_FILE
    from oar_samplegen import SampleConfig
    from pipelines.make_samples import run

    run(SampleConfig(out=str(tmp_path / "a"), scans=2, density=0.02, rule_labels=False, progress=False))
    run(SampleConfig(out=str(tmp_path / "b"), scans=2, density=0.02, progress=False))
    assert not (tmp_path / "a" / "3DSSG_subset" / RULE_FILE).exists()
    assert (tmp_path / "b" / "3DSSG_subset" / RULE_FILE).is_file()
    same = ["3DSSG_subset/relationships_train.json", "3RScan/3RScan.json"]
    assert all((tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes() for f in same)


def test_an_error_in_a_worker_process_reaches_the_parent_as_itself():
    import pickle

    from oar_data.errors import MissingFileError

    e = pickle.loads(pickle.dumps(MissingFileError("/x/best.pt", "checkpoint", "a .pt file")))
    assert type(e) is MissingFileError and str(e) == "/x/best.pt: checkpoint: expected a .pt file"


@pytest.mark.slow  # the tiny_work fixture: a whole experiment folder
def test_a_frame_average_row_trains_its_source_again_when_the_checkpoint_is_gone(tiny_work, tmp_path):
    """A work folder restored from a publication has metrics but no checkpoints: the source run is trained again,
    to the same result, and then evaluated."""
    work = tmp_path / "work"
    shutil.copytree(tiny_work[0], work)
    cfg = dict(work=str(work), scale="tiny", threads=1, progress=False)
    shutil.rmtree(work / "runs")
    res = ex.run(ex.ExperimentConfig(**cfg, only=("baseline_fa",)))
    assert res["ran"] == ["baseline_fa/seed0"] and (work / "metrics" / "baseline_fa" / "seed0.json").is_file()
    assert list((work / "runs" / "baseline").glob("seed0-*/best.pt"))


@pytest.mark.slow  # the tiny_work fixture: a whole experiment folder
def test_a_source_trained_again_to_another_checkpoint_is_measured_as_trained_too(tiny_work, tmp_path):
    """Where training again does not give the recorded run (another machine's float rounding), the frame-average row
    evaluates the new checkpoint, records the recorded score beside the new one, and the report shows the same
    checkpoints as trained in a row of their own: the row is compared with its own checkpoints."""
    work = tmp_path / "work"
    shutil.copytree(tiny_work[0], work)
    shutil.rmtree(work / "runs")
    path = work / "metrics" / "baseline" / "seed0.json"
    src = json.loads(path.read_text())
    src["train"]["best_sgcls_mR@50"] += 1.5  # as if recorded on another machine
    path.write_text(json.dumps(src))
    ex.run(ex.ExperimentConfig(work=str(work), scale="tiny", threads=1, progress=False, only=("baseline_fa",)))
    m = json.loads((work / "metrics" / "baseline_fa" / "seed0.json").read_text())
    assert m["train"]["recorded_best_sgcls_mR@50"] == src["train"]["best_sgcls_mR@50"]
    assert m["train"]["best_sgcls_mR@50"] == src["train"]["best_sgcls_mR@50"] - 1.5
    assert m["train"]["machine"] == src["train"]["machine"]  # what the rounding depends on, recorded with each run
    assert set(m["train"]["machine"]) == {"torch", "cpu_capability", "threads"}
    assert set(m["source_result"]["delta"]["90"].values()) != {0.0}  # as trained: the turn costs something
    assert set(m["result"]["delta"]["90"].values()) == {0.0}  # averaged: exact
    ex.report(str(work), str(tmp_path / "out"))
    rows = json.loads((tmp_path / "out" / "results" / "summary.json").read_text())["rows"]
    shown = rows["baseline_fa.as_trained"]["frames"]["90"]["predcls_R@50"]
    assert shown == pytest.approx(m["source_result"]["frames"]["90"]["predcls"]["R@50"])
    assert "`baseline_fa.as_trained`" in (tmp_path / "out" / "results.md").read_text()
    # Run again with the new checkpoint in the folder (as after a stopped experiment): still not the recorded run
    (work / "metrics" / "baseline_fa" / "seed0.json").unlink()
    ex.run(ex.ExperimentConfig(work=str(work), scale="tiny", threads=1, progress=False, only=("baseline_fa",)))
    again = json.loads((work / "metrics" / "baseline_fa" / "seed0.json").read_text())
    assert again["train"]["recorded_best_sgcls_mR@50"] == src["train"]["best_sgcls_mR@50"]
    assert again["source_result"] == m["source_result"] and again["result"] == m["result"]


def test_the_report_names_the_sweeps_step_and_labels_and_tables_the_rule_sweep_where_runs_have_it(tiny_work, tmp_path):
    md = (tiny_work[0] / "report" / "results.md").read_text()
    assert "## Dense sweep: observer-independent PredCls every 30°" in md and "no rule labels" in md
    work = tmp_path / "work"
    shutil.copytree(tiny_work[0], work)
    for path in (work / "metrics").glob("*/seed0.json"):  # as runs on a benchmark with rule labels record them
        m = json.loads(path.read_text())
        for angle in m["result"].get("dense", {}).values():
            angle |= {"rule_R@50": 50.0, "rule_dep_mR@50": 40.0}
        if path.parent.name == "oar":  # the first row recorded has no sweep: the sweep's rows speak for it
            del m["result"]["dense"]
        path.write_text(json.dumps(m))
    ex.report(str(work), str(tmp_path / "out"))
    md = (tmp_path / "out" / "results.md").read_text()
    assert "## Dense sweep: PredCls R@50 and directional mR@50 against the generator's rule labels" in md
    assert "every 30°" in md and "the generator's rule at each angle" in md
    assert "PredCls against the generator's rule labels at each angle" in (tmp_path / "out" / "results" /
                                                                            "tables.txt").read_text()


def test_the_report_shows_each_trainings_curve_and_whether_it_passed_the_rule(tiny_work, tmp_path):
    assert "## Training curves" not in (tiny_work[0] / "report" / "results.md").read_text()  # 2 epochs: no rule
    work = tmp_path / "work"
    shutil.copytree(tiny_work[0], work)
    curves = {"oar": [10, 20, None, 30, 30.1, 30.2, 30.25, 30.45], "baseline": [10, 20, 30, 31, 32, 33, 34, 36]}
    for row, curve in curves.items():
        path = work / "metrics" / row / "seed0.json"
        m = json.loads(path.read_text())
        m["train"]["val_sgcls_mR@50"] = curve
        path.write_text(json.dumps(m))
    ex.report(str(work), str(tmp_path / "out"))
    md = (tmp_path / "out" / "results.md").read_text()
    section = md.split("## Training curves")[1].split("## Rows")[0]
    assert "| oar | 8 | 1 of 1 | 0: +0.2 | 0: 8 |" in section  # 7 validated epochs: the last 1 against 6
    assert "| baseline | 8 | 0 of 1 | 0: +3.0 | 0: 8 |" in section
    assert "georule" not in section  # it evaluates the baseline's checkpoint: no training of its own
    assert (tmp_path / "out" / "results" / "curves.png").stat().st_size > 0
