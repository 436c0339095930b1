"""The rule-label file of a generated benchmark: its layout, what it says at every 15°, and its checks."""
from __future__ import annotations

import json

import numpy as np
import pytest

from oar_data.errors import JSONFormatError
from oar_data.frames import column_permutation, rotate_points
from oar_data.rule_labels import (
    RULE_ANGLES,
    RULE_FILE,
    decode,
    edge_rule_labels,
    encode,
    read_rule_file,
    rule_index,
    write_rule_file,
)
from oar_data.ssg import read_relationships
from oar_data.types import DIRECTIONAL
from oar_data.vocab import read_vocabulary
from oar_samplegen.relations import DIR_RATIO_X, DIR_RATIO_Y, ObjGeometry, directional

SCAN = "16f7edb8-e6c3-b533-ef15-f2e9d24afd28"


def test_encode_decode_round_trip():
    rng = np.random.default_rng(0)
    labels = (rng.random((len(RULE_ANGLES), 4)) < 0.4).astype(np.uint8)
    digits = encode(labels)
    assert len(digits) == 24 and set(digits) <= set("0123456789abcdef")
    np.testing.assert_array_equal(decode(digits), labels)
    one = np.zeros((24, 4), np.uint8)
    one[1, DIRECTIONAL.index("behind")] = 1  # bit 3 at the second angle
    assert encode(one) == "08" + "0" * 22


def test_rule_index_every_15_degrees_only():
    assert [rule_index(a) for a in (0, 15, 90.0, 345, 360, -15, 720 + 30)] == [0, 1, 6, 23, 0, 23, 2]
    assert rule_index(37) is None and rule_index(7.5) is None and rule_index(15.5) is None


def test_write_read_and_edges(tmp_path):
    lab = np.zeros((24, 4), np.uint8)
    lab[0, 0] = lab[6, 2] = 1  # left at 0°, front at 90°
    write_rule_file(tmp_path / RULE_FILE, {SCAN: [(3, 5, lab)], "other_scan": []})
    rule = read_rule_file(tmp_path / RULE_FILE)
    assert set(rule) == {SCAN, "other_scan"} and rule["other_scan"] == {}
    np.testing.assert_array_equal(rule[SCAN][(3, 5)], lab)
    per_edge = edge_rule_labels(rule[SCAN], [5, 3, 7], np.array([[1, 0], [0, 1], [2, 1]]))
    assert per_edge.shape == (3, 24, 4) and per_edge.dtype == np.uint8
    np.testing.assert_array_equal(per_edge[0], lab)
    assert not per_edge[1:].any()  # (5, 3) and (7, 3) have no row: no label at any angle


@pytest.mark.parametrize("change, item", [
    (lambda b: b.update(format="other/1"), "format"),
    (lambda b: b.update(angles=[0, 30]), "angles"),
    (lambda b: b.update(predicates=["right", "left", "front", "behind"]), "predicates"),
    (lambda b: b.update(scans=[]), "scans"),
    (lambda b: b["scans"].update({"../x": []}), "scans['../x']"),
    (lambda b: b["scans"][SCAN].append([3, 5, "0" * 24]), f"scans['{SCAN}'][1]"),  # the pair twice
    (lambda b: b["scans"][SCAN].append([4, 4, "0" * 24]), f"scans['{SCAN}'][1]"),  # subject = object
    (lambda b: b["scans"][SCAN].append([4, 6, "0" * 23]), f"scans['{SCAN}'][1]"),  # 23 angles
    (lambda b: b["scans"][SCAN].append([4, 6, "g" * 24]), f"scans['{SCAN}'][1]"),
    (lambda b: b["scans"][SCAN].append([True, 6, "0" * 24]), f"scans['{SCAN}'][1]"),
])
def test_bad_file_names_file_and_item(tmp_path, change, item):
    path = tmp_path / RULE_FILE
    write_rule_file(path, {SCAN: [(3, 5, np.zeros((24, 4), np.uint8))]})
    body = json.loads(path.read_text())
    change(body)
    path.write_text(json.dumps(body))
    with pytest.raises(JSONFormatError) as e:
        read_rule_file(path)
    assert str(e.value).startswith(f"{path}: {item}")


def test_not_json_names_the_file(tmp_path):
    (tmp_path / RULE_FILE).write_text("{")
    with pytest.raises(JSONFormatError, match=RULE_FILE):
        read_rule_file(tmp_path / RULE_FILE)


def geometry(dx: float, dy: float) -> tuple[ObjGeometry, ObjGeometry]:
    """Two small boxes whose centroids are (dx, dy) apart (the margin is 3 cm + 0.2 x 0.1 m = 5 cm)."""
    def box(x, y):
        c = np.array([x, y, 0.5])
        return ObjGeometry(c, c, c - 0.05, c + 0.05, c)
    return box(dx, dy), box(0.0, 0.0)


@pytest.mark.parametrize("theta", RULE_ANGLES)
def test_rule_at_theta_is_the_rule_on_the_rotated_displacement(theta):
    rng = np.random.default_rng(theta)
    for dx, dy in rng.uniform(-1, 1, (40, 2)):
        a, b = geometry(dx, dy)
        ex, ey = rotate_points(np.array([dx, dy, 0.0]), theta)[:2]
        want = set()
        if abs(ex) >= DIR_RATIO_X * abs(ey) and abs(ex) > 0.05:
            want.add("left" if ex < 0 else "right")
        if abs(ey) >= DIR_RATIO_Y * abs(ex) and abs(ey) > 0.05:
            want.add("front" if ey < 0 else "behind")
        assert set(directional(a, b, theta)) == want


def test_rule_at_180_is_the_permuted_rule_but_not_at_90():
    a, b = geometry(-0.5, 0.3)  # left; not behind, since |dy| < 0.8 |dx|
    assert directional(a, b) == ["left"]
    assert directional(a, b, 180) == ["right"]  # Π_180(left)
    # At 90° the displacement is (-0.3, -0.5): front (Π_90(left)) and also left, since |dx'| >= 0.19 |dy'|.
    assert sorted(directional(a, b, 90)) == ["front", "left"]


def test_generated_file_agrees_with_the_relationships_at_0(rule_benchmark):
    _, ssg, _ = rule_benchmark
    vocab = read_vocabulary(ssg)
    rule = read_rule_file(ssg / RULE_FILE)
    scans = set()
    dep = list(vocab.dep_columns)
    for split in ("train", "validation"):
        for sg in read_relationships(ssg / f"relationships_{split}.json", vocab):
            scans.add(sg.scan)
            rows = {(s, o, idx - 1) for s, o, idx, _ in sg.relationships if idx - 1 in dep}
            ids = list(sg.objects)
            from_rule = {(s, o, dep[j]) for s in ids for o in ids if s != o
                         for j in np.flatnonzero(rule[sg.scan].get((s, o), np.zeros((24, 4)))[0])}
            assert rows == from_rule, (sg.scan, sg.split)
    assert scans <= set(rule) and sum(len(p) for p in rule.values()) > 20


def test_generated_file_at_180_is_pi_180_of_0(rule_benchmark):
    _, ssg, _ = rule_benchmark
    perm = column_permutation(180, DIRECTIONAL)  # on the four columns alone
    n = 0
    for pairs in read_rule_file(ssg / RULE_FILE).values():
        for lab in pairs.values():
            np.testing.assert_array_equal(lab[RULE_ANGLES.index(180)][perm], lab[0])
            n += int(lab[0].any())
    assert n > 20


def test_protocol_disagreement_counts_by_hand():
    from oar_data.rule_labels import protocol_disagreement

    rule = np.zeros((3, 24, 4), np.uint8)
    rule[0, 0, 0] = 1                     # edge 0: left at 0°; at 90° the rule says front (= Π_90 left): agree
    rule[0, 6, 2] = 1
    rule[1, 0, 0] = 1                     # edge 1: left at 0°; at 90° the rule says front and left: left extra
    rule[1, 6, [0, 2]] = 1
    rule[2, 6, 1] = 1                     # edge 2: nothing at 0°, right at 90°
    d = protocol_disagreement(rule, (90,))[90]
    assert d["front"] == {"permuted": 2, "rule": 2, "both": 2}
    assert d["left"] == {"permuted": 0, "rule": 1, "both": 0} and d["right"] == {"permuted": 0, "rule": 1, "both": 0}
    assert d["behind"] == {"permuted": 0, "rule": 0, "both": 0} and d["any"] == {"differ": 2, "labelled": 3}
