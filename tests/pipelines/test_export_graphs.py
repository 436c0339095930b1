import json
import re
from pathlib import Path

import numpy as np
import pytest
from pictures import drawn_png
from tiny_dataset import RESCAN

from oar_data.frames import permute_labels
from oar_data.ssg import read_relationships
from oar_data.stream import ShardSet
from oar_data.vocab import bundled_vocabulary
from oar_eval.metrics import evaluate_all
from pipelines.export_graphs import ExportConfig, run
from pipelines.graphs.graph_format import read_h5_items
from pipelines.graphs.graph_pictures import convex_hull, plan_arrows
from pipelines.graphs.predict_shards import predict_batches, predict_items
from pipelines.training.checkpoint import load_model

FRAMES = (0, 90, 180, 270)
DOCS = Path(__file__).resolve().parents[2] / "docs" / "export-format.md"


@pytest.fixture(scope="module")
def export(tiny_checkpoint, tiny_shards, tmp_path_factory):
    out = tmp_path_factory.mktemp("export")
    cfg = ExportConfig(checkpoint=str(tiny_checkpoint), shards=str(tiny_shards), out=str(out), pictures=True,
                       progress=False)
    return cfg, run(cfg)


@pytest.fixture(scope="module")
def direct(tiny_checkpoint, tiny_shards):
    """The validation split predicted in all frames together (as the export does), without the export."""
    model, _ = load_model(tiny_checkpoint)
    shards = ShardSet(tiny_shards, "validation")
    out = {t: [] for t in FRAMES}
    for batch in predict_batches(model, shards, FRAMES, 8):
        for t in FRAMES:
            out[t] += batch[t]
    return out


def test_predicting_the_frames_together_equals_one_pass_per_frame(tiny_checkpoint, tiny_shards, direct):
    model, _ = load_model(tiny_checkpoint)
    shards = ShardSet(tiny_shards, "validation")
    for t in FRAMES:
        for a, b in zip(predict_items(model, shards, t, 8), direct[t]):
            assert np.abs(a["rel_probs"] - b["rel_probs"]).max() <= 1e-6
            assert np.abs(a["obj_probs"] - b["obj_probs"]).max() <= 1e-6


def test_config_takes_the_cli_strings_and_rejects_bad_values():
    cfg = ExportConfig("ck.pt", "sh", "out", frames="0,90, 22.5", formats="json")
    assert cfg.frames == (0, 90, 22.5) and cfg.formats == ("json",)
    for bad in ({"frames": "0,x"}, {"frames": "0,0"}, {"formats": "json,csv"}, {"threshold": 1.0},
                {"split": "test"}, {"max_arrows": 0}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            ExportConfig("ck.pt", "sh", "out", **bad)


def test_written_paths_and_no_temporary_files_left(export):
    cfg, written = export
    out = Path(cfg.out)
    assert written["json"] == {str(t): str(out / f"graphs_{t}.json") for t in FRAMES}
    assert written["h5"] == str(out / "graphs.h5") and written["n_subgraphs"] == 2
    assert not list(out.rglob("*.tmp*"))


def test_metrics_recomputed_from_h5_equal_metrics_of_predict_items(export, direct):
    cfg, written = export
    for t in FRAMES:
        items = read_h5_items(written["h5"], t)
        assert [(i["scan"], i["sg_number"]) for i in items] == [(i["scan"], i["sg_number"]) for i in direct[t]]
        for a, b in zip(items, direct[t]):
            assert all(np.array_equal(a[k], b[k]) for k in ("obj_probs", "rel_probs", "edges", "gt_obj", "gt_rel"))
        np.testing.assert_equal(evaluate_all(items), evaluate_all(direct[t]))  # exact; NaN == NaN


def test_the_documented_snippet_recomputes_the_metrics(export, direct):
    _, written = export
    block = re.search(r"<!-- snippet: metrics -->\s*```python\n(.*?)```", DOCS.read_text(), re.S).group(1)
    assert len(block.strip().splitlines()) <= 10
    ns = {}
    exec(block.replace("out/graphs.h5", written["h5"]), ns)
    np.testing.assert_equal(ns["metrics"], evaluate_all(direct[0]))


def test_h5_layout_names_attributes_and_frame_reindexed_labels(export, direct):
    import h5py

    _, written = export
    with h5py.File(written["h5"], "r") as f:
        assert len(f.attrs["classes"]) == 160 and list(f.attrs["relationships"])[:3] == ["none", "supported by", "left"]
        assert list(f) == [str(t) for t in FRAMES] and list(f["90"]) == [f"{RESCAN}_1", f"{RESCAN}_2"]
        g = f[f"90/{RESCAN}_1"]
        assert (g.attrs["scan"], g.attrs["split"], g.attrs["set"], g.attrs["frame"]) == (RESCAN, 1, "validation", 90)
        assert g["obj_probs"].shape == (4, 160) and g["rel_probs"].shape == (12, 26) and g["edges"].shape == (12, 2)
        assert g["gt_rel"].shape == (12, 26) and list(g["object_ids"][()]) == [1, 2, 3, 4]
        gt0, gt90 = f[f"0/{RESCAN}_1/gt_rel"][()], g["gt_rel"][()]
    predicates = bundled_vocabulary().predicates
    assert np.array_equal(gt90, permute_labels(gt0, 90, predicates)) and not np.array_equal(gt90, gt0)


def test_json_rows_are_exactly_the_thresholded_probabilities(export, direct):
    cfg, written = export
    classes, rels = bundled_vocabulary().classes, bundled_vocabulary().relationships
    for t in FRAMES:
        entries = json.loads(Path(written["json"][str(t)]).read_text())["scans"]
        assert len(entries) == len(direct[t])
        for entry, item in zip(entries, direct[t]):
            assert (entry["scan"], entry["split"], entry["set"], entry["frame"]) == \
                (item["scan"], item["sg_number"], "validation", t)
            ids = item["object_ids"]
            assert entry["objects"] == {str(i): classes[c] for i, c in zip(ids, item["obj_probs"].argmax(1))}
            assert entry["object_scores"] == {str(i): float(p) for i, p in zip(ids, item["obj_probs"].max(1))}
            e, c = np.nonzero(item["rel_probs"] > cfg.threshold)
            expected = [[int(ids[item["edges"][k, 0]]), int(ids[item["edges"][k, 1]]), int(j) + 1, rels[j + 1],
                         float(item["rel_probs"][k, j])] for k, j in zip(e, c)]
            assert entry["relationships"] == expected and len(expected) > 0


def test_our_3dssg_reader_reads_the_export_in_the_4_element_layout(export):
    """The reader accepts only [s, o, rel_idx, name] rows: with the score column dropped, the export parses."""
    _, written = export
    doc = json.loads(Path(written["json"]["90"]).read_text())
    for entry in doc["scans"]:
        entry["relationships"] = [row[:4] for row in entry["relationships"]]
    path = Path(written["json"]["90"]).with_name("stripped_90.json")
    path.write_text(json.dumps(doc))
    sgs = read_relationships(path, bundled_vocabulary())
    assert [(s.scan, s.split) for s in sgs] == [(RESCAN, 1), (RESCAN, 2)]
    for sg, entry in zip(sgs, doc["scans"]):
        assert sg.objects == {int(k): v for k, v in entry["objects"].items()}
        assert [list(r) for r in sg.relationships] == entry["relationships"]
    path.unlink()


def test_our_3dssg_reader_reads_the_export_as_written(export):
    _, written = export
    sgs = read_relationships(written["json"]["0"], bundled_vocabulary())
    assert [(s.scan, s.split) for s in sgs] == [(RESCAN, 1), (RESCAN, 2)]


def test_fsoe_object_probabilities_are_the_same_in_every_frame(export):
    _, written = export
    ref = read_h5_items(written["h5"], 0)
    for t in FRAMES[1:]:
        for a, b in zip(ref, read_h5_items(written["h5"], t)):
            assert np.abs(a["obj_probs"] - b["obj_probs"]).max() <= 1e-5


def test_a_picture_per_subgraph_and_frame(export):
    cfg, written = export
    assert sorted(written["pictures"]) == sorted(str(Path(cfg.out) / "pictures" / str(t) / f"{RESCAN}_{n}.png")
                                                 for t in FRAMES for n in (1, 2))
    for p in written["pictures"]:
        assert drawn_png(p) == (650, 900)  # 9 x 6.5 inches at 100 dpi


def test_json_only_export_writes_no_h5(tiny_checkpoint, tiny_shards, tmp_path):
    written = run(ExportConfig(str(tiny_checkpoint), str(tiny_shards), str(tmp_path), frames="90", formats="json",
                               progress=False))
    assert written["h5"] is None and sorted(p.name for p in tmp_path.iterdir()) == ["graphs_90.json"]


def item3(cardinal=True):
    """Three objects, edges 0->1, 1->0, 0->2; predicates columns: 1 left, 4 behind, 5 close by, 14 standing on."""
    probs, gt = np.zeros((3, 26), np.float32), np.zeros((3, 26), np.uint8)
    probs[0, [1, 4, 5, 14]] = [0.9, 0.7, 0.95, 0.2]   # left ok, behind wrong, close by skipped, standing on missed
    gt[0, [1, 5, 14]] = 1
    probs[1, 2] = 0.8                                  # right, in GT
    gt[1, 2] = 1
    probs[2, 14] = 0.6                                 # standing on, wrong
    return {"rel_probs": probs, "gt_rel": gt, "edges": np.array([[0, 1], [1, 0], [0, 2]]), "cardinal": cardinal}


def test_plan_arrows_groups_kinds_flags_wrong_and_missed():
    predicates = bundled_vocabulary().predicates
    arrows, left_out = plan_arrows(item3(), predicates, 0.5, max_arrows=3)
    got = [(a.subject, a.object, a.names, a.kind, a.wrong) for a in arrows]
    # Predicted arrows by score (left 0.9, right 0.8, behind 0.7; standing on 0.6 is beyond the top 3), then missed.
    assert got == [(0, 1, ("left",), "dependent", False), (1, 0, ("right",), "dependent", False),
                   (0, 1, ("behind",), "dependent", True), (0, 1, ("standing on",), "missed", False)]
    assert left_out == {"skipped": 1, "beyond_top": 1}
    off, _ = plan_arrows(item3(cardinal=False), predicates, 0.5, max_arrows=10)
    assert (0, 1, ("left", "behind"), "dependent", False) in {(a.subject, a.object, a.names, a.kind, a.wrong)
                                                              for a in off}


def test_convex_hull_of_a_square_with_inner_and_edge_points():
    pts = np.array([[0, 0], [2, 0], [2, 2], [0, 2], [1, 1], [1, 0], [0.5, 1.5]])
    assert convex_hull(pts).tolist() == [[0, 0], [2, 0], [2, 2], [0, 2]]


def test_a_second_export_replaces_a_frames_pictures_as_a_whole(tiny_checkpoint, tiny_shards, tmp_path):
    """pictures/<θ> is one output, like graphs_<θ>.json: renamed into place whole, so no stale drawing stays."""
    cfg = ExportConfig(str(tiny_checkpoint), str(tiny_shards), str(tmp_path), frames="0", formats="json",
                       pictures=True, progress=False)
    run(cfg)
    (tmp_path / "pictures" / "0" / "stale_1.png").write_bytes(b"old")
    (tmp_path / "pictures" / "90").mkdir()  # another frame's (empty) folder: an earlier export's, removed
    written = run(cfg)
    assert sorted(p.name for p in (tmp_path / "pictures" / "0").iterdir()) == [f"{RESCAN}_1.png", f"{RESCAN}_2.png"]
    assert sorted(written["pictures"]) == [str(tmp_path / "pictures" / "0" / f"{RESCAN}_{n}.png") for n in (1, 2)]
    assert not (tmp_path / "pictures" / "90").exists() and not list(tmp_path.rglob("*.tmp*"))


def test_reading_an_h5_of_another_format_or_frame_is_named(tmp_path):
    import h5py
    import pytest

    from pipelines.common.errors import ExportFileError

    path = tmp_path / "graphs.h5"
    with h5py.File(path, "w") as f:
        f.attrs["format_version"] = 99
    with pytest.raises(ExportFileError, match="graphs.h5: format_version 99: expected 1"):
        read_h5_items(path, 0)
    with h5py.File(path, "w") as f:
        f.attrs.update({"format_version": 1, "classes": ["chair"], "relationships": ["none", "left"],
                        "set": "validation", "threshold": 0.5, "frames": ["0"], "checkpoint": "c.pt"})
        f.create_group("0")
    with pytest.raises(ExportFileError, match=r"frame 90: expected one of the exported frames \['0'\]"):
        read_h5_items(path, 90)
