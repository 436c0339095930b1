"""bench/time_to_accuracy.py: its report from hand-made curves, and one --quick call end to end on generated
shards (two `oar train` runs), kept by a rerun."""
import importlib.util
import json
import sys
from pathlib import Path

import pytest
from pictures import drawn_png

BENCH = Path(__file__).resolve().parents[2] / "bench"
sys.path.insert(0, str(BENCH))  # the script imports its sibling _common, as when it is run
_spec = importlib.util.spec_from_file_location("time_to_accuracy", BENCH / "time_to_accuracy.py")
tta = sys.modules["time_to_accuracy"] = importlib.util.module_from_spec(_spec)  # its dataclass looks itself up
_spec.loader.exec_module(tta)


def result(seed, values, status="done", steps_per_epoch=10, epoch_s=2.0):
    """A run's result whose curve has SGCls mR@50 = PredCls R@50 = each of ``values``, one per epoch."""
    curve = [{"epoch": e + 1, "steps": (e + 1) * steps_per_epoch, "train_s": (e + 1) * epoch_s,
              "sgcls_mR@50": v, "predcls_R@50": v} for e, v in enumerate(values)]
    return {"seed": seed, "status": status, "curve": curve, "process_s": 9.0, "resumed": False}


def test_the_report_times_the_first_epoch_that_reaches_the_reference_mean():
    results = {"ref": [result(0, [10, 20, 30]), result(1, [12, 22, 34])],       # targets: 32
               "fast": [result(0, [25, 33, 35], steps_per_epoch=4, epoch_s=1.0), result(1, [20, 30, 31])],
               "bad": [result(0, [1, 2], status="diverged")]}
    rep = tta.report(results, "ref", n_train=400)
    assert rep["targets"] == {"sgcls_mR@50": 32, "predcls_R@50": 32}
    ref, fast, bad = (rep["settings"][n] for n in ("ref", "fast", "bad"))
    got = ref["to_target"]["sgcls_mR@50"]
    assert (got["reached"], got["of"], [p.get("steps") for p in got["per_seed"]]) == (1, 2, [None, 30])
    assert got["train_s"]["mean"] == 6.0 and got["share_of_reference"] == 1.0
    assert got["mean_curve"] == {"epoch": 3, "steps": 30, "train_s": 6.0}  # the mean curve 11, 21, 32
    got = fast["to_target"]["predcls_R@50"]
    assert (got["reached"], got["steps"]["mean"], got["train_s"]["mean"]) == (1, 8, 2)  # seed 0 at epoch 2
    # the mean curve 22.5, 31.5, 33 reaches 32 at epoch 3: seed 0 at 3 s and 12 steps, seed 1 at 6 s and 30 steps
    assert got["mean_curve"] == {"epoch": 3, "steps": 21, "train_s": 4.5} and got["share_of_reference"] == 0.75
    assert ref["final"]["sgcls_mR@50"] == {"mean": 32, "std": pytest.approx(8 ** 0.5), "n": 2}
    assert bad["diverged"] == [0] and bad["final"]["sgcls_mR@50"] is None
    assert bad["to_target"]["sgcls_mR@50"]["train_s"] is None and bad["to_target"]["sgcls_mR@50"]["reached"] == 0
    # 2 s per epoch of 400 sub-graphs: 100 epochs of 4,000 take 2000 s
    assert ref["full_scale_min"] == pytest.approx(2.0 * 4000 / 400 * 100 / 60)
    assert "| fast | 1.5 ± 0.7 | 9 ± 0 | 25 | 33.00 ± 2.83 |" in tta.markdown(rep)


def test_a_reference_without_a_finished_run_is_named():
    with pytest.raises(SystemExit, match="reference setting 'ref': no finished run"):
        tta.report({"ref": [result(0, [1], status="diverged")]}, "ref", n_train=10)


def test_quick_runs_end_to_end_and_a_rerun_keeps_the_results(rule_benchmark, tmp_path, capsys):
    work, shards = tmp_path / "work", rule_benchmark[2]
    rep = tta.main(["--work", str(work), "--shards", str(shards), "--quick"])
    assert rep["reference"] == "ref" and set(rep["settings"]) == set(tta.QUICK)
    assert set(rep["targets"]) == set(tta.METRICS)
    kept = json.loads((work / "runs" / "ref" / "seed0" / "result.json").read_text())
    curve = kept["curve"]
    assert [p["epoch"] for p in curve] == [1, 2] and kept["status"] == "done"
    for m in tta.METRICS:
        # one seed: the target is the reference's own final value, which it reaches at the latest at its end
        assert rep["targets"][m] == curve[-1][m]
        first = next(p for p in curve if p[m] >= curve[-1][m])
        got = rep["settings"]["ref"]["to_target"][m]
        assert got["reached"] == 1 and got["steps"]["mean"] == first["steps"] > 0
        assert got["mean_curve"]["steps"] == first["steps"] and got["share_of_reference"] == 1.0
    log = [json.loads(x) for x in (work / "runs" / "ref" / "seed0" / "run" / "log.jsonl").read_text().splitlines()]
    assert curve[-1]["steps"] == max(r["step"] for r in log if r["kind"] == "step")
    b16 = json.loads((work / "runs" / "b16-linear" / "seed0" / "result.json").read_text())
    assert b16["options"][-4:] == ["--batch-size", "16", "--lr-scaling", "linear"]
    assert drawn_png(work / "quality_vs_time.png") == (450, 1200)
    assert json.loads((work / "report.json").read_text()) == rep
    capsys.readouterr()

    again = tta.main(["--work", str(work), "--shards", str(shards), "--quick"])
    out = capsys.readouterr().out
    assert again == rep and "seed 0: training" not in out and "seed 0: resuming" not in out  # nothing trained

    kept["options"][1] = "7"  # another seed's options in seed0's folder
    (work / "runs" / "ref" / "seed0" / "result.json").write_text(json.dumps(kept))
    with pytest.raises(SystemExit, match=r"result.json: a result of another command or other shards"):
        tta.main(["--work", str(work), "--shards", str(shards), "--quick"])


def test_a_setting_that_names_no_precision_is_pinned_to_fp32_and_results_from_before_the_pin_are_kept(tmp_path):
    ref, half = tta.SETTINGS["ref"], tta.SETTINGS["bf16"]
    assert tta.train_options(ref, ("--epochs", "4"), 0) == ["--seed", "0", "--epochs", "4", "--precision", "fp32"]
    assert tta.train_options(half, (), 1) == ["--seed", "1", "--precision", "bf16"]  # its own, not pinned
    ident = {"config_hash": "h", "digest": "d", "train": 3}
    folder = tmp_path / "ref" / "seed0"
    folder.mkdir(parents=True)
    kept = {"setting": "ref", "procs": 1, "options": ["--seed", "0", "--epochs", "4"], "seed": 0, "shards": ident,
            "status": "done", "curve": []}  # written when the CLI's default was fp32
    (folder / tta.RESULT).write_text(json.dumps(kept))
    got, trained = tta.run_one("ref", ref, ("--epochs", "4"), tmp_path / "shards", ident, folder, 0)
    assert not trained and got["options"][-2:] == ["--precision", "fp32"]
    (folder / tta.RESULT).write_text(json.dumps(kept | {"options": ["--seed", "0", "--epochs", "2"]}))
    with pytest.raises(SystemExit, match="a result of another command"):
        tta.run_one("ref", ref, ("--epochs", "4"), tmp_path / "shards", ident, folder, 0)
