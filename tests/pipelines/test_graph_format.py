"""The exported-graph format's table (pipelines/graphs/graph_format.py) drives the writer, the reader and the checks."""
import h5py
import numpy as np
import pytest

from pipelines.common.errors import ExportFileError
from pipelines.graphs.graph_format import (
    FORMAT_VERSION,
    ITEM_ARRAYS,
    NAMES,
    file_attrs,
    frame_tag,
    mismatch,
    read_h5_items,
    shape_of,
    value_mismatch,
    write_h5_item,
)

CLASSES, RELATIONSHIPS = ("chair", "table", "floor"), ("none", "left", "right", "close by")


def item(k: int = 3) -> dict:
    """A sub-graph of k objects, every array in a dtype other than the table's (the writer casts)."""
    edges = np.array([(s, o) for s in range(k) for o in range(k) if s != o])
    e, c, r = len(edges), len(CLASSES), len(RELATIONSHIPS) - 1
    rng = np.random.default_rng(0)
    return {"obj_probs": rng.random((k, c)), "rel_probs": rng.random((e, r)), "edges": edges,
            "object_ids": np.arange(1, k + 1), "gt_obj": np.arange(k) % c, "gt_rel": np.zeros((e, r), bool),
            "predcls_rel_probs": rng.random((e, r)), "scan": "scan-a", "sg_number": 4, "split": "validation",
            "theta": 22.5, "cardinal": False}


def write(path, items, frame=22.5):
    with h5py.File(path, "w", track_order=True) as f:
        f.attrs.update(file_attrs(CLASSES, RELATIONSHIPS, "validation", 0.5, [frame], "ck.pt"))
        group = f.create_group(frame_tag(frame), track_order=True)
        for index, it in enumerate(items):
            write_h5_item(group, it, index, f"sg{index}")


def test_the_writer_writes_exactly_the_table_and_the_reader_gives_it_back(tmp_path):
    write(tmp_path / "g.h5", [item(3), item(4)])
    counts = {"C": len(CLASSES), "R": len(RELATIONSHIPS) - 1}
    with h5py.File(tmp_path / "g.h5", "r") as f:
        assert f.attrs["format_version"] == FORMAT_VERSION and list(f.attrs["frames"]) == ["22.5"]
        g = f["22.5"]["sg1"]
        assert set(g) == set(NAMES)
        for spec in ITEM_ARRAYS:
            assert g[spec.name].dtype == np.dtype(spec.dtype)
            assert g[spec.name].shape == shape_of(spec, counts | {"K": 4, "E": 12})
    back = read_h5_items(tmp_path / "g.h5", 22.5)
    assert [len(b["object_ids"]) for b in back] == [3, 4]
    for spec in ITEM_ARRAYS:
        np.testing.assert_array_equal(back[1][spec.name], item(4)[spec.name].astype(spec.dtype))
    assert (back[0]["scan"], back[0]["sg_number"], back[0]["split"], back[0]["cardinal"]) == \
        ("scan-a", 4, "validation", False)


def test_the_optional_array_may_be_absent_and_is_checked_when_present(tmp_path):
    plain = item(3)
    del plain["predcls_rel_probs"]  # a model without a class-pair prior makes none
    write(tmp_path / "g.h5", [plain])
    with h5py.File(tmp_path / "g.h5", "r") as f:
        assert "predcls_rel_probs" not in f["22.5"]["sg0"]
    assert "predcls_rel_probs" not in read_h5_items(tmp_path / "g.h5", 22.5)[0]
    good = {a.name: np.asarray(item()[a.name]).astype(a.dtype) for a in ITEM_ARRAYS}
    narrow = dict(good, predcls_rel_probs=good["predcls_rel_probs"][:, :2])
    assert mismatch(narrow)[0].startswith("predcls_rel_probs of dtype float32, shape (")
    high = dict(good, predcls_rel_probs=good["predcls_rel_probs"] + np.float32(2))
    assert value_mismatch(high)[0].startswith("predcls_rel_probs[0, 0] = ")
    assert mismatch({k: v for k, v in good.items() if k != "rel_probs"})[1].startswith("the 6 arrays ")


def test_mismatch_names_a_missing_array_a_wrong_dtype_and_a_wrong_shape():
    good = {a.name: np.asarray(item()[a.name]).astype(a.dtype) for a in ITEM_ARRAYS}
    assert mismatch(good) is None and mismatch(good, len(CLASSES), len(RELATIONSHIPS) - 1) is None
    assert mismatch({k: v for k, v in good.items() if k != "gt_rel"})[0] == "array gt_rel missing"
    assert mismatch(good | {"gt_obj": good["gt_obj"].astype(np.int64)})[0].startswith("gt_obj of dtype int64")
    assert mismatch(good | {"edges": good["edges"][:, :1]}) == ("edges of dtype int32, shape (6, 1)",
                                                                 "dtype int32, shape (6, 2)")
    assert mismatch(good | {"gt_obj": good["gt_obj"][:2]})[0].startswith("gt_obj of dtype int16, shape (2,)")
    # C and R fixed by the file's own lists: the probabilities of another vocabulary break the table
    assert mismatch(good, len(CLASSES) + 1, None)[0] == "obj_probs of dtype float32, shape (3, 3)"
    assert mismatch(good, None, 2)[1] == "dtype float32, shape (6, 2)"


def test_the_writer_refuses_an_item_that_breaks_the_table(tmp_path):
    bad = item() | {"rel_probs": np.zeros((5, 3))}  # 5 rows for 6 edges
    with pytest.raises(AssertionError, match="rel_probs"):
        write(tmp_path / "g.h5", [bad])


def test_reading_a_group_that_breaks_the_table_is_named(tmp_path):
    path = tmp_path / "g.h5"
    write(path, [item()])
    with h5py.File(path, "a") as f:
        del f["22.5/sg0/gt_obj"]
        f["22.5/sg0"].create_dataset("gt_obj", data=np.zeros(3, np.float64))
    with pytest.raises(ExportFileError, match=r"/22\.5/sg0: gt_obj of dtype float64, shape \(3,\): expected "
                                              r"dtype int16, shape \(3,\)"):
        read_h5_items(path, 22.5)
    with h5py.File(path, "a") as f:
        del f["22.5/sg0/gt_obj"]
    with pytest.raises(ExportFileError, match="array gt_obj missing"):
        read_h5_items(path, 22.5)


def test_frame_tags_name_frames_as_written():
    assert [frame_tag(t) for t in (0, 90.0, -90, 22.5)] == ["0", "90", "-90", "22.5"]
