"""bench/analyses/sim_to_real.py end to end on a small generated benchmark, given as both the generated and a
"real" set: the tables' rows and columns, the files it writes, and its model figures against `oar evaluate`'s."""
import importlib.util
import json
import sys
from pathlib import Path

import pytest
from tiny_dataset import small_model

from oar_data.frames import CARDINAL

SCRIPT = Path(__file__).resolve().parents[2] / "bench" / "analyses" / "sim_to_real.py"
REAL_ROWS = Path(__file__).resolve().parents[1] / "data" / "real" / "3DSSG_subset_trimmed" / "relationships_train.json"
_spec = importlib.util.spec_from_file_location("sim_to_real", SCRIPT)
s2r = sys.modules["sim_to_real"] = importlib.util.module_from_spec(_spec)  # its dataclass looks itself up
_spec.loader.exec_module(s2r)


@pytest.fixture(scope="module")
def checkpoint(rule_benchmark, tmp_path_factory):
    """best.pt of a 2-epoch small OAR run on the benchmark's shards (a high rate: figures above zero)."""
    from pipelines.train import TrainConfig, run

    out = tmp_path_factory.mktemp("s2r_run")
    run(TrainConfig(shards=str(rule_benchmark[2]), out=str(out), epochs=2, lr=3e-3, warmup_epochs=0, val_every=2,
                    threads=1, progress=False, precision="fp32"), small_model())
    return out / "best.pt"


def test_the_tables_name_their_sets_and_the_model_scores_as_oar_evaluate(rule_benchmark, checkpoint, tmp_path,
                                                                          capsys):
    from pipelines.evaluate import EvaluateConfig
    from pipelines.evaluate import run as evaluate

    shards, out = str(rule_benchmark[2]), tmp_path / "out"
    res = s2r.main(["--checkpoint", str(checkpoint), "--generated", shards, "--real", f"x={shards}",
                    "--prior-rows", str(REAL_ROWS), "--out", str(out), "--threads", "1"])
    printed = capsys.readouterr().out
    assert list(res["sets"]) == ["generated", "x"]
    assert [s["kind"] for s in res["sets"].values()] == ["generated data", "real data"]
    (model,) = [p for p, d in res["predictors"].items() if d["kind"] == "model"]
    assert list(res["predictors"]) == [model, s2r.PRIOR_GENERATED, s2r.PRIOR_ROWS]

    ref = evaluate(EvaluateConfig(checkpoints=(str(checkpoint),), shards=shards, threads=1, progress=False))
    ref = ref["checkpoints"][str(checkpoint)]["frames"]
    for name in res["sets"]:
        for theta in CARDINAL:
            got, want = res["sets"][name]["scores"][model]["frames"][str(theta)], ref[str(theta)]
            assert got["predcls"]["R@50"] == pytest.approx(want["predcls"]["R@50"], abs=1e-9, rel=0)
            for key in ("dep_mR@50", "ind_mR@50"):
                assert got[key] == pytest.approx(want[key], abs=1e-9, rel=0)
            assert got["object"]["R@1"] == pytest.approx(want["object"]["R@1"], abs=1e-9, rel=0)
            assert got["sgcls"]["R@50"] == pytest.approx(want["sgcls"]["R@50"], abs=1e-9, rel=0)
    assert ref["0"]["predcls"]["R@50"] > 0 and ref["0"]["object"]["R@1"] > 0  # not a comparison of zeros

    # Table 1: per frame a header, a rule and one row per set; 5 columns per predictor, "–" where a prior has none
    text = (out / "sim_to_real.md").read_text(encoding="utf-8")
    assert text == printed and json.loads((out / "sim_to_real.json").read_text()) == res
    for theta in CARDINAL:
        block = text.split(f"## Main table at {theta}°")[1].split("\n\n")[1].splitlines()
        assert [row.split(" | ")[0] for row in block[2:]] == ["| generated", "| x"]
        assert all(row.count("|") == 2 + 5 * 3 for row in block)
        assert block[0].startswith(f"| set | {model} · PredCls R@50 | {model} · Obj R@1 | {model} · ind mR@50 | "
                                   f"{model} · dir mR@50 | {model} · SGCls R@50 | {s2r.PRIOR_GENERATED} · PredCls")
        prior_cells = block[2].strip("| ").split(" | ")[6:]
        assert [prior_cells[k] for k in (1, 4, 6, 9)] == ["–"] * 4 and "–" not in prior_cells[0]
    # Tables 2 and 3: per set, 26 predicates and the 6 families
    for name, kind in (("generated", "generated data"), ("x", "real data")):
        per = text.split(f"## Per-predicate PredCls R@50 at 0° on {name} ({kind}, validation)")[1].split("\n\n")[1]
        assert len(per.splitlines()) == 2 + 26
        fam = text.split(f"## Object R@1 per class family at 0° on {name} ({kind}, validation)")[1].split("\n\n")[1]
        assert [row.split(" | ")[0] for row in fam.splitlines()[2:]] == [f"| {f}" for f in s2r.FAMILIES]
    objects = sum(f["objects"] for f in res["sets"]["x"]["scores"][model]["families"].values())
    pooled = res["sets"]["x"]["scores"][model]["families"]
    recall = sum(f["objects"] * f["R@1"] for f in pooled.values() if f["objects"]) / objects
    assert recall == pytest.approx(ref["0"]["object"]["R@1"], abs=1e-9)  # the families split the pooled Object R@1


def test_a_real_set_cannot_take_the_generated_name():
    with pytest.raises(SystemExit):
        s2r.parse(["--checkpoint", "c.pt", "--generated", "g", "--real", "generated=g"])
