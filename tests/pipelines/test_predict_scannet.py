"""ScanNet v2 scene folders read natively by `oar predict --scan DIR` (oar_data/scannet.py,
pipelines/inputs/scan_input.py): the same generated scene in the 3RScan and ScanNet layouts gives the same graph; the
axis alignment is applied; each missing or malformed file is a named error; raw categories go through the shipped label
map."""
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from scannet_layout import rotation_about_z, write_scannet

from cli import main
from oar_data.errors import JSONFormatError, MissingFileError, PLYFormatError
from oar_data.label_map import read_label_map
from oar_data.vocab import bundled_vocabulary
from pipelines.graphs.graph_format import read_h5_items
from pipelines.inputs.scan_input import ScanRequest, read_scan, resolve_source, sample_points
from pipelines.predict_scan import PredictConfig, run

SAMPLE = Path(__file__).resolve().parents[2] / "samples" / "3RScan" / "79b5b5a9-08a8-5d60-5bcf-f5f83ed28a09"
SCENE = SAMPLE.name
CLASSES = bundled_vocabulary().classes


def predict(ck, scan, out, **kw) -> dict:
    return run(PredictConfig(checkpoint=str(ck), scan=str(scan), out=str(out), progress=False, **kw))


def scan_of(path: Path):
    request = ScanRequest(str(path))
    return read_scan(resolve_source(request), request, CLASSES)


def frames(res: dict) -> list[dict]:
    return [read_h5_items(res["h5"], f["theta"])[0] for f in res["frames"]]


def test_the_same_scene_in_both_layouts_gives_the_same_graph(tiny_checkpoint, tmp_path):
    folder = write_scannet(SAMPLE, tmp_path / "scans")
    a = predict(tiny_checkpoint, SAMPLE, tmp_path / "rscan", yaw=(0, 90))
    b = predict(tiny_checkpoint, folder, tmp_path / "scannet", yaw=(0, 90))
    assert a["n_objects"] == b["n_objects"] > 30
    for x, y in zip(frames(a), frames(b)):
        assert np.array_equal(x["object_ids"], y["object_ids"]) and np.array_equal(x["edges"], y["edges"])
        np.testing.assert_allclose(x["obj_probs"], y["obj_probs"], atol=1e-5, rtol=0)
        np.testing.assert_allclose(x["rel_probs"], y["rel_probs"], atol=1e-5, rtol=0)
    ga, gb = (json.loads(Path(r["json"]).read_text())["scans"] for r in (a, b))
    assert [g["relationships"] for g in ga] == [g["relationships"] for g in gb]
    # The raw categories went through the label map: 'storage box' is a box; 'bowl' (NYU40 otherprop) and the
    # 3RScan-only 'desk chair' are not in it, so they stay unknown, are predicted and listed.
    entry = gb[0]
    raw = entry["raw_labels"]
    boxes = [i for i, n in raw.items() if n == "storage box"]
    assert boxes and all(entry["given_objects"][i] == "box" for i in boxes)
    assert set(entry["unmapped_labels"].values()) == {"desk chair", "item", "bowl"}
    assert set(entry["unmapped_labels"]) <= set(entry["predicted_class_used"])
    assert b["unmapped_labels"] == entry["unmapped_labels"]


def test_the_axis_alignment_is_applied(tmp_path):
    m = rotation_about_z(30.0, (1.0, 2.0, 0.5))
    aligned = scan_of(write_scannet(SAMPLE, tmp_path / "a", alignment=m))
    plain = scan_of(write_scannet(SAMPLE, tmp_path / "b"))
    np.testing.assert_allclose(aligned.geometry.vertices, plain.geometry.vertices, atol=1e-5)
    np.testing.assert_allclose(sample_points(aligned, 64, 0), sample_points(plain, 64, 0), atol=1e-5)
    (tmp_path / "a" / SCENE / f"{SCENE}.txt").unlink()  # without the .txt the scene stays in its stored frame
    stored = scan_of(tmp_path / "a" / SCENE)
    assert np.abs(stored.geometry.vertices - plain.geometry.vertices).max() > 0.5


def test_the_cli_predicts_a_scannet_folder_and_lists_the_unmapped_labels(tiny_checkpoint, tmp_path):
    folder = write_scannet(SAMPLE, tmp_path / "scans")
    r = CliRunner().invoke(main, ["predict", "--checkpoint", str(tiny_checkpoint), "--scan", str(folder),
                                  "--out", str(tmp_path / "out"), "--yaw", "0,90", "--threads", "1"])
    assert r.exit_code == 0, r.output
    assert "label(s) not in the class map, class predicted" in r.output and "'bowl'" in r.output
    assert (tmp_path / "out" / "graph.json").is_file()


def damaged(tmp_path: Path, role: str, change) -> Path:
    folder = write_scannet(SAMPLE, tmp_path / "scans", alignment=np.eye(4))
    name = {"mesh": f"{SCENE}_vh_clean_2.ply", "segs": f"{SCENE}_vh_clean_2.0.010000.segs.json",
            "aggregation": f"{SCENE}.aggregation.json", "meta": f"{SCENE}.txt"}[role]
    change(folder / name)
    return folder


@pytest.mark.parametrize("role", ["mesh", "segs", "aggregation"])
def test_a_missing_file_is_named_before_the_checkpoint_is_read(tmp_path, role):
    folder = damaged(tmp_path, role, Path.unlink)
    with pytest.raises(MissingFileError) as e:
        resolve_source(ScanRequest(str(folder)))
    assert e.value.path.endswith({"mesh": "_vh_clean_2.ply", "segs": ".segs.json",
                                  "aggregation": ".aggregation.json"}[role])
    r = CliRunner().invoke(main, ["predict", "--checkpoint", str(tmp_path / "none.pt"), "--scan", str(folder),
                                  "--out", str(tmp_path / "out")])
    assert r.exit_code != 0  # click refuses the missing checkpoint; with one, the same MissingFileError


def rewrite_json(edit):
    def change(path: Path):
        data = json.loads(path.read_text())
        edit(data)
        path.write_text(json.dumps(data))
    return change


MALFORMED = {
    "aggregation not JSON": ("aggregation", lambda p: p.write_text("{"), JSONFormatError, "aggregation.json"),
    "segGroups missing": ("aggregation", rewrite_json(lambda d: d.pop("segGroups")), JSONFormatError, "segGroups"),
    "a label not a string": ("aggregation", rewrite_json(lambda d: d["segGroups"][0].update(label=3)),
                             JSONFormatError, "segGroups[0].label"),
    "an objectId twice": ("aggregation", rewrite_json(lambda d: d["segGroups"][1].update(objectId=0)),
                          JSONFormatError, "segGroups[1].objectId"),
    "segIndices too short": ("segs", rewrite_json(lambda d: d["segIndices"].pop()), JSONFormatError,
                             "segIndices of"),
    "segIndices of floats": ("segs", rewrite_json(lambda d: d.update(segIndices=[0.5] * len(d["segIndices"]))),
                             JSONFormatError, "segIndices"),
    "mesh truncated": ("mesh", lambda p: p.write_bytes(p.read_bytes()[:-100]), PLYFormatError, "face data"),
    "mesh not a PLY": ("mesh", lambda p: p.write_bytes(b"solid stl\n"), PLYFormatError, "first bytes"),
    "alignment of 15 numbers": ("meta", lambda p: p.write_text("axisAlignment = " + " ".join(["1"] * 15) + "\n"),
                                JSONFormatError, "axisAlignment"),
    "alignment that scales": ("meta", lambda p: p.write_text("axisAlignment = 2 0 0 0 0 2 0 0 0 0 2 0 0 0 0 1\n"),
                              JSONFormatError, "axisAlignment"),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_a_malformed_file_is_a_named_error(tmp_path, case):
    role, change, error, item = MALFORMED[case]
    folder = damaged(tmp_path, role, change)
    with pytest.raises(error) as e:
        scan_of(folder)
    assert item in str(e.value) and "expected" in str(e.value)


def test_a_renamed_scene_folder_still_reads_by_its_files(tmp_path):
    folder = write_scannet(SAMPLE, tmp_path / "scans")
    moved = folder.rename(tmp_path / "scans" / "my_room")
    assert resolve_source(ScanRequest(str(moved))).scan_id == SCENE


def test_the_shipped_label_map_holds_only_the_160_classes():
    table = read_label_map(classes=CLASSES)
    assert table.of_raw("Office  Chair") == "chair" and table.of_raw("kitchen cabinets") == "kitchen cabinet"
    assert table.of_raw("couch") == "couch" and table.of_raw("mini fridge") == "refrigerator"
    assert table.of_raw("keyboard") is None and table.nyu40[5] == "chair" and 40 not in table.nyu40


def test_the_label_map_script_applies_its_rules(tmp_path):
    import runpy

    make = runpy.run_path(str(Path(__file__).resolve().parents[2] / "bench" / "tools" / "scannet_label_map.py"))["main"]

    tsv = tmp_path / "labels.tsv"
    tsv.write_text("id\traw_category\tcategory\tcount\tnyu40id\tnyu40class\n"
                   "1\twall\twall\t10\t1\twall\n2\toffice chair\toffice chair\t5\t5\tchair\n"
                   "3\tmini fridge\tmini fridge\t2\t24\trefridgerator\n4\tkeyboard\tkeyboard\t3\t40\totherprop\n")
    csv = tmp_path / "mapping.csv"
    csv.write_text('"about",,,\nGlobal ID,Label,,NYU40 Mapping\n1,wall,1,wall\n2,refrigerator,24,refridgerator\n'
                   "3,fridge,24,refridgerator\n4,chair,5,chair\n5,armchair,5,chair\n")
    out = tmp_path / "map.txt"
    assert make(["--scannet", str(tsv), "--rscan-csv", str(csv), "--out", str(out)]) == 0
    table = read_label_map(out, CLASSES)
    assert table.raw == {"wall": "wall", "office chair": "chair", "mini fridge": "refrigerator"}
    assert table.rule[("raw", "office chair")] == "head noun" and table.rule[("raw", "mini fridge")] == "nyu40"
    assert "3 of 4 raw categories mapped" in out.read_text() and not list(tmp_path.glob("*.tmp"))
