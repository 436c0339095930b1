"""Issue 36 item 7: `oar view` reads graph.json / graph.h5 / graphs.h5 through the checked readers. A hand-edited or
damaged input is refused with one line naming the file, the item and what was expected, and no page is written;
--out never replaces the input. Each defect of the audit is a test here, with variants of its own."""
import codecs
import json
import os
import shutil
from pathlib import Path

import h5py
import pytest
from click.testing import CliRunner
from tiny_dataset import RESCAN

from cli import main
from oar_data.errors import NonFiniteError, OARError
from pipelines.common.errors import ExportFileError
from pipelines.view import ViewConfig, run


@pytest.fixture
def folder(predicted, tmp_path) -> Path:
    """A copy of the `oar predict` folder, to damage."""
    return Path(shutil.copytree(predicted, tmp_path / "in"))


@pytest.fixture
def export_folder(exported, tmp_path) -> Path:
    """A copy of graphs.h5 of the export (its shards stay where the file names them)."""
    (tmp_path / "ex").mkdir()
    shutil.copy(exported / "graphs.h5", tmp_path / "ex" / "graphs.h5")
    return tmp_path / "ex"


def edit_json(folder: Path, change) -> None:
    """graph.json rewritten after ``change(doc)``, NaN and Infinity written as Python's json writes them."""
    path = folder / "graph.json"
    doc = json.loads(path.read_text())
    change(doc)
    path.write_text(json.dumps(doc))


def first_group(f) -> h5py.Group:
    """The first frame's sub-graph group."""
    frame = f[str(f.attrs["frames"][0])]
    return frame[next(iter(frame))]


def refused(folder: Path, tmp_path: Path, error: type, *words: str, **cfg) -> str:
    """The view of ``folder`` is refused with ``error`` naming every one of ``words``; the CLI says the same in one
    line (no traceback) with a non-zero status; no page is written. Returns the message."""
    out = tmp_path / "page" / "view.html"
    with pytest.raises(error) as e:
        run(ViewConfig(input=str(folder), out=str(out), **cfg))
    message = str(e.value)
    for w in words:
        assert w in message, (w, message)
    args = ["view", str(folder), "--out", str(out)] + (["--scan", cfg["scan"]] if "scan" in cfg else [])
    res = CliRunner().invoke(main, args)
    assert res.exit_code != 0 and "Traceback" not in res.output and message in res.output, res.output
    assert not out.exists() and not out.parent.exists()
    return message


# ----------------------------------------------------------------------------------------------- non-finite JSON
def test_a_nan_observer_position_is_refused_naming_graph_json(folder, tmp_path):
    edit_json(folder, lambda d: d["scans"][0]["observer"].update(position=[float("nan"), 0.0, 0.0]))
    refused(folder, tmp_path, NonFiniteError, "graph.json", "scans[0].observer.position[0] = nan", "finite")


@pytest.mark.parametrize("change, where", [
    (lambda d: d["scans"][1]["observer"].update(yaw_deg=float("inf")), "scans[1].observer.yaw_deg = inf"),
    (lambda d: d["scans"][0].update(frame=float("-inf")), "scans[0].frame = -inf"),
    (lambda d: d["scans"][2]["object_scores"].update({"1": float("nan")}), "scans[2].object_scores"),
])
def test_variants_infinity_anywhere_in_graph_json(folder, tmp_path, change, where):
    edit_json(folder, change)
    refused(folder, tmp_path, NonFiniteError, "graph.json", where)


# ----------------------------------------------------------------------------------------------- keys and types
@pytest.mark.parametrize("change, words", [
    (lambda d: d.pop("scans"), ["graph.json", "scans", "a non-empty list"]),
    (lambda d: d.update(scans=[]), ["graph.json", "scans", "a non-empty list"]),
    (lambda d: d["scans"][0]["observer"].pop("yaw_deg"), ["scans[0] observer.yaw_deg", "a finite number"]),
    (lambda d: d["scans"][1].pop("observer"), ["scans[1] observer missing", "an object"]),
    (lambda d: d["scans"][0].update(objects=["chair"]), ["scans[0] objects", "id -> class name"]),
    (lambda d: d["scans"][0].update(frame="0"), ["scans[0] frame", "a finite number"]),
    (lambda d: d["scans"][0].update(frame=True), ["scans[0] frame", "a finite number"]),
    (lambda d: d["scans"][0]["observer"].update(position=[1.0, 2.0]), ["observer.position", "[x, y, z]"]),
    (lambda d: d["scans"][0]["observer"].update(position=[1e20, 0, 0]), ["observer.position", "16384"]),
    (lambda d: d["scans"][3].update(scan=7), ["scans[3] scan", "a string"]),
    (lambda d: d["scans"].__setitem__(0, 5), ["scans[0]", "an object"]),
    (lambda d: d["scans"][0]["object_classes"].pop(next(iter(d["scans"][0]["object_classes"]))),
     ["scans[0] object_classes: object", "missing"]),
])
def test_a_missing_key_or_wrong_type_in_graph_json_is_named_not_a_traceback(folder, tmp_path, change, words):
    edit_json(folder, change)
    refused(folder, tmp_path, ExportFileError, "graph.json", *words)


def test_graph_json_that_is_a_list_or_not_json_is_named(folder, tmp_path):
    (folder / "graph.json").write_text("[1, 2]")
    refused(folder, tmp_path, ExportFileError, "graph.json", "scans")
    (folder / "graph.json").write_text('{"scans": [')
    refused(folder, tmp_path, ExportFileError, "graph.json", "line 1 column", "valid JSON")
    (folder / "graph.json").write_bytes(b'{"scans": "\xff"}')
    refused(folder, tmp_path, ExportFileError, "graph.json", "byte 11", "UTF-8")


# ----------------------------------------------------------------------------------------------- BOM
def test_a_bom_in_graph_json_is_dropped_and_gives_the_same_page(folder, predicted, tmp_path):
    path = folder / "graph.json"
    path.write_bytes(codecs.BOM_UTF8 + path.read_bytes())
    with_bom = run(ViewConfig(input=str(folder), out=str(tmp_path / "a.html")))
    plain = run(ViewConfig(input=str(predicted), out=str(tmp_path / "b.html")))
    assert with_bom["n_objects"] == plain["n_objects"] and with_bom["n_frames"] == plain["n_frames"]
    assert (tmp_path / "a.html").read_text() == (tmp_path / "b.html").read_text()


def test_variants_a_bom_with_bad_json_or_an_empty_file_names_graph_json(folder, tmp_path):
    (folder / "graph.json").write_bytes(codecs.BOM_UTF8 + b'{"scans": nope}')
    refused(folder, tmp_path, ExportFileError, "graph.json", "line 1 column 11")
    (folder / "graph.json").write_bytes(b"")
    refused(folder, tmp_path, ExportFileError, "graph.json", "valid JSON")
    (folder / "graph.json").write_bytes(codecs.BOM_UTF8)
    refused(folder, tmp_path, ExportFileError, "graph.json", "valid JSON")


# ----------------------------------------------------------------------------------------------- scores
def test_a_score_above_1_is_refused_not_wrapped(folder, tmp_path):
    with h5py.File(folder / "graph.h5", "r+") as f:
        first_group(f)["rel_probs"][0, 0] = 7.0
    refused(folder, tmp_path, ExportFileError, "graph.h5", "rel_probs[0, 0] = 7.0", "values in [0.0, 1.0]")


@pytest.mark.parametrize("name, index, value, words", [
    ("rel_probs", (1, 0), -0.5, ["rel_probs[1, 0] = -0.5"]),
    ("rel_probs", (0, 1), float("nan"), ["rel_probs[0, 1] = nan", "finite"]),
    ("obj_probs", (0, 0), 2.0, ["obj_probs[0, 0] = 2.0"]),
    ("edges", (0, 1), 99, ["edges[0, 1] = 99"]),
    ("gt_rel", (0, 0), 2, ["gt_rel[0, 0] = 2"]),
    ("object_ids", (1,), None, ["given 2 times"]),
])
def test_variants_every_array_value_out_of_its_bounds(folder, tmp_path, name, index, value, words):
    with h5py.File(folder / "graph.h5", "r+") as f:
        g = first_group(f)
        g[name][index] = g["object_ids"][0] if value is None else value
    refused(folder, tmp_path, ExportFileError, "graph.h5", *words)


@pytest.mark.parametrize("edit, words", [
    (lambda f: f.attrs.__setitem__("threshold", 7.0), ["attribute threshold = 7.0", "[0, 1)"]),
    (lambda f: f.attrs.__delitem__("relationships"), ["attribute relationships missing", "list of strings"]),
    (lambda f: f.attrs.__setitem__("frames", ["0", "nowhere"]), ["frame nowhere", "a group"]),
    (lambda f: first_group(f).attrs.__delitem__("scan"), ["attribute scan missing", "a string"]),
    (lambda f: first_group(f).attrs.__setitem__("cardinal", "yes"), ["attribute cardinal", "true or false"]),
])
def test_variants_graph_h5_attributes_are_checked(folder, tmp_path, edit, words):
    with h5py.File(folder / "graph.h5", "r+") as f:
        edit(f)
    refused(folder, tmp_path, ExportFileError, "graph.h5", *words)


@pytest.mark.parametrize("name, value, words", [
    ("points", float("nan"), ["/points[0, 0, 0] = nan", "16384"]),
    ("points", 1e20, ["/points[0, 0, 0]", "16384"]),
    ("scan_vertices", float("inf"), ["/scan_vertices[0, 0] = inf"]),
    ("scan_colors", 300, ["/scan_colors values", "0 to 255"]),
])
def test_variants_points_and_room_values_are_checked(folder, tmp_path, name, value, words):
    with h5py.File(folder / "graph.h5", "r+") as f:
        data = f[name][()]
        if name == "scan_colors":
            data = data.astype("int32")
        data.reshape(-1)[0] = value
        del f[name]
        f.create_dataset(name, data=data)
    refused(folder, tmp_path, ExportFileError, "graph.h5", *words)


def test_graph_h5_that_is_not_hdf5_or_lacks_a_frame_group_is_named(folder, tmp_path):
    with h5py.File(folder / "graph.h5", "r+") as f:
        frame = f[str(f.attrs["frames"][0])]
        del frame[next(iter(frame))]
    refused(folder, tmp_path, ExportFileError, "graph.h5", "0 sub-graph groups")
    (folder / "graph.h5").write_bytes(b"not hdf5 at all")
    refused(folder, tmp_path, ExportFileError, "graph.h5", "an HDF5 file")


# ----------------------------------------------------------------------------------------------- --out
def test_out_naming_graph_json_is_refused_and_the_input_stays(folder, tmp_path):
    before = (folder / "graph.json").read_bytes()
    with pytest.raises(ValueError, match="expected a file other than the input .*graph.json"):
        run(ViewConfig(input=str(folder), out=str(folder / "graph.json")))
    assert (folder / "graph.json").read_bytes() == before


@pytest.mark.parametrize("out", ["graph.h5", "sub/../graph.json", "link.html"])
def test_variants_out_naming_an_input_by_any_name(folder, tmp_path, out):
    os.symlink(folder / "graph.json", folder / "link.html")
    (folder / "sub").mkdir()
    before = {n: (folder / n).read_bytes() for n in ("graph.json", "graph.h5")}
    res = CliRunner().invoke(main, ["view", str(folder), "--out", str(folder / out)])
    assert res.exit_code != 0 and "expected a file other than the input" in res.output, res.output
    assert {n: (folder / n).read_bytes() for n in before} == before


def test_out_in_the_input_folder_under_another_name_is_written(folder):
    res = run(ViewConfig(input=str(folder), out=str(folder / "view.html")))
    assert Path(res["html"]).read_text().startswith("<!DOCTYPE html>")


def test_out_naming_the_export_graphs_h5_is_refused(export_folder):
    before = (export_folder / "graphs.h5").read_bytes()
    with pytest.raises(ValueError, match="expected a file other than the input"):
        run(ViewConfig(input=str(export_folder), out=str(export_folder / "graphs.h5"), scan=RESCAN))
    assert (export_folder / "graphs.h5").read_bytes() == before


# ----------------------------------------------------------------------------------------------- the export
@pytest.mark.parametrize("edit, words", [
    (lambda f: first_group(f)["rel_probs"].__setitem__((0, 0), 7.0), ["rel_probs[0, 0] = 7.0"]),
    (lambda f: first_group(f).attrs.__setitem__("index", 10_000), ["sub-graph index 10000", "an index of the"]),
    (lambda f: f.attrs.__setitem__("set", "bogus"), ["attribute set = 'bogus'", "one of"]),
    (lambda f: f.attrs.__delitem__("classes"), ["attribute classes missing"]),
    (lambda f: first_group(f).attrs.__setitem__("index", 1.5), ["attribute index = '1.5'", "an integer"]),
])
def test_variants_a_damaged_export_is_named(export_folder, tmp_path, edit, words):
    with h5py.File(export_folder / "graphs.h5", "r+") as f:  # the tiny validation split: the rescan's groups only
        edit(f)
    refused(export_folder, tmp_path, OARError, "graphs.h5", *words, scan=RESCAN)

