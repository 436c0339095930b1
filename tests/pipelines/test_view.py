"""`oar view`: the scene a page is written from (objects, frames, rows), and what it refuses; the page itself is
tested in a browser by test_view_browser.py."""
import base64
import json
import re
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from tiny_dataset import OBJECTS, REF, RESCAN, VIEW_YAWS

from cli import main
from oar_data.errors import MissingFileError
from oar_data.vocab import DIRECTIONAL
from pipelines.common.errors import ExportFileError
from pipelines.graphs.graph_format import read_h5_items
from pipelines.view import SCORE_SCALE, ViewConfig, run


def scene_of(html: str) -> dict:
    """The scene JSON a page holds."""
    m = re.search(r'<script id="scene" type="application/json">(.*?)</script>', html, re.S)
    return json.loads(m.group(1))


def rows(scene: dict, frame: dict) -> list[tuple[int, int, int, int, int]]:
    """A frame's (subject index, object index, column, q, in ground truth) for every pair and column."""
    pairs = np.frombuffer(base64.b64decode(scene["pairs"]), "<u2").reshape(-1, 2)
    q = np.frombuffer(base64.b64decode(frame["q"]), "<u2").reshape(len(pairs), -1)
    gt = set(frame["gt"])
    return [(int(pairs[e, 0]), int(pairs[e, 1]), c, int(q[e, c]), int(e * q.shape[1] + c in gt))
            for e in range(len(pairs)) for c in range(q.shape[1])]


def test_a_predict_folder_gives_every_frame_with_the_rows_of_graph_json(predicted, tmp_path):
    res = run(ViewConfig(input=str(predicted), out=str(tmp_path / "v" / "view.html")))
    html = Path(res["html"]).read_text()
    scene = scene_of(html)
    entries = json.loads((predicted / "graph.json").read_text())["scans"]
    assert res["n_objects"] == len(OBJECTS) and res["n_frames"] == len(VIEW_YAWS) and res["bytes"] == len(html.encode())
    assert [o["id"] for o in scene["objects"]] == list(OBJECTS) and not scene["has_gt"]
    assert [f["yaw"] for f in scene["frames"]] == list(VIEW_YAWS) and scene["threshold"] == 0.5
    assert "http://" not in html.split("<script>")[0] and "<script src" not in html  # nothing fetched
    t = round(scene["threshold"] * SCORE_SCALE)
    for frame, entry in zip(scene["frames"], entries):
        ids = [o["id"] for o in scene["objects"]]
        above = sorted((ids[s], ids[o], c + 1) for s, o, c, q, _ in rows(scene, frame) if q > t)
        assert above == sorted((r[0], r[1], r[2]) for r in entry["relationships"])  # exactly graph.json's rows
        assert len(rows(scene, frame)) == len(OBJECTS) * (len(OBJECTS) - 1) * len(scene["predicates"])
        assert frame["observer"]["heading"] == pytest.approx([np.cos(np.radians(frame["yaw"])),
                                                              np.sin(np.radians(frame["yaw"]))])
    # The observer with no position given stands behind the scene, as seen from its own heading.
    f0 = scene["frames"][0]  # yaw 0: looking along +x, so it stands at smaller x than every object
    assert f0["observer"]["position"][0] < min(min(o["x"]) for o in scene["objects"]) / 1000
    assert {scene["predicates"][c] for c in scene["directional"]} == set(DIRECTIONAL)


def test_an_export_scan_merges_its_subgraphs_with_ground_truth(exported, tmp_path):
    res = run(ViewConfig(input=str(exported), out=str(tmp_path / "view.html"), scan=RESCAN))
    scene = scene_of(Path(res["html"]).read_text())
    assert scene["has_gt"] and [f["theta"] for f in scene["frames"]] == [0, 90, 180, 270]
    assert [f["yaw"] for f in scene["frames"]] == [90, 0, -90, 180]
    ids = [o["id"] for o in scene["objects"]]
    for frame in scene["frames"]:
        items = [it for it in read_h5_items(exported / "graphs.h5", frame["theta"]) if it["scan"] == RESCAN]
        assert set(ids) == {int(i) for it in items for i in it["object_ids"]}
        want = {}
        for it in items:
            for e, c in zip(*np.nonzero(it["gt_rel"])):
                s, o = (int(it["object_ids"][k]) for k in it["edges"][e])
                want[(s, o, int(c))] = 1
        got = {(ids[s], ids[o], c) for s, o, c, _, gt in rows(scene, frame) if gt}
        assert got == set(want)  # every ground-truth row is in the page, marked
        best = {}
        for it in items:
            for e, (a, b) in enumerate(it["edges"].tolist()):
                key = (int(it["object_ids"][a]), int(it["object_ids"][b]))
                best[key] = np.maximum(best.get(key, 0), it["rel_probs"][e])
        assert {(ids[s], ids[o]) for s, o, *_ in rows(scene, frame)} == set(best)
        for s, o, c, q, _ in rows(scene, frame):
            assert q == int(np.ceil(float(best[(ids[s], ids[o])][c]) * SCORE_SCALE))  # the best sub-graph's score


def test_refusals_name_the_input(predicted, exported, tmp_path):
    with pytest.raises(ValueError, match="--scan NAME"):
        run(ViewConfig(input=str(exported), out=str(tmp_path / "a.html")))
    with pytest.raises(ExportFileError, match="scan nope: expected a scan of the export: " + RESCAN):
        run(ViewConfig(input=str(exported), out=str(tmp_path / "a.html"), scan="nope"))
    with pytest.raises(ValueError, match="expected none for an `oar predict` folder"):
        run(ViewConfig(input=str(predicted), out=str(tmp_path / "a.html"), scan=REF))
    with pytest.raises(MissingFileError, match="graphs.h5"):
        run(ViewConfig(input=str(tmp_path), out=str(tmp_path / "a.html"), scan=REF))
    with pytest.raises(ValueError, match="is a folder"):
        run(ViewConfig(input=str(predicted), out=str(tmp_path)))
    assert not (tmp_path / "a.html").exists()


def test_cli_writes_the_page_and_says_where(predicted, tmp_path):
    out = tmp_path / "deep" / "page.html"
    res = CliRunner().invoke(main, ["view", str(predicted), "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert str(out) in res.output and f"{len(OBJECTS)} objects, {len(VIEW_YAWS)} frame(s)" in res.output
    assert out.read_text().startswith("<!DOCTYPE html>")


@pytest.mark.parametrize("text", ["</title><script>window.__pwned=1</script>", "<!--<script>", "</script>",
                                  "a & b > c", "line\u2028para\u2029end", "\"quoted' <b>"])
def test_every_string_from_a_file_is_escaped_for_where_it_goes_in_the_page(text):
    from html.parser import HTMLParser

    from pipelines.view import page

    scene = {"scan": text, "source": "oar predict", "predicates": [text], "frames": [{"labels": [[text, False]]}]}
    html = page(scene)

    class Parts(HTMLParser):
        def __init__(self):
            super().__init__()
            self.tags, self.title, self.data, self._in = [], "", None, None

        def handle_starttag(self, tag, attrs):
            self.tags.append(tag)
            self._in = tag if tag == "title" or dict(attrs).get("id") == "scene" else None

        def handle_endtag(self, tag):
            self._in = None

        def handle_data(self, data):
            if self._in == "title":
                self.title += data
            elif self._in == "script":
                self.data = (self.data or "") + data

    parts = Parts()
    parts.feed(html)
    assert parts.tags == ["html", "head", "meta", "title", "style", "body", "script", "script", "script"]
    import html as html_module
    assert html_module.unescape(parts.title) == f"{text}: oar predict"
    assert not set("<>&\u2028\u2029") & set(parts.data)  # the JSON inside the script element: \u escapes only
    assert json.loads(parts.data) == scene
