"""Issue 36, round three of untrusted inputs, the data side: item 8 (a shard rewritten under `oar train`) and the low
items (a manifest that leaves shards out, `oar inspect` on a manifest holding NaN, HTML in a report's plan labels,
a full disk during `--report`)."""
from __future__ import annotations

import importlib
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from tiny_dataset import small_model

import pipelines.preprocess as pp
from oar_data.atomic import write_json
from oar_data.errors import ShardError
from oar_data.manifest import data_digest, read_manifest
from oar_data.shard_io import read_shard, write_shard

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "samples"


@pytest.fixture(scope="module")
def split_shards(tmp_path_factory) -> Path:
    """The shipped samples in shards of 0.2 MiB: the train split spans several shards. Tests copy it."""
    out = tmp_path_factory.mktemp("split") / "sh"
    pp.run(pp.PreprocessConfig(rscan=str(SAMPLES / "3RScan"), ssg=str(SAMPLES / "3DSSG_subset"), out=str(out),
                               shard_size_mb=0.2, progress=False))
    return out


def rewrite_train_shards(out: Path) -> None:
    """What a preprocess rerun with other inputs does to the folder: every shard holding train sub-graphs written
    anew (other points), then the manifest with their new checksums."""
    m = read_manifest(out)
    for sh in m["shards"]:
        if sh["split_counts"].get("train"):
            arrays = read_shard(out / sh["name"])
            arrays["obj_points"] = arrays["obj_points"] + np.float32(0.25)
            shutil.rmtree(out / sh["name"])
            sh["checksum"] = write_shard(out / sh["name"], arrays, m["config"]["points"], "zstd")["checksum"]
    write_json(out / "manifest.json", m, indent=1)


def test_train_stops_when_its_shards_are_rewritten_between_epochs(split_shards, tmp_path, monkeypatch):
    import pipelines.train as tr
    from pipelines.training.checkpoint import load

    shards = shutil.copytree(split_shards, tmp_path / "sh")
    m = read_manifest(shards)
    assert sum(1 for s in m["shards"] if s["split_counts"].get("train")) >= 2
    real = tr.end_epoch

    def rewritten_after_the_first(r, epoch, rec):
        real(r, epoch, rec)
        if epoch == 0:
            rewrite_train_shards(shards)

    monkeypatch.setattr(tr, "end_epoch", rewritten_after_the_first)
    cfg = tr.TrainConfig(shards=str(shards), out=str(tmp_path / "run"), epochs=3, warmup_epochs=1, progress=False,
                         precision="fp32")
    with pytest.raises(ShardError, match=r"shard-\d{5}\.zarr: checksum .*rewritten after this run read "
                                         r"manifest\.json"):
        tr.run(cfg, small_model())
    last = load(tmp_path / "run" / "last.pt")  # the epoch trained on the old data, named by the old digest
    assert last["epoch"] == 0 and last["shards_digest"] == data_digest(m) != data_digest(read_manifest(shards))


# ------------------------------------------------------------------ a manifest that leaves shards out


def edited_manifest(shards: Path, edit) -> None:
    path = shards / "manifest.json"
    m = json.loads(path.read_text())
    edit(m)
    path.write_text(json.dumps(m))


def leave_out(names: list[str]):
    return lambda m: m.update(shards=[s for s in m["shards"] if s["name"] not in names])


def test_manifest_listing_part_of_its_shards_refused_naming_the_others(split_shards, tmp_path):
    """Before: 4 of 6 accepted, and evaluate scored only their sub-graphs."""
    from oar_data.stream import ShardSet

    shards = shutil.copytree(split_shards, tmp_path / "sh")
    names = [s["name"] for s in read_manifest(shards)["shards"]]
    assert len(names) >= 4
    edited_manifest(shards, leave_out(names[-2:]))
    unlisted = rf"{re.escape(names[-2])}, {re.escape(names[-1])}"
    pattern = rf"sh/manifest\.json: shards: {len(names) - 2} listed; not {unlisted}: expected every shard the " \
              rf"folder holds \({len(names)}: "
    with pytest.raises(ShardError, match=pattern):
        read_manifest(shards)
    with pytest.raises(ShardError, match=pattern):
        ShardSet(shards, "validation")


def test_unlisted_shard_folder_refused_without_records(split_shards, tmp_path):
    """A folder copied without its records/: the shard folders themselves name what the manifest leaves out."""
    shards = shutil.copytree(split_shards, tmp_path / "sh")
    shutil.rmtree(shards / "records")
    first = read_manifest(shards)["shards"][0]["name"]
    edited_manifest(shards, leave_out([first]))
    with pytest.raises(ShardError, match=rf"manifest\.json: shards: \d+ listed; not {re.escape(first)}:"):
        read_manifest(shards)


def test_unlisted_record_of_a_written_shard_refused_when_its_folder_is_gone(split_shards, tmp_path):
    shards = shutil.copytree(split_shards, tmp_path / "sh")
    last = read_manifest(shards)["shards"][-1]["name"]
    shutil.rmtree(shards / last)
    edited_manifest(shards, leave_out([last]))
    with pytest.raises(ShardError, match=rf"not {re.escape(last)}: expected every shard the folder holds"):
        read_manifest(shards)


def test_shard_whose_scans_all_failed_is_not_asked_for(tiny_dataset, tmp_path):
    """Its record has no shard name and no folder: a complete folder, read as before."""
    from tiny_dataset import REF

    rscan, ssg = tiny_dataset
    shutil.move(rscan / REF, tmp_path / "away")  # shard 0's only scan fails
    m = pp.run(pp.PreprocessConfig(rscan=str(rscan), ssg=str(ssg), out=str(tmp_path / "sh"), shard_size_mb=1e-6,
                                   progress=False))
    assert json.loads((tmp_path / "sh" / "records" / "shard-00000.json").read_text())["name"] is None
    assert [s["name"] for s in read_manifest(tmp_path / "sh")["shards"]] == ["shard-00001.zarr"] == \
        [s["name"] for s in m["shards"]]


# ------------------------------------------------------------------ `oar inspect` on a manifest holding NaN


@pytest.mark.parametrize("as_json", [True, False])
@pytest.mark.parametrize("edit, key", [
    (lambda m: m["timing_s"].update(parse=float("nan")), r"timing_s\.parse = nan"),  # the case
    (lambda m: m["peak_rss_mb"].update(writing=float("inf")), r"peak_rss_mb\.writing = inf"),
    (lambda m: m["label_consistency"]["0"].update(overall=float("-inf")), r"label_consistency\.0\.overall = -inf"),
    (lambda m: m["failed"].append({"scan": "x", "reason": "r", "t": float("nan")}), r"failed\[0\]\.t = nan"),
])
def test_inspect_names_the_manifest_and_key_of_a_nan(tiny_shards, tmp_path, as_json, edit, key):
    """Before: `--json` said `<json>: a number that is NaN or infinite`, naming no file; the text showed nan."""
    from oar_data.errors import NonFiniteError
    from pipelines.inspect_shards import InspectConfig, run

    shards = shutil.copytree(tiny_shards, tmp_path / "sh")
    edited_manifest(shards, edit)  # json.dumps writes NaN / Infinity literals, as a hand edit would
    with pytest.raises(NonFiniteError, match=rf"^{re.escape(str(shards / 'manifest.json'))}: {key}: expected finite "
                                             r"numbers \(oar writes strict JSON"):
        run(InspectConfig(str(shards), as_json=as_json))


def test_inspect_json_of_a_good_manifest_unchanged(tiny_shards):
    from pipelines.inspect_shards import InspectConfig, run

    s = json.loads(run(InspectConfig(str(tiny_shards), as_json=True)))
    assert s["data_digest"] == data_digest(read_manifest(tiny_shards)) and s["n_shards"] == 1


# ------------------------------------------------------------------ `--report`: escaped, whole or not at all
HOSTILE = "</title><script>window.__pwned=1</script> <img src=x onerror=alert(1)>"


def work_copy(tiny_work, tmp_path: Path, edit=None) -> Path:
    """A copy of the tiny experiment's work folder, its experiment.json edited by ``edit`` (the plan it records)."""
    work = shutil.copytree(tiny_work[0], tmp_path / "work", ignore=shutil.ignore_patterns("report"))
    if edit is not None:
        rec = json.loads((work / "experiment.json").read_text())
        edit(rec["plan_data"])
        (work / "experiment.json").write_text(json.dumps(rec))
    return work


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("label", [HOSTILE, "<!--<script>", "a\n# heading [link](javascript:alert(1)) *b* | c"])
def test_report_escapes_the_plans_labels(tiny_work, tmp_path, label):
    """Before: results.md embedded a label's HTML as is."""
    import pipelines.experiment as ex

    work = work_copy(tiny_work, tmp_path, lambda plan: plan["rows"]["oar"].update(label=label))
    ex.report(str(work), str(tmp_path / "out"))
    md = (tmp_path / "out" / "results.md").read_text()
    line = next(x for x in md.splitlines() if x.startswith("- `oar`: "))
    assert "<" not in line and ">" not in line and "](" not in line.replace("\\](", "") and "\n" not in line
    if label == HOSTILE:
        assert line.startswith("- `oar`: &lt;/title&gt;&lt;script&gt;window.\\_\\_pwned=1&lt;/script&gt; &lt;img ")
    assert "<script" not in md and "<img" not in md and "<!--" not in md


def test_report_escapes_the_published_rows_name_and_source(tiny_work, tmp_path):
    import pipelines.experiment as ex

    def edit(plan):
        plan["published"]["source"] = "<b>paper</b>"
        for table in plan["published"].values():
            if isinstance(table, dict):
                for entry in table.values():
                    entry["name"] = HOSTILE + " | cell"

    ex.report(str(work_copy(tiny_work, tmp_path, edit)), str(tmp_path / "out"))
    md = (tmp_path / "out" / "results.md").read_text()
    assert "↳ &lt;b&gt;paper&lt;/b&gt;: &lt;/title&gt;" in md and "\\| cell" in md
    assert "<script" not in md and "<b>" not in md


def test_full_disk_during_report_leaves_the_earlier_one_whole(tiny_work, tmp_path, monkeypatch):
    """Before: results/ partly replaced, results.md of the earlier report beside it."""
    import errno

    import pipelines.experiment as ex
    from oar_data.errors import DiskFullError

    work, out = work_copy(tiny_work, tmp_path), tmp_path / "out"
    ex.report(str(work), str(out))
    before = snapshot(out)
    real, calls = Path.write_text, []

    for n in (1, 3):  # the first file written into the new results/, and one after others
        def full(self, text, *a, n=n, **k):
            if "results.tmp" in self.parts:
                calls.append(self)
                if len(calls) >= n:  # half of it written, then the disk is full
                    real(self, text[:len(text) // 2], *a, **k)
                    raise OSError(errno.ENOSPC, "No space left on device")
            return real(self, text, *a, **k)

        calls.clear()
        monkeypatch.setattr(Path, "write_text", full)
        with pytest.raises(DiskFullError, match=rf"{re.escape(str(out / 'results'))}/[\w./-]+: writing"):
            ex.report(str(work), str(out))
        monkeypatch.undo()
        assert snapshot(out) == before and not list(out.glob("*.tmp")) and not (out / ".lock").exists()


def test_failed_plot_and_failed_results_md_leave_the_earlier_report(tiny_work, tmp_path, monkeypatch):
    import errno
    from pathlib import Path as P

    import pipelines.experiment as ex
    report = importlib.import_module("pipelines.experiment.report")  # the package's `report` is the function
    from oar_data.errors import DiskFullError

    work, out = work_copy(tiny_work, tmp_path), tmp_path / "out"
    ex.report(str(work), str(out))
    before = snapshot(out)

    def no_space(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    with monkeypatch.context() as m:
        m.setattr(report, "plot_for", no_space)
        with pytest.raises(DiskFullError):
            ex.report(str(work), str(out))
    assert snapshot(out) == before and not list(out.glob("*.tmp"))
    real = P.write_text
    with monkeypatch.context() as m:  # results.md, the last file written
        m.setattr(P, "write_text", lambda self, *a, **k: no_space() if self.name == "results.md.tmp" else
                  real(self, *a, **k))
        with pytest.raises(DiskFullError, match=r"out/results\.md: writing"):
            ex.report(str(work), str(out))
    assert snapshot(out) == before and not list(out.glob("*.tmp"))


def test_report_replaces_results_whole_but_never_a_users_file(tiny_work, tmp_path):
    import pipelines.experiment as ex
    from oar_data.errors import FolderError

    work, out = work_copy(tiny_work, tmp_path), tmp_path / "out"
    ex.report(str(work), str(out))
    assert not (out / "results" / "curves.png").exists()  # no training here recorded curves
    (out / "results" / "curves.png").write_bytes(b"an earlier report's curves")  # not in this report: removed
    (out / "results" / "summary.json.tmp").write_text("left by a kill -9")
    ex.report(str(work), str(out))
    assert not (out / "results" / "curves.png").exists() and not (out / "results" / "summary.json.tmp").exists()
    (out / "results" / "notes.txt").write_text("mine\n")
    before = snapshot(out)
    with pytest.raises(FolderError, match=r"results/notes\.txt: not a file `oar experiment --report` writes"):
        ex.report(str(work), str(out))
    assert snapshot(out) == before
