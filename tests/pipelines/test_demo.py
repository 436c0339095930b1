"""`oar demo` end to end on the shipped samples (2 epochs: the pipeline, not the figures)."""
import json
from pathlib import Path

import pytest
from test_view import scene_of

from pipelines.demo import DemoConfig, run


@pytest.mark.slow
def test_demo_writes_every_result_it_lists(tmp_path, capsys):
    where = run(DemoConfig(out=str(tmp_path / "demo"), epochs=2, jobs=1, progress=False))
    printed = capsys.readouterr().out
    assert "Table 3: PredCls under cardinal observer-frame reorientation" in printed
    for key in ("shards", "checkpoint", "training log", "training curves", "metrics", "tables", "graphs"):
        assert Path(where[key]).exists(), key
        assert where[key] in printed
    metrics = json.loads(Path(where["metrics"]).read_text())
    assert metrics["frames"] == [0, 90, 180, 270] and metrics["n_subgraphs"] == 12  # the validation sub-graphs
    assert sorted(p.name for p in Path(where["graphs"]).glob("graphs_*.json")) == \
        ["graphs_0.json", "graphs_180.json", "graphs_270.json", "graphs_90.json"]
    epochs = [json.loads(line)["epoch"] for line in Path(where["training log"]).read_text().splitlines()
              if json.loads(line)["kind"] == "val"]
    assert epochs == [0, 1]
    view = json.loads(Path(where["observer graph"]).read_text())["scans"][0]  # `oar predict`: a whole scan, yaw 30°
    assert view["frame"] == 60 and len(view["objects"]) > 9 and Path(where["observer view"]).is_file()
    page = Path(where["view page"])  # `oar view` of the observer folder: every yaw of it, the printed path
    assert page.name == "view.html" and f"open {page} in a browser" in printed
    assert [f["yaw"] for f in scene_of(page.read_text())["frames"]] == [30, 120, -150, -60]
    # The same command again (README command A run twice): the finished training is reused, not refused or redone.
    before = Path(where["checkpoint"]).read_bytes()
    again = run(DemoConfig(out=str(tmp_path / "demo"), epochs=2, jobs=1, progress=False))
    assert again == where and Path(where["checkpoint"]).read_bytes() == before
