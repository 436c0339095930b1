"""Issue #21 on options and small inputs: out-of-range numbers named by option or file, an empty --format, a
semseg.v2.json naming one object twice (cases 15, 16, 18, 20)."""
from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from tiny_dataset import OBJECTS, REF, scene_mesh

from cli import main
from oar_data.errors import InstanceError, JSONFormatError
from oar_data.rscan import read_semseg
from pipelines.export_graphs import ExportConfig
from pipelines.predict_scan import PredictConfig
from pipelines.predict_scan import run as predict


@pytest.mark.parametrize("option", ["--threads", "--seed"])
def test_huge_threads_or_seed_is_a_usage_error_naming_the_option(tiny_shards, tmp_path, option):
    out = tmp_path / "run"
    r = CliRunner().invoke(main, ["train", "--shards", str(tiny_shards), "--out", str(out), "--epochs", "1",
                                  option, str(2**70)])
    assert r.exit_code == 2 and f"Invalid value for '{option}'" in r.output, r.output
    assert not out.exists()


@pytest.mark.parametrize("formats", [",", " , "])
def test_an_empty_format_list_is_refused(formats):
    with pytest.raises(ValueError, match="expected one or more distinct names"):
        ExportConfig(checkpoint="c", shards="s", out="o", formats=formats)


@pytest.mark.parametrize("frames", ["1e20", "0,361", "-1e300"])
def test_frames_beyond_a_turn_are_refused(frames):
    with pytest.raises(ValueError, match="expected distinct degrees from -360 to 360"):
        ExportConfig(checkpoint="c", shards="s", out="o", frames=frames)


@pytest.mark.parametrize("text", ["1" + "0" * 22, str(2**31)])
def test_instance_ids_out_of_range_are_named(tiny_checkpoint, tmp_path, text):
    import trimesh

    mesh = scene_mesh(OBJECTS)
    path = tmp_path / "room.ply"
    trimesh.Trimesh(mesh["vertices"], mesh["faces"], process=False).export(path)
    ids = mesh["object_ids"].astype(np.int64).astype(str)
    ids[0] = text
    (tmp_path / "ids.txt").write_text(" ".join(ids))
    with pytest.raises(InstanceError, match=r"ids\.txt: .*at most 2147483647"):
        predict(PredictConfig(checkpoint=str(tiny_checkpoint), scan=str(path), out=str(tmp_path / "out"),
                              instances=str(tmp_path / "ids.txt"), progress=False))
    assert not (tmp_path / "out").exists()


def test_a_duplicated_object_id_in_semseg_is_refused(tiny_shards):
    path = tiny_shards.parent / "3RScan" / REF / "semseg.v2.json"
    data = json.loads(path.read_text())
    data["segGroups"].append(dict(data["segGroups"][0], label="sofa"))
    bad = tiny_shards.parent / "dup.json"
    bad.write_text(json.dumps(data))
    k = len(data["segGroups"]) - 1
    with pytest.raises(JSONFormatError, match=rf"dup\.json: segGroups\[{k}\]\.objectId = \d+: expected each objectId "
                                              r"once \(it is also segGroups\[0\]\)"):
        read_semseg(bad)


def test_make_samples_on_a_full_disk_leaves_nothing_a_rerun_refuses(tmp_path, monkeypatch):
    import errno

    from oar_data.errors import DiskFullError
    from oar_samplegen import SampleConfig
    from oar_samplegen import dataset_files as layout
    from pipelines.make_samples import run

    real, calls = layout.write_text, []

    def full_on_the_third(path, text):
        calls.append(path)
        if len(calls) == 3:
            raise DiskFullError(path, "writing", "free disk space") from OSError(errno.ENOSPC, "full")
        real(path, text)

    monkeypatch.setattr(layout, "write_text", full_on_the_third)
    cfg = SampleConfig(out=str(tmp_path / "s"), scans=2, seed=5, density=0.03, progress=False)
    with pytest.raises(DiskFullError):
        run(cfg)
    assert not (tmp_path / "s").exists()
    monkeypatch.setattr(layout, "write_text", real)
    summary = run(cfg)
    assert sum(summary.scans.values()) == 2


@pytest.mark.parametrize("where", ["3RScan/important.txt", "3DSSG_subset/important.txt", "3RScan/{scan}/notes.md"])
def test_make_samples_overwrite_refuses_a_set_holding_other_files(tmp_path, where):
    from oar_data.errors import FolderError
    from oar_samplegen import SampleConfig
    from pipelines.make_samples import run

    cfg = SampleConfig(out=str(tmp_path / "s"), scans=2, seed=5, density=0.03, progress=False)
    run(cfg)
    scan = next(p.name for p in (tmp_path / "s" / "3RScan").iterdir() if p.is_dir())
    mine = tmp_path / "s" / where.format(scan=scan)
    mine.write_text("keep me")
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    with pytest.raises(FolderError, match=rf"{mine.name}: not written by `oar make-samples`: expected .*nothing was "
                                          "deleted"):
        run(SampleConfig(**{**cfg.__dict__, "overwrite": True}))
    assert mine.read_text() == "keep me" and sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before


def test_experiment_keeps_a_file_it_did_not_write_in_its_benchmark(tmp_path):
    from oar_data.errors import FolderError
    from pipelines.experiment import ExperimentConfig
    from pipelines.experiment import run as experiment

    work = tmp_path / "W"
    for name in ("3RScan", "3DSSG_subset"):
        (work / "benchmark" / name).mkdir(parents=True)
        (work / "benchmark" / name / "important.txt").write_text("mine")
    with pytest.raises(FolderError, match=r"important\.txt: not written by `oar make-samples`"):
        experiment(ExperimentConfig(work=str(work), scale="tiny", only="oar", seeds="0", progress=False))
    assert all((work / "benchmark" / n / "important.txt").read_text() == "mine" for n in ("3RScan", "3DSSG_subset"))


def test_huge_headings_and_positions_give_no_overflow_warning(recwarn):
    from pipelines.inputs.observer import PoseError, from_heading, from_look_at

    assert from_heading("1e308,1e308").yaw == 45.0  # a direction: its length does not matter
    with pytest.raises(PoseError, match=r"--look-at: .*expected points whose difference is finite"):
        from_look_at("1e308,0,0", "-1e308,0,0")
    assert not [w for w in recwarn if issubclass(w.category, RuntimeWarning)]
