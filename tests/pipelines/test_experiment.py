"""`oar experiment`: the plan, the tiny scale end to end, resumability (skip finished, resume killed), the report."""
from __future__ import annotations

import errno
import json
import shutil
from pathlib import Path

import pytest
from pictures import drawn_png

import pipelines.experiment as ex
import pipelines.experiment.schedule as schedule
from oar_data.errors import DiskFullError, JSONFormatError
from pipelines.experiment.estimates import Progress, predicted_seconds
from pipelines.experiment.plan import PLANS, PlanError, load_plan, row_seeds
from pipelines.experiment.publish import portable
from pipelines.experiment.report import READING
from pipelines.experiment.runs import plan_runs
from pipelines.experiment.work import read_record
from pipelines.training.run_folder import prepare_run_folder

SUMMARY_FRAME_KEYS = {"predcls_R@50", "predcls_R@50_std", "dep_mR@50", "ind_mR@50", "sgcls_mR@50", "object_R@1",
                      "sgcls_R@50"}


def tiny(work, **kw) -> ex.ExperimentConfig:
    return ex.ExperimentConfig(work=str(work), scale="tiny", threads=1, progress=False, **kw)


# ----------------------------------------------------------------------------------------------- end to end
@pytest.mark.slow  # the tiny_work fixture: a whole experiment folder
def test_tiny_scale_writes_every_table_the_summary_and_the_metrics_files(tiny_work):
    work, res = tiny_work
    assert res["runs"] == ["oar/seed0", "baseline/seed0"] and res["ran"] == res["runs"] and res["skipped"] == []
    assert res["report"]["rows"] == ["oar", "baseline", "georule_hybrid"] and res["report"]["missing"] == []
    out = work / "report"
    md = (out / "results.md").read_text()
    tables = (out / "results" / "tables.txt").read_text()
    for n in (1, 2, 3, 4):
        assert f"## Table {n}:" in md and f"Table {n}:" in tables
        height, width = drawn_png(out / "results" / f"table{n}.png")
        assert f"results/table{n}.png" in md and height == 440 + 22 * (n != 3) and width >= 880
    assert "Dense sweep" in tables and drawn_png(out / "results" / "dense.png") == (440, 1320)
    assert "oar experiment --work" in md and "--scale tiny" in md and "the paper (OAR, ICCV 2025)" in md
    assert "↳ the paper (OAR, ICCV 2025): VL-SAT" in md and "FSOE + Spec. + OAGE (Ours)" in md
    summary = json.loads((out / "results" / "summary.json").read_text())
    assert set(summary) == {"scale", "rows"} and summary["scale"] == "tiny"
    assert list(summary["rows"]) == ["oar", "baseline", "georule_hybrid"]
    for row in summary["rows"].values():
        assert {"seeds", "epochs", "steps", "frames", "cardinal"} <= set(row) <= {"seeds", "epochs", "steps", "frames",
                                                                               "cardinal", "dense"}
        assert row["seeds"] == [0] and row["epochs"] == 2
        assert list(row["frames"]) == ["0", "90", "180", "270"]
        for f in row["frames"].values():
            assert set(f) == SUMMARY_FRAME_KEYS and f["predcls_R@50_std"] is None  # one seed: no std
            assert all(isinstance(f[k], float) and 0 <= f[k] <= 100 for k in SUMMARY_FRAME_KEYS - {"predcls_R@50_std"})
    m = json.loads((work / "metrics" / "baseline" / "seed0.json").read_text())
    assert m["config_hash"] == read_record(work)["runs"]["baseline/seed0"] and m["georule"] is not None
    assert m["model"]["encoder"] == "pointnet" and list(m["result"]["dense"]) == [str(a) for a in range(0, 360, 30)]
    assert summary["rows"]["georule_hybrid"]["frames"]["90"]["dep_mR@50"] == m["georule"]["frames"]["90"]["dep_mR@50"]
    oar_frames = json.loads((work / "metrics" / "oar" / "seed0.json").read_text())["result"]["frames"]
    assert summary["rows"]["oar"]["frames"]["0"]["predcls_R@50"] == oar_frames["0"]["predcls"]["R@50"]
    assert summary["rows"]["oar"]["frames"]["90"]["object_R@1"] == oar_frames["90"]["object"]["R@1"]
    assert summary["rows"]["baseline"]["frames"]["0"]["sgcls_R@50"] == m["result"]["frames"]["0"]["sgcls"]["R@50"]
    assert sorted(p.name for p in (out / "results" / "runs").iterdir()) == ["baseline-seed0.json", "oar-seed0.json"]
    assert not list(work.rglob("*.tmp"))


@pytest.mark.slow  # the tiny_work fixture: a whole experiment folder
def test_a_second_invocation_skips_the_finished_runs(tiny_work, monkeypatch, capsys):
    work, _ = tiny_work
    before = {p: p.read_bytes() for p in (work / "metrics").rglob("*.json")}

    def no_training(*a, **k):
        raise AssertionError("a finished run was run again")
    monkeypatch.setattr(schedule, "execute", no_training)
    res = ex.run(tiny(work))
    assert res["ran"] == [] and res["skipped"] == ["oar/seed0", "baseline/seed0"]
    assert {p: p.read_bytes() for p in (work / "metrics").rglob("*.json")} == before
    printed = capsys.readouterr().out
    assert "2 finished (skipped), 0 to run" in printed and "skipped oar/seed0: finished" in printed


@pytest.mark.slow  # the tiny_work fixture: a whole experiment folder
def test_a_killed_run_resumes_from_last_pt_to_the_uninterrupted_metrics(tiny_work, tmp_path, monkeypatch):
    import pipelines.train as train

    work, _ = tiny_work
    other = tmp_path / "work"
    calls = []

    def killed_after_first_epoch(log_path, png_path):  # end_epoch calls it right after writing last.pt
        calls.append(png_path)
        raise KeyboardInterrupt("killed after epoch 1")
    monkeypatch.setattr(train, "plot_curves", killed_after_first_epoch)
    with pytest.raises(KeyboardInterrupt):
        ex.run(tiny(other, only=("oar",)))
    monkeypatch.undo()
    run_dir = calls[0].parent
    assert (run_dir / "last.pt").is_file() and not (other / "metrics" / "oar" / "seed0.json").exists()
    res = ex.run(tiny(other, only=("oar",)))
    assert res["ran"] == ["oar/seed0"]
    resumed = json.loads((other / "metrics" / "oar" / "seed0.json").read_text())
    whole = json.loads((work / "metrics" / "oar" / "seed0.json").read_text())
    assert resumed["train"]["resumed"] is True and whole["train"]["resumed"] is False
    assert resumed["config_hash"] == whole["config_hash"]  # same benchmark, shards and options
    assert resumed["result"] == whole["result"] and resumed["train"]["best_epoch"] == whole["train"]["best_epoch"]


def test_a_run_folder_killed_before_its_first_last_pt_is_cleared_and_started_anew(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    for name in ("log.jsonl", "best.pt", "curves.png"):
        (out / name).write_text("partial\n")
    (out / "notes.txt").write_text("mine\n")
    assert prepare_run_folder(out) is False
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    (out / "last.pt").write_text("a checkpoint\n")
    (out / "log.jsonl").write_text("kept\n")
    assert prepare_run_folder(out) is True and (out / "log.jsonl").read_text() == "kept\n"


# ----------------------------------------------------------------------------------------------- the report
@pytest.mark.slow  # the tiny_work fixture: a whole experiment folder
def test_report_from_the_metrics_files_alone_and_a_full_disk(tiny_work, tmp_path, monkeypatch):
    work, _ = tiny_work
    copy = tmp_path / "copied"
    (copy / "metrics").mkdir(parents=True)
    shutil.copy(work / "experiment.json", copy / "experiment.json")
    shutil.copytree(work / "metrics", copy / "metrics", dirs_exist_ok=True)
    res = ex.report(str(copy), str(tmp_path / "docs"))
    assert (tmp_path / "docs" / "results" / "summary.json").read_bytes() == \
        (work / "report" / "results" / "summary.json").read_bytes()
    assert res["rows"] == ["oar", "baseline", "georule_hybrid"]
    # A hand-written reading beside the report is linked where results.md ends (not copied), and survives a report.
    (tmp_path / "docs" / READING).write_text("## Reading\n\nThe numbers say this.\n")
    ex.report(str(copy), str(tmp_path / "docs"))
    md = (tmp_path / "docs" / "results.md").read_text()
    assert md.endswith(f"## Reading\n\nWhat these numbers say, written by hand: [{READING}]({READING}).\n")
    assert "The numbers say this." not in md
    assert (tmp_path / "docs" / READING).read_text() == "## Reading\n\nThe numbers say this.\n"

    real_write = Path.write_text

    def full(self, text, *a, **k):
        if self.name.startswith("summary.json"):
            with open(self, "w") as f:
                f.write(text[:10])
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_write(self, text, *a, **k)
    monkeypatch.setattr(Path, "write_text", full)
    with pytest.raises(DiskFullError, match=r"summary\.json"):
        ex.report(str(copy), str(tmp_path / "full"))
    assert not list((tmp_path / "full").rglob("*.tmp"))
    assert not (tmp_path / "full" / "results" / "summary.json").exists()


@pytest.mark.slow  # the tiny_work fixture: a whole experiment folder
def test_report_leaves_out_runs_of_another_config_and_names_a_bad_metrics_file(tiny_work, tmp_path):
    work, _ = tiny_work
    copy = tmp_path / "w"
    shutil.copytree(work / "metrics", copy / "metrics")
    rec = json.loads((work / "experiment.json").read_text())
    rec["runs"]["oar/seed0"] = "another-config"
    (copy / "experiment.json").write_text(json.dumps(rec))
    res = ex.report(str(copy), str(tmp_path / "out"))
    assert res["rows"] == ["baseline", "georule_hybrid"] and res["missing"] == ["oar/seed0"]
    assert "Not finished yet (not in the tables): oar/seed0." in (tmp_path / "out" / "results.md").read_text()
    (copy / "metrics" / "baseline" / "seed0.json").write_text("{not json")
    with pytest.raises(JSONFormatError, match=r"baseline/seed0\.json: JSON"):
        ex.report(str(copy), str(tmp_path / "out2"))
    with pytest.raises(FileNotFoundError, match="experiment.json"):
        ex.report(str(tmp_path / "nowhere"), str(tmp_path / "out3"))


def test_table4_is_rendered_with_the_switches_and_triplet_mean_recall():
    from pipelines.reports.evaluate_report import table4

    def frame(r50, mr50, sg_r, sg_mr, trip_r, trip_mr=None):
        return {"predcls": {"R@50": r50, "mR@50": mr50}, "sgcls": {"R@50": sg_r, "mR@50": sg_mr},
                "triplet": {"R@50": trip_r, "R@100": trip_r, **({} if trip_mr is None else {"mR@50": trip_mr})}}
    full = {"model": {"encoder": "fsoe", "specialize": True, "oage": True},
            "mean": {"frames": {"0": frame(80.0, 70.0, 30.0, 20.0, 89.5, 61.25),
                                "90": frame(75.0, 65.0, 0, 0, 0, 55.5)}},
            "std": {"frames": {"0": frame(1.0, 0.5, 0.3, 0.2, 0.1, 0.4), "90": frame(2.0, 1.5, 0, 0, 0, 0.25)}}}
    # metrics without triplet mR@50 (written before it existed), one seed (std None), no 90-degree frame
    old = {"model": {"encoder": "pointnet", "specialize": False, "oage": False},
           "mean": {"frames": {"0": frame(70.0, 60.0, 30.0, 20.0, 89.5)}},
           "std": {"frames": {"0": frame(None, None, None, None, None)}}}
    text = table4({"frames": [0, 90], "groups": {"OAR": full, "base": old}})
    assert "Table 4" in text and "FSOE  Spec.  OAGE" in text
    row = next(line for line in text.splitlines() if line.startswith("OAR "))
    assert row.split() == ["OAR", "✓", "✓", "✓", "89.50±0.10", "61.25±0.40", "30.0±0.3", "20.0±0.2",
                           "80.0±1.0", "70.0±0.5", "75.0±2.0", "65.0±1.5", "55.50±0.25"]
    base = next(line for line in text.splitlines() if line.startswith("base "))
    assert base.split() == ["base", "89.50", "-", "30.0", "20.0", "70.0", "60.0", "-", "-", "-"]


# ----------------------------------------------------------------------------------------------- the plan
def test_the_paper_plan_has_every_row_of_the_issue():
    plan = load_plan("paper")
    assert list(plan.rows) == ["oar", "baseline", "baseline_aug", "fsoe_baseline", "fsoe_baseline_aug",
                               "georule_hybrid", "fsoe_spec", "spec_oage", "no_orth", "no_aux", "shared_gnn",
                               "bce_sum", "oar_fa", "baseline_fa", "oar_lifted", "oar_yaw", "oar_lifted_zind",
                               "oar_pretrained", "oar_scratch_10", "oar_pretrained_10"]
    r = plan.rows
    assert r["baseline"].model == {"encoder": "pointnet", "specialize": False, "oage": False}
    assert r["baseline_aug"].train == {"augment": "cardinal4"} == r["fsoe_baseline_aug"].train
    assert r["georule_hybrid"].derive == "baseline" and r["baseline"].georule and r["oar"].dense
    assert r["no_orth"].model == {"lambda_orth": 0.0} and r["no_aux"].model == {"lambda_aux": 0.0}
    assert r["shared_gnn"].model == {"shared_relation_gnn": True} and r["bce_sum"].model == {"bce_reduction": "sum"}
    assert {n for n, row in r.items() if 4 in row.tables} == {"oar", "baseline", "fsoe_baseline", "fsoe_spec",
                                                             "spec_oage", "no_orth", "no_aux", "shared_gnn",
                                                             "bce_sum"}
    assert plan.scales["full"].epochs == 100 and plan.scales["full"].scans == 1335 and plan.scales["full"].lr == 1e-4
    small = ex.projected(ex.ExperimentConfig(work="-", scale="small", threads=2))
    assert small["runs"] == 40 and small["pretrain_s"] > 0
    assert small["subgraphs"]["train"] >= 1000 and small["subgraphs"]["validation"] >= 300
    assert small["prepare_s"] > 0


def write_plan(tmp_path, text: str) -> str:
    base = (PLANS / "paper.toml").read_text()
    path = tmp_path / "bad.toml"
    path.write_text(base + text)
    return str(path)


@pytest.mark.parametrize("extra, item", [
    ('[rows.x]\ntables = [4]\nmodel = { bogus = 1 }\n', "rows.x.model.bogus: expected one of"),
    ('[rows.x]\ntables = [6]\n', r"rows.x.tables = \[6\]: expected tables among"),
    ('[rows.x]\ntables = [3]\nderive = "oar"\n', "rows.x.derive = 'oar': expected a row that trains"),
    ('[rows.x]\ntables = [3]\nmodel = { encoder = "resnet" }\n', "rows.x: expected valid switches"),
    ('[rows.x]\ntables = [3]\nmax_seeds = true\n', "rows.x.max_seeds = True: expected an integer"),
])
def test_a_bad_plan_is_named_with_its_key(tmp_path, extra, item):
    with pytest.raises(PlanError, match=r"bad\.toml: " + item):
        load_plan(write_plan(tmp_path, extra))


@pytest.mark.slow  # the tiny_work fixture: a whole experiment folder
def test_bad_options_are_refused_before_anything_is_written(tiny_work, tmp_path):
    work, _ = tiny_work
    with pytest.raises(ValueError, match=r"--only 'nope'; expected rows of .*paper\.toml"):
        ex.run(tiny(tmp_path / "a", only=("nope",)))
    with pytest.raises(ValueError, match="--rscan and --ssg go together"):
        ex.ExperimentConfig(work="w", rscan="r")
    with pytest.raises(ValueError, match="seeds"):
        ex.ExperimentConfig(work="w", seeds=(0, 0))
    with pytest.raises(ValueError, match="scale"):
        ex.ExperimentConfig(work="w", scale="huge")
    assert ex.ExperimentConfig(work="w", seeds="0,2", only="oar,baseline").seeds == (0, 2)
    record = (work / "experiment.json").read_bytes()
    with pytest.raises(ValueError, match=r"experiment\.json: scale 'tiny'; expected 'small'"):
        ex.run(ex.ExperimentConfig(work=str(work), scale="small", threads=1, progress=False))
    assert (work / "experiment.json").read_bytes() == record and not (tmp_path / "a").exists()


def test_a_row_with_max_seeds_keeps_to_them_across_calls_that_split_the_seeds():
    row = load_plan("paper").rows["no_aux"]  # max_seeds = 1
    assert row_seeds(row, (1,), recorded=[0]) == ()  # `--seeds 0`, then `--seeds 1`: seed 1 is not a second seed
    assert row_seeds(row, (0, 1), recorded=[0, 1]) == (0,)  # a record holding more than N: its first N
    assert row_seeds(row, (1,), recorded=[]) == (1,) and row_seeds(row, (0,), recorded=[1]) == ()


def test_seeds_rows_and_the_time_estimate():
    plan = load_plan("paper")
    assert row_seeds(plan.rows["oar"], (0, 1, 2)) == (0, 1, 2) and row_seeds(plan.rows["no_aux"], (4, 5)) == (4,)
    from oar_data.vocab import bundled_vocabulary
    specs = plan_runs(plan, plan.scales["small"], [(plan.rows["georule_hybrid"], (0, 1)),
                                                      (plan.rows["baseline"], (1, 2))], bundled_vocabulary(), 128, "d")
    assert [s.key for s in specs] == ["baseline/seed0", "baseline/seed1", "baseline/seed2"]  # derived, deduplicated
    a, b = specs[:2]
    assert a.hash != b.hash and {k: v for k, v in a.config["train"].items() if k != "seed"} == \
        {k: v for k, v in b.config["train"].items() if k != "seed"}
    # predicted_seconds by hand: 100 train / 10 validation sub-graphs -> 13 batches of 8; baseline = PointNet with
    # one pathway; the dense sweep: 12 angles (the 4 frames among them); 2 threads: speedup_2_threads.
    t = plan.timing
    for threads, fast in ((1, 1.0), (2, t["speedup_2_threads"])):
        step = t["cpu_step_s"]["pointnet_unspecialised"] / fast
        predict = t["cpu_predict_s"]["pointnet"] / fast
        epoch = 13 * step + 10 * predict + t["epoch_s"]
        want = plan.scales["small"].epochs * epoch + 12 * 10 * predict + t["run_s"]
        assert predicted_seconds(plan, a, 100, 10, threads) == pytest.approx(want)
    aug = plan_runs(plan, plan.scales["small"], [(plan.rows["baseline_aug"], (0,))], bundled_vocabulary(), 128,
                       "d")[0]
    assert aug.views == 4 and a.views == 1  # cardinal4: 4 x 100 items -> 50 batches
    assert predicted_seconds(plan, aug, 100, 10, 1) == pytest.approx(
        plan.scales["small"].epochs * (50 * t["cpu_step_s"]["pointnet_unspecialised"] + 10 * t["cpu_predict_s"][
            "pointnet"] + t["epoch_s"]) + 4 * 10 * t["cpu_predict_s"]["pointnet"] + t["run_s"])
    p = Progress(total=4, done=1, parallel=2)
    assert p.left(100.0) == 50.0  # nothing measured yet: the plan's seconds, two at a time
    p.finished(predicted=10.0, seconds=30.0)  # three times slower than planned
    assert p.done == 2 and p.left(100.0) == pytest.approx(150.0)


def test_published_commands_name_no_machine_folder():
    assert portable("oar experiment --work /home/me/w --plan paper --scale small --parallel 2") == \
        "oar experiment --work WORK --plan paper --scale small --parallel 2"
    assert portable("oar experiment --rscan /data/3RScan --ssg /data/3DSSG --work runs/x --plan paper") == \
        "oar experiment --rscan RSCAN --ssg SSG --work runs/x --plan paper"


@pytest.mark.slow  # the tiny_work fixture: a whole experiment folder
def test_a_published_report_restores_into_a_new_work_folder_that_skips_its_runs(tiny_work, tmp_path, monkeypatch):
    work, _ = tiny_work
    ex.report(str(work), str(tmp_path / "docs"))
    published = tmp_path / "docs" / "results"
    rec = json.loads((published / "experiment.json").read_text())
    assert all("WORK" in c and str(work) not in c for c in rec["commands"])
    other = tmp_path / "elsewhere"
    assert sorted(ex.restore(str(published), str(other))) == ["baseline/seed0", "oar/seed0"]
    with pytest.raises(ValueError, match="already there"):
        ex.restore(str(published), str(other))

    def no_training(*a, **k):
        raise AssertionError("a published run was run again")
    monkeypatch.setattr(schedule, "execute", no_training)
    res = ex.run(tiny(other))
    assert res["ran"] == [] and sorted(res["skipped"]) == ["baseline/seed0", "oar/seed0"]


@pytest.mark.slow  # the tiny_work fixture: a whole experiment folder
def test_the_command_projects_a_scale_and_restores_a_published_report(tiny_work, tmp_path):
    from click.testing import CliRunner

    from cli import main

    work, _ = tiny_work
    p = ex.projected(ex.ExperimentConfig(work="-", scale="small", parallel=2))
    res = CliRunner().invoke(main, ["experiment", "--project", "--scale", "small", "--parallel", "2"])
    assert res.exit_code == 0, res.output
    assert res.output.startswith(f"small: {p['runs']} runs on {p['subgraphs']['train']} train / ") and \
        "2 at a time" in res.output
    assert not list(tmp_path.iterdir())  # --project runs nothing
    published = work / "report" / "results"
    res = CliRunner().invoke(main, ["experiment", "--restore", str(published)])
    assert res.exit_code == 2 and "--restore needs --work" in res.output
    res = CliRunner().invoke(main, ["experiment", "--restore", str(published), "--work", str(tmp_path / "w")])
    assert res.exit_code == 0 and "restored 2 finished runs" in res.output, res.output
    assert read_record(tmp_path / "w")["runs"] == read_record(work)["runs"]
    assert sorted(p.name for p in (tmp_path / "w" / "metrics").iterdir()) == ["baseline", "oar"]
