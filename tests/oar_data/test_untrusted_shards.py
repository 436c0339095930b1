"""Issue #21 on shard folders: a manifest checked against its records, only regular files read, every JSON read
through the one named reader (cases 9, 10, 11)."""
from __future__ import annotations

import json
import os
import shutil
import threading

import pytest

import pipelines.preprocess as pp
from oar_data.errors import ShardError
from oar_data.manifest import read_manifest
from oar_data.stream import ShardSet


@pytest.fixture
def shards(tiny_dataset, tmp_path):
    rscan, ssg = tiny_dataset
    out = tmp_path / "sh"
    pp.run(pp.PreprocessConfig(rscan=str(rscan), ssg=str(ssg), out=str(out), progress=False))
    return out


def edit(path, change) -> None:
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))


def test_a_reversed_scan_list_in_the_manifest_is_refused(shards):
    edit(shards / "manifest.json", lambda m: m["shards"][0]["scans"].reverse())
    assert len(json.loads((shards / "manifest.json").read_text())["shards"][0]["scans"]) == 2
    with pytest.raises(ShardError, match=r"manifest\.json: shards\[0\]\.scans: expected the scan list of .*records/"
                                         r"shard-00000\.json"):
        read_manifest(shards)


def test_a_fifo_in_place_of_a_chunk_is_refused_without_hanging(shards):
    chunk = shards / "shard-00000.zarr" / "sg_split" / "c" / "0"
    chunk.unlink()
    os.mkfifo(chunk)
    error = []

    def open_set():
        try:
            ShardSet(shards, "validation")
        except ShardError as e:
            error.append(e)

    t = threading.Thread(target=open_set, daemon=True)
    t.start()
    t.join(30)
    assert not t.is_alive(), "reading the shard blocked on a FIFO"
    assert error and "sg_split/c/0: not a regular file" in str(error[0])


@pytest.mark.parametrize("where", ["manifest.json", "records/shard-00000.json", "config.json"])
@pytest.mark.parametrize("text", ["[" * 100_000 + "]" * 100_000, '{"a": ' + "9" * 5000 + "}"])
def test_hostile_json_in_a_shard_folder_is_named(shards, where, text):
    (shards / where).write_text(text)
    with pytest.raises(ShardError, match=rf"sh/{where.replace('.', '[.]')}: "):
        if where == "manifest.json":
            read_manifest(shards)
        else:
            pp.run(pp.PreprocessConfig(rscan=str(shards.parent / "3RScan"), ssg=str(shards.parent / "3DSSG_subset"),
                                       out=str(shards), progress=False))


def test_a_record_with_failed_null_is_not_taken_for_ours(shards):
    edit(shards / "records" / "shard-00000.json", lambda r: r.update(failed=None))
    with pytest.raises(ShardError, match=r"records/shard-00000\.json: not a record `oar preprocess` writes"):
        pp.run(pp.PreprocessConfig(rscan=str(shards.parent / "3RScan"), ssg=str(shards.parent / "3DSSG_subset"),
                                   out=str(shards), progress=False))


def test_a_folder_copied_without_records_still_reads(shards):
    shutil.rmtree(shards / "records")
    assert read_manifest(shards)["shards"]
