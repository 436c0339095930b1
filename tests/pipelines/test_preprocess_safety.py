"""preprocess on a user's disk: folders it did not write, its lock, a full disk, duplicated sub-graphs, bad sizes."""
import errno
import json
import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner
from shard_helpers import cfg, checksums
from tiny_dataset import REF, RESCAN

import pipelines.preprocess as pp
from oar_data.errors import DiskFullError, FolderError, JSONFormatError, ShardError
from oar_data.schema import ARRAYS
from pipelines.inputs.preprocess_plan import BYTES_PER_EDGE, BYTES_PER_OBJECT, row_bytes

ROOT = Path(__file__).resolve().parents[2]


def listing(folder: Path) -> dict[str, bytes | None]:
    """Every path under ``folder`` with its bytes (None for a folder)."""
    return {p.relative_to(folder).as_posix(): (None if p.is_dir() else p.read_bytes()) for p in folder.rglob("*")}


def user_folder(out: Path) -> None:
    """The issue's folder: the user's own manifest.json, a record-like JSON and a file in a shard-named folder."""
    (out / "records").mkdir(parents=True)
    (out / "manifest.json").write_text('{"mine": true}')
    (out / "records" / "shard-00000.json").write_text('{"my": "notes"}')
    (out / "shard-00003.zarr").mkdir()
    (out / "shard-00003.zarr" / "important.txt").write_text("keep me")


def test_folder_not_written_by_oar_refused_and_untouched(tiny_dataset, tmp_path):
    out = tmp_path / "mine"
    user_folder(out)
    before = listing(out)
    with pytest.raises(ShardError, match=r"mine: holds manifest\.json, records, shard-00003\.zarr and no config\.json "
                                         r"of `oar preprocess`: expected an empty folder, or one that `oar preprocess` "
                                         r"wrote .*choose a new --out"):
        pp.run(cfg(*tiny_dataset, out))
    assert listing(out) == before  # not even a .lock


def test_cli_refusal_is_one_line(tiny_dataset, tmp_path):
    from cli import main

    out = tmp_path / "mine"
    user_folder(out)
    rscan, ssg = tiny_dataset
    r = CliRunner().invoke(main, ["preprocess", "--rscan", str(rscan), "--ssg", str(ssg), "--out", str(out)])
    assert r.exit_code == 1 and "Traceback" not in r.output
    assert r.output.startswith(f"Error: {out}: holds manifest.json") and "no config.json" in r.output


@pytest.mark.parametrize("text, message", [
    ("not json", r"config\.json: line 1 column 1: Expecting value: expected the config\.json stamp `oar preprocess` "
                 r"writes .*choose a new --out"),
    ('{"fingerprint": "0123456789abcdef", "config": {"points": 128}}',
     r"config\.json: not a stamp of `oar preprocess` \(its fingerprint is not that of its config\)"),
    ('["a", "list"]', r"config\.json: not a stamp of `oar preprocess`"),
])
def test_config_json_not_ours_named(tiny_dataset, tmp_path, text, message):
    out = tmp_path / "sh"
    out.mkdir()
    (out / "config.json").write_text(text)
    with pytest.raises(ShardError, match=message):
        pp.run(cfg(*tiny_dataset, out))
    assert listing(out) == {"config.json": text.encode()}


def test_config_json_that_is_a_folder_named(tiny_dataset, tmp_path):
    (tmp_path / "sh" / "config.json").mkdir(parents=True)
    with pytest.raises(ShardError, match=r"sh/config\.json: not a plain file"):
        pp.run(cfg(*tiny_dataset, tmp_path / "sh"))


def shrink_to_one_shard(ssg: Path) -> None:
    """After this, a run with shard_size_mb=1e-6 plans one shard instead of two: shard 1 and its record are stale."""
    (ssg / "relationships_train.json").write_text(json.dumps({"scans": []}))


def test_foreign_file_in_a_stale_shard_refused_not_deleted(tiny_dataset, tmp_path):
    rscan, ssg = tiny_dataset
    out = tmp_path / "sh"
    pp.run(cfg(rscan, ssg, out, shard_size_mb=1e-6))
    (out / "shard-00001.zarr" / "important.txt").write_text("keep me")
    shrink_to_one_shard(ssg)
    before = listing(out)
    with pytest.raises(ShardError, match=r"sh/shard-00001\.zarr/important\.txt: not written by `oar preprocess` \(in "
                                         r"shard folder shard-00001\.zarr\): expected only zarr's files .*nothing was "
                                         r"deleted"):
        pp.run(cfg(rscan, ssg, out, shard_size_mb=1e-6))
    assert listing(out) == before


def test_foreign_file_in_a_shard_to_redo_refused_not_deleted(tiny_dataset, tmp_path):
    rscan, ssg = tiny_dataset
    out = tmp_path / "sh"
    pp.run(cfg(rscan, ssg, out))
    (out / "shard-00000.zarr" / "obj_points" / "c" / "notes").mkdir()
    (out / "records" / "shard-00000.json").unlink()  # so shard 0 is redone
    with pytest.raises(ShardError, match=r"sh/shard-00000\.zarr/obj_points/c/notes: not written by"):
        pp.run(cfg(rscan, ssg, out))
    assert (out / "shard-00000.zarr" / "obj_points" / "c" / "notes").is_dir()


@pytest.mark.parametrize("text", ['{"my": "notes"}', "not json", '{"inputs": 1, "name": "../x", "scans": [], '
                                                                 '"failed": []}'])
def test_record_not_ours_refused_not_deleted(tiny_dataset, tmp_path, text):
    rscan, ssg = tiny_dataset
    out = tmp_path / "sh"
    pp.run(cfg(rscan, ssg, out))
    (out / "records" / "shard-00005.json").write_text(text)  # stale: the plan has one shard
    with pytest.raises(ShardError, match=r"sh/records/shard-00005\.json: not a record `oar preprocess` writes"):
        pp.run(cfg(rscan, ssg, out))
    assert (out / "records" / "shard-00005.json").read_text() == text


def test_stale_shards_records_and_temporaries_of_ours_removed_the_users_files_kept(tiny_dataset, tmp_path):
    rscan, ssg = tiny_dataset
    out = tmp_path / "sh"
    pp.run(cfg(rscan, ssg, out, shard_size_mb=1e-6))
    fresh = pp.run(cfg(rscan, ssg, tmp_path / "fresh", shard_size_mb=1e-6))
    (out / "notes.txt").write_text("mine")
    (out / "records" / "README").write_text("mine")
    (out / "shard-00007.zarr.tmp" / "obj_ptr" / "c").mkdir(parents=True)  # a killed run's leftovers
    (out / "shard-00007.zarr.tmp" / "obj_ptr" / "c" / "0.0123456789abcdef0123456789abcdef.partial").write_bytes(b"x")
    (out / "records" / "shard-00007.json.tmp").write_text('{"inputs": "trunc')
    (out / "manifest.json.tmp").write_text("{")
    m = pp.run(cfg(rscan, ssg, out, shard_size_mb=1e-6))
    assert checksums(out) == [s["checksum"] for s in fresh["shards"]] and len(m["shards"]) == 2
    assert sorted(p.name for p in out.iterdir()) == ["config.json", "manifest.json", "notes.txt", "records",
                                                     "shard-00000.zarr", "shard-00001.zarr"]
    assert sorted(p.name for p in (out / "records").iterdir()) == ["README", "shard-00000.json", "shard-00001.json"]


DISK_FULL_FILES = ["config.json", "records/shard-00000.json", "manifest.json"]


@pytest.mark.parametrize("name", DISK_FULL_FILES)
def test_full_disk_while_writing_json_names_the_file(tiny_dataset, tmp_path, monkeypatch, name):
    out = tmp_path / "sh"
    real = Path.write_text

    def write_text(self, data, *a, **kw):
        if self == out / (name + ".tmp"):
            real(self, data[:len(data) // 2], *a, **kw)
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(self, data, *a, **kw)

    monkeypatch.setattr(Path, "write_text", write_text)
    with pytest.raises(DiskFullError, match=rf"sh/{name}: writing: expected free disk space"):
        pp.run(cfg(*tiny_dataset, out))
    assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")] and not (out / name).exists()


def test_full_disk_while_writing_a_shard_names_it(tiny_dataset, tmp_path, monkeypatch):
    import oar_data.shard_io as shard_io

    real, calls = shard_io.write_file, []

    def write_file(path, data):
        calls.append(path)
        if len(calls) < 6:
            return real(path, data)
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "wb") as f:  # the lowest write gets some of its bytes onto the disk, then the disk is full
            f.write(data[:10])
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(shard_io, "write_file", write_file)
    out = tmp_path / "sh"
    with pytest.raises(DiskFullError, match=r"sh/shard-00000\.zarr: writing: expected free disk space"):
        pp.run(cfg(*tiny_dataset, out))
    assert sorted(p.name for p in out.iterdir()) == ["config.json", "records"]
    monkeypatch.setattr(shard_io, "write_file", real)
    pp.run(cfg(*tiny_dataset, out))  # space freed: the rerun completes
    assert len(checksums(out)) == 1


HOLDER = """
import sys
from pathlib import Path
sys.path.insert(0, {root!r})
from oar_data.folders import folder_lock
with folder_lock(Path({out!r}), "oar preprocess"):
    print("locked", flush=True)
    sys.stdin.read()
"""


def test_second_run_on_a_locked_folder_refused_until_the_holder_dies(tiny_dataset, tmp_path):
    out = tmp_path / "sh"
    out.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", HOLDER.format(root=str(ROOT), out=str(out))],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline() == "locked\n"
        with pytest.raises(FolderError, match=rf"sh/\.lock: held by `oar preprocess`, pid {holder.pid} on .+, since "
                                              rf"\d{{4}}-\d\d-\d\d \d\d:\d\d:\d\d.*: expected no other oar command "
                                              rf"writing this folder \(oar preprocess writes here only alone\): that "
                                              rf"run must finish first"):
            pp.run(cfg(*tiny_dataset, out))
        assert sorted(p.name for p in out.iterdir()) == [".lock"]  # nothing written
    finally:
        os.kill(holder.pid, signal.SIGKILL)  # the kernel releases a dead process's lock
        holder.wait()
    m = pp.run(cfg(*tiny_dataset, out))
    assert m["n_subgraphs"] == 3
    assert not (out / ".lock").exists()  # removed by the run that held it


@pytest.mark.parametrize("where", ["one file", "train and validation"])
def test_duplicated_subgraph_refused_before_any_work(tiny_dataset, tmp_path, where):
    rscan, ssg = tiny_dataset
    val = json.loads((ssg / "relationships_validation.json").read_text())
    if where == "one file":
        val["scans"].append(val["scans"][1])
        first, scan, number, k = "relationships_validation.json", RESCAN, 2, 2
    else:
        val["scans"].append(json.loads((ssg / "relationships_train.json").read_text())["scans"][0])
        first, scan, number, k = "relationships_train.json", REF, 1, 2
    (ssg / "relationships_validation.json").write_text(json.dumps(val))
    with pytest.raises(JSONFormatError, match=rf"relationships_validation\.json: scans\[{k}\] \(scan {scan}, split "
                                              rf"{number}\): expected each sub-graph \(scan, split\) once; it is also "
                                              rf"scans\[\d\] of .*{first}"):
        pp.run(cfg(rscan, ssg, tmp_path / "sh"))
    assert not (tmp_path / "sh").exists()


@pytest.mark.parametrize("size", [math.nan, math.inf, -math.inf])
def test_shard_size_not_finite_refused(tmp_path, size):
    with pytest.raises(ValueError, match=rf"shard_size_mb = {size}; expected a finite positive size in MiB"):
        cfg(tmp_path, tmp_path, tmp_path / "sh", shard_size_mb=size)


def test_size_estimate_constants_follow_the_schema():
    assert (BYTES_PER_OBJECT, BYTES_PER_EDGE) == (12, 26 + 4 + 4 * 17 + 4 * 4 * (7 + 11))
    assert row_bytes("K", False) == 2 + 4 + 4 * 6  # obj_class, obj_instance, obj_eta: the estimate keeps 28
    assert {a.name for a in ARRAYS if a.axis in ("K", "E") and not a.optional} == {
        "obj_class", "obj_instance", "obj_points", "obj_eta", "edge_pairs", "edge_labels", "d_ind", "d_dep", "d_uni"}
    assert [a.name for a in ARRAYS if a.optional] == ["rule_dir"]  # not in the estimate: shards cut as without it


def test_comments_cite_no_file_outside_the_repository():
    for path in (*(ROOT / "pipelines").rglob("preprocess*.py"), ROOT / "oar_data" / "shard_io.py"):
        text = path.read_text()
        assert "formats.md" not in text and "measured-facts" not in text, path
