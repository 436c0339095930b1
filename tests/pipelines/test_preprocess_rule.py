"""`oar preprocess` carries a generated benchmark's rule labels into the shards; ShardSet gives them per frame."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from shard_helpers import cfg, checksums

import pipelines.preprocess as pp
from oar_data.errors import JSONFormatError, ShardError
from oar_data.frames import CARDINAL, permute_labels
from oar_data.manifest import read_manifest
from oar_data.rule_labels import RULE_ANGLES, RULE_FILE, read_rule_file
from oar_data.schema import REQUIRED
from oar_data.shard_io import read_shard
from oar_data.stream import ShardSet
from oar_data.types import DIRECTIONAL


@pytest.fixture(scope="module")
def plain(rule_benchmark, tmp_path_factory):
    """The same benchmark preprocessed without its rule file."""
    rscan, ssg, _ = rule_benchmark
    root = tmp_path_factory.mktemp("plain")
    shutil.copytree(ssg, root / "ssg", ignore=shutil.ignore_patterns(RULE_FILE))
    pp.run(cfg(rscan, root / "ssg", root / "shards"))
    return root / "shards"


def test_manifest_says_the_labels_are_there(rule_benchmark, plain):
    m, p = read_manifest(rule_benchmark[2]), read_manifest(plain)
    assert m["rule_labels"]["angles"] == list(RULE_ANGLES) and m["rule_labels"]["predicates"] == list(DIRECTIONAL)
    assert m["arrays"]["rule_dir"]["tail"] == [24, 4] and m["failed"] == []
    assert "rule_labels" not in p and "rule_dir" not in p["arrays"]


def test_without_the_file_every_other_array_is_the_same(rule_benchmark, plain):
    with_rule, without = read_manifest(rule_benchmark[2]), read_manifest(plain)
    assert [s["S"] for s in with_rule["shards"]] == [s["S"] for s in without["shards"]]  # cut at the same places
    for a, b in zip(with_rule["shards"], without["shards"]):
        x = read_shard(rule_benchmark[2] / a["name"], a["checksum"], optional=("rule_dir",))
        y = read_shard(plain / b["name"], b["checksum"])
        assert set(x) == set(y) | {"rule_dir"} and set(y) == {s.name for s in REQUIRED}
        for name in y:
            np.testing.assert_array_equal(x[name], y[name])
    with pytest.raises(ShardError, match="array rule_dir missing"):
        read_shard(plain / without["shards"][0]["name"], optional=("rule_dir",))


def test_items_give_rule_labels_where_they_exist(rule_benchmark):
    s = ShardSet(rule_benchmark[2], "train")
    dep = [s.predicates.index(d) for d in DIRECTIONAL]
    stored = read_rule_file(rule_benchmark[1] / RULE_FILE)
    seen_off = 0
    for i in range(len(s)):
        ref = s.item(i, 0)
        rows = [stored[ref["scan"]].get((int(ref["object_ids"][a]), int(ref["object_ids"][b])))
                for a, b in ref["edges"]]
        for k, theta in enumerate(RULE_ANGLES):
            it = s.item(i, theta)
            assert it["directional_defined"] and "rule_labels" in it
            want = np.array([np.zeros(4) if r is None else r[k] for r in rows])
            np.testing.assert_array_equal(it["rule_labels"][:, dep], want)
            others = [c for c in range(len(s.predicates)) if c not in dep]
            np.testing.assert_array_equal(it["rule_labels"][:, others], ref["rel_labels"][:, others])
            if theta in CARDINAL:  # the paper's protocol stays: Π_θ of the reference labels
                np.testing.assert_array_equal(it["rel_labels"], permute_labels(ref["rel_labels"], theta, s.predicates))
            else:
                np.testing.assert_array_equal(it["rel_labels"], it["rule_labels"])
                seen_off += int(want.any())
        off = s.item(i, 37)
        assert not off["directional_defined"] and "rule_labels" not in off
    assert seen_off > 0


def test_directional_rule_puts_rule_labels_at_cardinal_frames(rule_benchmark, plain):
    s, r = ShardSet(rule_benchmark[2], "train"), ShardSet(rule_benchmark[2], "train", directional="rule")
    differ = 0
    for i in range(len(s)):
        for theta in (0, 90, 15):
            np.testing.assert_array_equal(r.item(i, theta)["rel_labels"], s.item(i, theta)["rule_labels"])
        differ += int(not np.array_equal(r.item(i, 90)["rel_labels"], s.item(i, 90)["rel_labels"]))
    assert differ > 0  # the rule at 90° is not Π_90 of the rule at 0°
    with pytest.raises(ShardError, match="no rule_labels"):
        ShardSet(plain, "train", directional="rule")
    plain_item = ShardSet(plain, "train").item(0, 15)
    assert not plain_item["directional_defined"] and "rule_labels" not in plain_item
    assert ShardSet(plain, "train").item(0, 90)["directional_defined"]


def test_rule_file_of_other_relationships_fails_its_scans(rule_benchmark, tmp_path):
    rscan, ssg, _ = rule_benchmark
    shutil.copytree(ssg, tmp_path / "ssg")
    body = json.loads((tmp_path / "ssg" / RULE_FILE).read_text())
    scan = next(s for s, rows in body["scans"].items() if rows)
    body["scans"][scan] = [[o, s, d] for s, o, d in body["scans"][scan]]  # subject and object swapped
    (tmp_path / "ssg" / RULE_FILE).write_text(json.dumps(body))
    m = pp.run(cfg(rscan, tmp_path / "ssg", tmp_path / "sh", tolerate_failures=True))
    failed = {f["scan"]: f["reason"] for f in m["failed"]}
    assert scan in failed and RULE_FILE in failed[scan] and "0° rule labels differ" in failed[scan]
    assert m["n_subgraphs"] > 0  # the other scans are there


def test_rule_file_without_a_scan_is_refused_before_writing(rule_benchmark, tmp_path):
    rscan, ssg, _ = rule_benchmark
    shutil.copytree(ssg, tmp_path / "ssg")
    body = json.loads((tmp_path / "ssg" / RULE_FILE).read_text())
    scan = sorted(body["scans"])[0]
    del body["scans"][scan]
    (tmp_path / "ssg" / RULE_FILE).write_text(json.dumps(body))
    with pytest.raises(JSONFormatError, match=f"scans\\['{scan}'\\] missing"):
        pp.run(cfg(rscan, tmp_path / "ssg", tmp_path / "sh"))
    assert not (tmp_path / "sh").exists()


def test_adding_the_file_redoes_the_shards(rule_benchmark, tmp_path):
    rscan, ssg, shards = rule_benchmark
    shutil.copytree(ssg, tmp_path / "ssg", ignore=shutil.ignore_patterns(RULE_FILE))
    pp.run(cfg(rscan, tmp_path / "ssg", tmp_path / "sh"))
    shutil.copyfile(ssg / RULE_FILE, tmp_path / "ssg" / RULE_FILE)
    m = pp.run(cfg(rscan, tmp_path / "ssg", tmp_path / "sh"))
    assert "rule_labels" in m and checksums(tmp_path / "sh") == checksums(shards)


def test_manifest_with_other_rule_layout_is_refused(rule_benchmark, tmp_path):
    shutil.copytree(rule_benchmark[2], tmp_path / "sh")
    path = tmp_path / "sh" / "manifest.json"
    m = json.loads(path.read_text())
    m["rule_labels"]["angles"] = [0, 30]
    path.write_text(json.dumps(m))
    with pytest.raises(ShardError, match="manifest.json: rule_labels = "):
        ShardSet(tmp_path / "sh", "train")


def test_inspect_says_whether_rule_labels_are_there(rule_benchmark, plain):
    from pipelines.inspect_shards import InspectConfig
    from pipelines.inspect_shards import run as inspect_run

    assert json.loads(inspect_run(InspectConfig(str(rule_benchmark[2]), as_json=True)))["rule_labels"] is True
    assert "the generator's rule at every 15°" in inspect_run(InspectConfig(str(rule_benchmark[2])))
    assert "no rule labels, as real data" in inspect_run(InspectConfig(str(plain)))


def test_rule_labels_agree_with_the_turned_points_at_every_angle(rule_benchmark):
    from oar_data.frames import sign_agrees

    s = ShardSet(rule_benchmark[2], "train")
    dep = [s.predicates.index(d) for d in DIRECTIONAL]
    checked = 0
    for i in range(len(s)):
        for theta in RULE_ANGLES:
            it = s.item(i, theta)  # points in frame θ, as the model sees them
            centre = it["points"].astype(np.float64).mean(axis=1)
            delta = (centre[it["edges"][:, 0]] - centre[it["edges"][:, 1]])[:, :2]
            for j, name in enumerate(DIRECTIONAL):
                rows = it["rule_labels"][:, dep[j]] == 1
                assert sign_agrees(name, delta[rows]).all(), (i, theta, name)
                checked += int(rows.sum())
    assert checked > 1000
