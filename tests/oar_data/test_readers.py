"""The JSON/text readers on every real file in ../shared/real, and their errors."""
import json
from pathlib import Path

import numpy as np
import pytest

from oar_data.errors import JSONFormatError, MissingFileError, RelIndexError, UnknownObjectError, VocabularyError
from oar_data.rscan import read_3rscan_json, read_semseg, transforms_by_scan
from oar_data.ssg import filter_to_classes, read_relationships, read_split_list
from oar_data.vocab import bundled_vocabulary, read_names, read_vocabulary

# ../shared sits beside the project for every developer and CI run (shared/README.md).
REAL = Path(__file__).resolve().parents[3] / "shared" / "real"


def test_real_vocabulary_and_bundled_copy_agree():
    v = read_vocabulary(REAL / "3DSSG_subset")
    assert len(v.classes) == 160 and len(v.predicates) == 26 and v.relationships[0] == "none"
    assert v == bundled_vocabulary()
    assert "trash can" in v.classes and "trashcan" in v.classes


def test_real_validation_relationships():
    sgs = read_relationships(REAL / "3DSSG_subset" / "relationships_validation.json", bundled_vocabulary())
    assert len(sgs) == 548 and len({s.scan for s in sgs}) == 157
    assert sum(len(s.relationships) for s in sgs) == 11254
    assert sum(r[0] == r[1] for s in sgs for r in s.relationships) == 11  # subject = object: no pair, dropped later
    assert {len(s.objects) for s in sgs} <= set(range(5, 10))
    pairs = {(s.scan, s.split, r[0], r[1]) for s in sgs for r in s.relationships}
    assert len(pairs) == 7720


def test_real_trimmed_train_and_split_lists():
    sgs = read_relationships(REAL / "3DSSG_subset_trimmed" / "relationships_train.json", bundled_vocabulary())
    train = set(read_split_list(REAL / "3DSSG_subset" / "train_scans.txt"))
    assert len(train) == 1178 and len(read_split_list(REAL / "3DSSG_subset" / "validation_scans.txt")) == 157
    assert {s.scan for s in sgs} <= train


def test_real_3rscan_json():
    envs = read_3rscan_json(REAL / "3RScan" / "3RScan.json")
    assert len(envs) == 478
    t = transforms_by_scan(envs)
    with_t = [m for m in t.values() if m is not None]
    assert len(with_t) > 478
    rot = np.stack([m[:3, :3] for m in with_t])
    assert np.allclose(rot @ rot.transpose(0, 2, 1), np.eye(3), atol=1e-3)  # rigid: column-major read right
    assert np.all(np.abs(np.stack([m[:3, 3] for m in with_t])) < 50)    # metres, not millimetres


def test_filter_drops_objects_outside_classes(tiny_dataset):
    _, ssg = tiny_dataset
    sg = read_relationships(ssg / "relationships_train.json", bundled_vocabulary())[0]
    out, f = filter_to_classes(sg, bundled_vocabulary())
    assert 5 not in out.objects and f.dropped_objects == 1 and f.dropped_rows == 0


def test_semseg(tiny_dataset):
    rscan, _ = tiny_dataset
    seg = read_semseg(next(rscan.glob("*/semseg.v2.json")))
    assert seg[2].label == "table" and seg[2].axes_lengths == (1.2, 0.8, 0.75)


def write(tmp_path, obj, name="rel.json"):
    p = tmp_path / name
    p.write_text(obj if isinstance(obj, str) else json.dumps(obj))
    return p


def test_errors_name_file_and_item(tmp_path):
    v = bundled_vocabulary()
    with pytest.raises(MissingFileError, match="nope.json"):
        read_relationships(tmp_path / "nope.json", v)
    with pytest.raises(JSONFormatError, match=r"rel.json.*line 1"):
        read_relationships(write(tmp_path, '{"scans": [}'), v)
    base = {"scan": "s", "split": 1, "objects": {"1": "floor", "2": "chair"}}
    with pytest.raises(UnknownObjectError, match=r"rel.json.*names object 9"):
        read_relationships(write(tmp_path, {"scans": [base | {"relationships": [[2, 9, 15, "standing on"]]}]}), v)
    with pytest.raises(RelIndexError, match=r"rel.json.*rel_idx 27"):
        read_relationships(write(tmp_path, {"scans": [base | {"relationships": [[2, 1, 27, "x"]]}]}), v)
    with pytest.raises(RelIndexError, match="named 'left'"):
        read_relationships(write(tmp_path, {"scans": [base | {"relationships": [[2, 1, 15, "left"]]}]}), v)
    with pytest.raises(JSONFormatError, match="3RScan.json"):
        read_3rscan_json(write(tmp_path, [{"reference": "a", "scans": [{"reference": "b", "transform": [1, 2]}]}],
                               "3RScan.json"))
    with pytest.raises(VocabularyError, match="classes.txt.*2 names"):
        read_names(write(tmp_path, "a\nb\n", "classes.txt"), 160)
