"""`oar predict` on many scans in one call (pipelines/predict_batch.py): one model load, one result per scan under
--out, resumable, a failed scan recorded with its reason while the others go on."""
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from scannet_layout import write_scannet

import pipelines.predict_scan as predict_scan
from cli import main
from pipelines.graphs.graph_format import read_h5_items
from pipelines.predict_batch import run
from pipelines.predict_scan import PredictConfig

SAMPLES = Path(__file__).resolve().parents[2] / "samples" / "3RScan"
SCANS = sorted(p for p in SAMPLES.iterdir() if p.is_dir())


def batch(ck, scans, out, **kw) -> dict:
    return run(PredictConfig(checkpoint=str(ck), scan=tuple(map(str, scans)), out=str(out), progress=False,
                             threads=1, **kw))


@pytest.fixture
def loads(monkeypatch):
    """Counts the model loads."""
    calls = []
    real = predict_scan.load
    monkeypatch.setattr(predict_scan, "load", lambda cfg: calls.append(1) or real(cfg))
    return calls


def test_each_scan_is_the_graph_of_a_single_predict_with_one_model_load(tiny_checkpoint, tmp_path, loads):
    scannet = write_scannet(SCANS[0], tmp_path / "scannet", scene="scene0000_00")
    res = batch(tiny_checkpoint, [SCANS[0], SCANS[1], scannet], tmp_path / "out", yaw=(0, 45))
    ids = [SCANS[0].name, SCANS[1].name, "scene0000_00"]
    assert res["done"] == ids and not res["failed"] and len(loads) == 1
    record = json.loads((tmp_path / "out" / "predict.json").read_text())["scans"]
    assert [record[i]["status"] for i in ids] == ["done"] * 3
    one = predict_scan.run(PredictConfig(checkpoint=str(tiny_checkpoint), scan=str(SCANS[1]), out=str(tmp_path / "one"),
                            yaw=(0, 45), progress=False, threads=1))
    for theta in (90, 45):
        a = read_h5_items(tmp_path / "out" / SCANS[1].name / "graph.h5", theta)[0]
        b = read_h5_items(one["h5"], theta)[0]
        np.testing.assert_array_equal(a["rel_probs"], b["rel_probs"])
    assert json.loads((tmp_path / "out" / SCANS[1].name / "graph.json").read_text()) == \
        json.loads(Path(one["json"]).read_text())


def test_a_rerun_skips_the_finished_scans_and_retries_the_failed_one(tiny_checkpoint, tmp_path, loads):
    broken = write_scannet(SCANS[0], tmp_path / "scannet", scene="scene0001_00")
    segs = broken / "scene0001_00_vh_clean_2.0.010000.segs.json"
    segs.rename(tmp_path / "segs.json")
    out = tmp_path / "out"
    first = batch(tiny_checkpoint, [SCANS[0], broken, SCANS[1]], out)
    assert first["done"] == [SCANS[0].name, SCANS[1].name]  # the rest went on
    assert "segs.json" in first["failed"][str(broken)] and "missing" not in first["failed"]
    record = json.loads((out / "predict.json").read_text())["scans"]
    assert record[str(broken)]["status"] == "failed" and "segs.json" in record[str(broken)]["reason"]
    stamp = (out / SCANS[0].name / "graph.h5").stat().st_mtime_ns
    (tmp_path / "segs.json").rename(segs)
    second = batch(tiny_checkpoint, [SCANS[0], broken, SCANS[1]], out)
    assert second["skipped"] == [SCANS[0].name, SCANS[1].name] and second["done"] == ["scene0001_00"]
    assert (out / SCANS[0].name / "graph.h5").stat().st_mtime_ns == stamp
    third = batch(tiny_checkpoint, [SCANS[0], broken, SCANS[1]], out)
    assert len(third["skipped"]) == 3 and not third["done"] and len(loads) == 2  # nothing to do: no load
    redo = batch(tiny_checkpoint, [SCANS[0], SCANS[1]], out, threshold=0.3)  # other options: predicted again
    assert redo["done"] == [SCANS[0].name, SCANS[1].name]


def test_a_folder_of_scans_is_every_scan_inside_it(tiny_checkpoint, tmp_path):
    root = tmp_path / "scans"
    for k, scan in enumerate(SCANS[:2]):
        write_scannet(scan, root, scene=f"scene000{k}_00")
    (root / "notes").mkdir()  # not a scan: passed over
    r = CliRunner().invoke(main, ["predict", "--checkpoint", str(tiny_checkpoint), "--scan", str(root),
                                  "--out", str(tmp_path / "out"), "--threads", "1"])
    assert r.exit_code == 0, r.output
    assert "2 scan(s) predicted, 0 already done, 0 failed of 2" in r.output
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["predict.json", "scene0000_00", "scene0001_00"]
    (root / "scene0001_00" / "scene0001_00.aggregation.json").unlink()
    r = CliRunner().invoke(main, ["predict", "--checkpoint", str(tiny_checkpoint), "--scan", str(root),
                                  "--out", str(tmp_path / "out"), "--threads", "1"])
    assert r.exit_code == 1 and "1 already done, 1 failed of 2" in r.output
    assert f"failed {root / 'scene0001_00'}: " in r.output and "scene0001_00.aggregation.json" in r.output


def test_options_of_one_scan_are_refused_with_several(tiny_checkpoint, tmp_path):
    with pytest.raises(ValueError, match="--objects"):
        batch(tiny_checkpoint, SCANS[:2], tmp_path / "out", objects="1,2")
    assert not (tmp_path / "out").exists()
    twice = write_scannet(SCANS[0], tmp_path / "copy")  # the same scan id as SCANS[0]
    with pytest.raises(ValueError, match="distinct ids"):
        batch(tiny_checkpoint, [SCANS[0], twice], tmp_path / "out")
    assert not (tmp_path / "out").exists()
