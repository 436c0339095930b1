"""read_manifest checks the keys and types its readers use; a hand-damaged manifest names manifest.json and the key."""
import json

import pytest

import pipelines.preprocess as pp
from oar_data.errors import ShardError
from oar_data.manifest import read_manifest
from oar_data.stream import ShardSet
from pipelines.inspect_shards import InspectConfig
from pipelines.inspect_shards import run as inspect_run


@pytest.fixture
def shards(tiny_dataset, tmp_path):
    rscan, ssg = tiny_dataset
    pp.run(pp.PreprocessConfig(rscan=str(rscan), ssg=str(ssg), out=str(tmp_path / "sh"), progress=False))
    return tmp_path / "sh"


def damage(root, edit) -> None:
    path = root / "manifest.json"
    m = json.loads(path.read_text())
    edit(m)
    path.write_text(json.dumps(m))


def drop(*keys):
    def edit(m):
        obj = m
        for k in keys[:-1]:
            obj = obj[k]
        del obj[keys[-1]]
    return edit


def put(value, *keys):
    def edit(m):
        obj = m
        for k in keys[:-1]:
            obj = obj[k]
        obj[keys[-1]] = value
    return edit


CASES = [
    (drop("shards", 0, "checksum"), r"shards\[0\]\.checksum missing: expected a sha256"),
    (put("abc", "shards", 0, "checksum"), r"shards\[0\]\.checksum = 'abc': expected a sha256"),
    (drop("config"), r"config missing: expected an object with the preprocessing config"),
    (put({"points": "128"}, "config"), r"config = \{'points': '128'\}: expected an object"),
    (put([], "config"), r"config = \[\]: expected an object"),
    (drop("config_hash"), r"config_hash missing"),
    (put(7, "classes"), r"classes = 7: expected a list of class names"),
    (put(["none", 3], "relationships"), r"relationships = \['none', 3\]: expected a list of predicate names"),
    (put(["train"], "splits"), r"splits = \['train'\]: expected \['train', 'validation'\]"),
    (put({}, "shards"), r"shards = \{\}: expected a list of shard records"),
    (put("shard", "shards", 0), r"shards\[0\]: expected a shard record"),
    (drop("shards", 0, "name"), r"shards\[0\]\.name missing"),
    (put("../../elsewhere", "shards", 0, "name"),
     r"shards\[0\]\.name = '\.\./\.\./elsewhere': expected a shard folder"),
    (put("3", "shards", 0, "S"), r"shards\[0\]\.S = '3': expected a count >= 0"),
    (put(True, "shards", 0, "K"), r"shards\[0\]\.K = True: expected a count >= 0"),
    (put(-1, "shards", 0, "E"), r"shards\[0\]\.E = -1: expected a count >= 0"),
    (drop("shards", 0, "bytes"), r"shards\[0\]\.bytes missing"),
    (put(["../x"], "shards", 0, "scans"), r"shards\[0\]\.scans = \['\.\./x'\]: expected a list of scan ids"),
    (drop("shards", 0, "split_counts"), r"shards\[0\]\.split_counts missing"),
    (put({"test": 3}, "shards", 0, "split_counts"), r"shards\[0\]\.split_counts = \{'test': 3\}: expected an object"),
    (put({"train": 1, "validation": 1}, "shards", 0, "split_counts"),
     r"shards\[0\]\.split_counts = \{'train': 1, 'validation': 1\}: expected counts adding up to S = 3"),
    (drop("schema_version"), r"schema version None: expected schema version 1"),
]


@pytest.mark.parametrize("edit, message", CASES)
def test_damaged_manifest_names_file_and_key(shards, edit, message):
    damage(shards, edit)
    for read in (read_manifest, lambda r: ShardSet(r, "validation"), lambda r: inspect_run(InspectConfig(str(r)))):
        with pytest.raises(ShardError, match=r"sh/manifest\.json: " + message):
            read(shards)


def test_two_records_of_one_shard_refused(shards):
    damage(shards, lambda m: m["shards"].append(dict(m["shards"][0])))
    with pytest.raises(ShardError, match=r"manifest\.json: shards\[1\]\.name = 'shard-00000\.zarr': expected a name"):
        read_manifest(shards)


def test_not_an_object_or_not_json(shards):
    (shards / "manifest.json").write_text("[1, 2]")
    with pytest.raises(ShardError, match=r"manifest\.json: top level: expected a JSON object"):
        read_manifest(shards)
    (shards / "manifest.json").write_text('{"schema_version": 1,')
    with pytest.raises(ShardError, match=r"manifest\.json: line 1 column \d+: .*expected valid JSON"):
        read_manifest(shards)


@pytest.mark.parametrize("edit, message", [
    (drop("n_edges"), r"n_edges missing: expected a count"),
    (put("many", "n_subgraphs"), r"n_subgraphs = 'many': expected a count"),
    (drop("label_consistency", "0"), r"KeyError: '0': expected the entries `oar preprocess` writes"),
    (put("x", "permutation", "0"), r"AttributeError: .*expected the entries"),
])
def test_inspect_names_damaged_keys(shards, edit, message):
    damage(shards, edit)
    with pytest.raises(ShardError, match=r"sh/manifest\.json: " + message):
        inspect_run(InspectConfig(str(shards)))
    read_manifest(shards)  # the readers' keys are intact


def test_intact_manifest_reads(shards):
    m = read_manifest(shards)
    assert m["shards"][0]["split_counts"] == {"train": 1, "validation": 2}
    assert "sub-graphs 3" in inspect_run(InspectConfig(str(shards)))
