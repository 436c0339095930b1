"""`oar export-graphs` on bad input: it refuses before writing anything, and writes all of its outputs or none."""
import errno
import json
import shutil
from pathlib import Path

import pytest
from tiny_dataset import RESCAN

from oar_data.errors import DiskFullError, JSONFormatError, OARDataError, ShardError
from pipelines.common.errors import CheckpointError
from pipelines.export_graphs import ExportConfig, run


def listing(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def export_cfg(checkpoint, shards, out, **kw) -> ExportConfig:
    return ExportConfig(checkpoint=str(checkpoint), shards=str(shards), out=str(out), progress=False, **kw)


@pytest.fixture
def shards_copy(tiny_shards, tmp_path):
    """A copy of the tiny shards whose manifest.json a test may edit (the scan names are outside the checksums)."""
    return Path(shutil.copytree(tiny_shards, tmp_path / "shards"))


def edit_manifest(shards: Path, change) -> Path:
    path = shards / "manifest.json"
    m = json.loads(path.read_text())
    change(m)
    path.write_text(json.dumps(m))
    return path


def rename_rescan(shards: Path, bad: str) -> tuple[Path, int]:
    """manifest.json with the validation scan's id replaced by ``bad``; returns (manifest path, its list index)."""
    k = json.loads((shards / "manifest.json").read_text())["shards"][0]["scans"].index(RESCAN)
    return edit_manifest(shards, lambda m: m["shards"][0]["scans"].__setitem__(k, bad)), k


def lenient_manifest_reader(monkeypatch):
    """The shard reader takes manifest.json as it is (as an older oar's did): export's own checks must hold."""
    import oar_data.stream

    monkeypatch.setattr(oar_data.stream, "read_manifest", lambda root: json.loads((Path(root) / "manifest.json")
                                                                                  .read_text()))


def no_output(out: Path) -> None:
    names = listing(out) if out.exists() else []
    assert not [n for n in names if n.startswith("graphs") or ".tmp" in n or n.endswith(".png")], names


# ----------------------------------------------------------------------------------------------- names and paths
@pytest.mark.parametrize("bad", ["../../../x", "ABSOLUTE"])
def test_scan_ids_that_would_leave_out_are_refused_before_anything_is_written(tiny_checkpoint, shards_copy, tmp_path,
                                                                            bad):
    bad = str(tmp_path / "elsewhere" / "x") if bad == "ABSOLUTE" else bad
    manifest, k = rename_rescan(shards_copy, bad)
    before = listing(tmp_path)
    with pytest.raises(OARDataError) as e:
        run(export_cfg(tiny_checkpoint, shards_copy, tmp_path / "deep" / "a" / "out", pictures=True))
    assert str(e.value).startswith(f"{manifest}: shards[0].scans")  # the manifest reader's check, or export's
    assert listing(tmp_path) == before  # no picture outside --out, no --out folder either


@pytest.mark.parametrize("bad", ["../../../x", "ABSOLUTE", "a/b", ".."])
def test_export_checks_the_scan_ids_itself_whatever_read_the_manifest(tiny_checkpoint, shards_copy, tmp_path,
                                                                     monkeypatch, bad):
    bad = str(tmp_path / "elsewhere" / "x") if bad == "ABSOLUTE" else bad
    manifest, k = rename_rescan(shards_copy, bad)
    lenient_manifest_reader(monkeypatch)
    before = listing(tmp_path)
    with pytest.raises(JSONFormatError) as e:
        run(export_cfg(tiny_checkpoint, shards_copy, tmp_path / "deep" / "a" / "out", pictures=True))
    assert str(e.value).startswith(f"{manifest}: shards[0].scans[{k}] = {bad!r}: expected a scan id")
    assert listing(tmp_path) == before


def test_a_subgraph_listed_twice_is_refused_before_anything_is_written(tiny_checkpoint, shards_copy, tmp_path):
    """A second shard record for a copy of the shard: checksums match, every sub-graph name occurs twice."""
    shutil.copytree(shards_copy / "shard-00000.zarr", shards_copy / "shard-00001.zarr")
    manifest = edit_manifest(shards_copy, lambda m: m["shards"].append(m["shards"][0] | {"name": "shard-00001.zarr"}))
    before = listing(tmp_path)
    with pytest.raises(ShardError) as e:
        run(export_cfg(tiny_checkpoint, shards_copy, tmp_path / "out"))
    msg = str(e.value)
    assert msg.startswith(f"{manifest}: sub-graph {RESCAN}_1 (scan {RESCAN}, number 1) at shard-00000.zarr")
    assert "at shard-00001.zarr" in msg and "expected each (scan, sub-graph number) once in a split" in msg
    assert listing(tmp_path) == before


def test_a_scan_index_beyond_the_manifests_scan_list_is_refused(tiny_checkpoint, shards_copy, tmp_path):
    shutil.rmtree(shards_copy / "records")  # with them, the list is checked against its record first
    edit_manifest(shards_copy, lambda m: m["shards"][0]["scans"].__setitem__(slice(None), [m["shards"][0]["scans"][0]]))
    before = listing(tmp_path)
    with pytest.raises(ShardError) as e:
        run(export_cfg(tiny_checkpoint, shards_copy, tmp_path / "out"))
    assert str(e.value).startswith(f"{shards_copy / 'shard-00000.zarr'}: sg_scan[")
    assert "expected an index into the 1 scans manifest.json lists for shard-00000.zarr" in str(e.value)
    assert listing(tmp_path) == before


def test_a_negative_subgraph_number_is_refused_before_anything_is_written(tiny_checkpoint, shards_copy, tmp_path):
    import zarr

    zarr.open_group(shards_copy / "shard-00000.zarr", mode="r+")["sg_number"][...] = -1
    before = listing(tmp_path)
    with pytest.raises(ShardError) as e:
        run(export_cfg(tiny_checkpoint, shards_copy, tmp_path / "out"))
    assert str(e.value).startswith(f"{shards_copy / 'shard-00000.zarr'}: sg_number[")
    assert str(e.value).endswith("= -1: expected a sub-graph number >= 0")
    assert listing(tmp_path) == before


def test_an_output_folder_that_leads_outside_out_is_refused(tiny_checkpoint, tiny_shards, tmp_path):
    """out/pictures a symlink to another folder: the pictures would land there."""
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "pictures").symlink_to(tmp_path / "elsewhere")
    before = listing(tmp_path)
    with pytest.raises(ValueError) as e:
        run(export_cfg(tiny_checkpoint, tiny_shards, tmp_path / "out", pictures=True))
    assert str(e.value).startswith(f"{tmp_path / 'out' / 'pictures' / '0'}: resolves to {tmp_path / 'elsewhere' / '0'}")
    assert str(e.value).endswith(f"expected a path inside --out {tmp_path / 'out'}")
    assert listing(tmp_path) == before


# ----------------------------------------------------------------------------------------------- checkpoint
def test_a_checkpoint_of_another_class_order_is_refused_before_anything_is_written(tiny_checkpoint, tiny_shards,
                                                                                  tmp_path):
    """Same predicates, classes reversed: the old predicate-only check let it through (class ids mean others)."""
    import torch

    ck = torch.load(tiny_checkpoint, map_location="cpu", weights_only=False)
    ck["classes"] = list(reversed(ck["classes"]))
    ck.pop("numpy_rng", None)  # plain dicts, lists and tensors only: loads with weights_only either way
    bad = tmp_path / "reversed.pt"
    torch.save(ck, bad)
    with pytest.raises(CheckpointError) as e:
        run(export_cfg(bad, tiny_shards, tmp_path / "out"))
    assert str(e.value).startswith(f"{bad}: classes[0] = {ck['classes'][0]!r}: expected")
    assert str(Path(tiny_shards) / "manifest.json") in str(e.value)
    assert listing(tmp_path) == ["reversed.pt"]


# ----------------------------------------------------------------------------------------------- all or nothing
def interrupt_at(monkeypatch, theta) -> None:
    """Ctrl-C while the sub-graphs of frame ``theta`` are read (a later frame than the first)."""
    from oar_data.stream import ShardSet

    item = ShardSet.item

    def interrupted(self, i, t=0):
        if t == theta:
            raise KeyboardInterrupt
        return item(self, i, t)

    monkeypatch.setattr(ShardSet, "item", interrupted)


def test_an_interrupted_export_leaves_no_output_and_no_temporary(tiny_checkpoint, tiny_shards, tmp_path,
                                                                 monkeypatch):
    interrupt_at(monkeypatch, 90)
    out = tmp_path / "new"
    with pytest.raises(KeyboardInterrupt):
        run(export_cfg(tiny_checkpoint, tiny_shards, out, frames="0,90", pictures=True))
    assert not out.exists()  # not even the folders it made

    old = tmp_path / "old"  # an earlier export's files stay as they were
    (old / "pictures" / "0").mkdir(parents=True)
    (old / "graphs_0.json").write_text('{"scans": []}')
    (old / "pictures" / "0" / "mine.png").write_bytes(b"old")
    with pytest.raises(KeyboardInterrupt):
        run(export_cfg(tiny_checkpoint, tiny_shards, old, frames="0,90", pictures=True))
    assert listing(old) == ["graphs_0.json", "pictures", "pictures/0", "pictures/0/mine.png"]
    assert (old / "graphs_0.json").read_text() == '{"scans": []}'


def test_outputs_appear_only_when_the_whole_export_is_complete(tiny_checkpoint, tiny_shards, tmp_path, monkeypatch):
    """The first frame's files are still under temporary names while the second frame is predicted."""
    from oar_data.stream import ShardSet

    out, seen = tmp_path / "out", []
    item = ShardSet.item

    def watching(self, i, t=0):
        if t == 90 and not seen:
            seen.append(listing(out))
        return item(self, i, t)

    monkeypatch.setattr(ShardSet, "item", watching)
    written = run(export_cfg(tiny_checkpoint, tiny_shards, out, frames="0,90", pictures=True))
    assert seen and not [n for n in seen[0]
                         if not n.endswith(".tmp") and ".tmp/" not in n and n not in ("pictures", ".lock")]
    assert sorted(Path(p).name for p in written["json"].values()) == ["graphs_0.json", "graphs_90.json"]
    assert not [n for n in listing(out) if ".tmp" in n]


def enospc() -> OSError:
    return OSError(errno.ENOSPC, "No space left on device")


def test_a_full_disk_while_writing_the_json_leaves_nothing(tiny_checkpoint, tiny_shards, tmp_path, monkeypatch):
    import pipelines.export_graphs as export_graphs

    def dump(obj, f, **kwargs):
        f.write('{"scans": [')  # some bytes reach the file, then the disk is full
        raise enospc()

    monkeypatch.setattr(export_graphs.json, "dump", dump)
    out = tmp_path / "out"
    with pytest.raises(DiskFullError) as e:
        run(export_cfg(tiny_checkpoint, tiny_shards, out, frames="0,90"))
    assert str(e.value).startswith(f"{out / 'graphs_0.json'}: writing: expected free disk space")
    no_output(out)


def test_a_full_disk_while_writing_the_h5_leaves_nothing(tiny_checkpoint, tiny_shards, tmp_path, monkeypatch):
    import h5py

    create, calls = h5py.Group.create_dataset, []

    def create_dataset(self, *args, **kwargs):
        calls.append(1)
        if len(calls) > 8:  # the first sub-graph's arrays are in the file, then the disk is full
            raise enospc()
        return create(self, *args, **kwargs)

    monkeypatch.setattr(h5py.Group, "create_dataset", create_dataset)
    out = tmp_path / "out"
    with pytest.raises(DiskFullError) as e:
        run(export_cfg(tiny_checkpoint, tiny_shards, out, frames="0,90"))
    assert len(calls) == 9
    assert str(e.value).startswith(f"{out / 'graphs.h5'}: writing: expected free disk space")
    no_output(out)


def full_disk_savefig(monkeypatch) -> None:
    from matplotlib.figure import Figure

    def savefig(self, fname, **kwargs):
        Path(fname).write_bytes(b"\x89PNG\r\n\x1a\n")
        raise enospc()

    monkeypatch.setattr(Figure, "savefig", savefig)


def test_a_full_disk_while_drawing_a_picture_leaves_nothing(tiny_checkpoint, tiny_shards, tmp_path, monkeypatch):
    full_disk_savefig(monkeypatch)
    out = tmp_path / "out"
    with pytest.raises(DiskFullError) as e:
        run(export_cfg(tiny_checkpoint, tiny_shards, out, frames="0,90", pictures=True))
    assert str(e.value).startswith(f"{out / 'pictures'}") and f"{RESCAN}_1.png: writing" in str(e.value)
    no_output(out)


# ----------------------------------------------------------------------------------------------- evaluate's files
@pytest.fixture(scope="module")
def evaluation(tiny_checkpoint, tiny_shards):
    from pipelines.evaluate import EvaluateConfig
    from pipelines.evaluate import run as evaluate

    return evaluate(EvaluateConfig(checkpoints=(str(tiny_checkpoint),), shards=str(tiny_shards), frames=(0, 90),
                                   threads=1, progress=False))


def test_evaluate_report_a_full_disk_on_metrics_json_names_it_and_leaves_no_temporary(evaluation, tmp_path,
                                                                                      monkeypatch):
    from pipelines.reports.evaluate_report import write_outputs

    def write_text(self, text, encoding=None, errors=None, newline=None):
        with open(self, "w", encoding=encoding) as f:
            f.write(text[:10])
        raise enospc()

    monkeypatch.setattr(Path, "write_text", write_text)
    with pytest.raises(DiskFullError) as e:
        write_outputs(evaluation, tmp_path)
    assert str(e.value).startswith(f"{tmp_path / 'metrics.json'}: writing: expected free disk space")
    assert listing(tmp_path) == []


def test_evaluate_report_a_full_disk_on_a_png_names_it_and_leaves_no_temporary(evaluation, tmp_path, monkeypatch):
    from pipelines.reports.evaluate_report import write_outputs

    full_disk_savefig(monkeypatch)
    with pytest.raises(DiskFullError) as e:
        write_outputs(evaluation, tmp_path)
    assert str(e.value).startswith(f"{tmp_path / 'overall_r50.png'}: writing: expected free disk space")
    assert listing(tmp_path) == []  # all outputs or none, no .tmp
