"""Reruns into an existing shard folder: changed inputs, restored scans, a real SIGKILL, the shipped samples."""
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from shard_helpers import cfg, checksums
from tiny_dataset import REF, RESCAN

import pipelines.preprocess as pp
from oar_data.errors import ShardError
from oar_data.frames import CARDINAL, DIRECTIONS, sign_agrees
from oar_data.stream import ShardSet

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "samples"


def test_changed_relationships_redo_shards_and_drop_stale_ones(tiny_dataset, tmp_path):
    rscan, ssg = tiny_dataset
    pp.run(cfg(rscan, ssg, tmp_path / "sh", shard_size_mb=1e-6))  # one scan per shard: 2 shards
    assert len(checksums(tmp_path / "sh")) == 2
    # The train scan goes: the validation rescan moves from shard 1 to shard 0, and shard 1 is left over.
    (ssg / "relationships_train.json").write_text(json.dumps({"scans": []}))
    m = pp.run(cfg(rscan, ssg, tmp_path / "sh", shard_size_mb=1e-6))
    fresh = pp.run(cfg(rscan, ssg, tmp_path / "fresh", shard_size_mb=1e-6))
    assert checksums(tmp_path / "sh") == checksums(tmp_path / "fresh") and len(m["shards"]) == 1
    assert (m["n_subgraphs"], fresh["n_subgraphs"]) == (2, 2) and m["shards"][0]["scans"] == [RESCAN]
    assert sorted(p.name for p in (tmp_path / "sh").glob("shard-*")) == ["shard-00000.zarr"]
    assert sorted(p.name for p in (tmp_path / "sh" / "records").iterdir()) == ["shard-00000.json"]


def test_failed_scan_retried_once_restored(tiny_dataset, tmp_path):
    rscan, ssg = tiny_dataset
    shutil.move(rscan / REF, tmp_path / "away")
    m = pp.run(cfg(rscan, ssg, tmp_path / "sh"))
    assert [f["scan"] for f in m["failed"]] == [REF] and "MissingFileError" in m["failed"][0]["reason"]
    shutil.move(tmp_path / "away", rscan / REF)
    m = pp.run(cfg(rscan, ssg, tmp_path / "sh"))
    pp.run(cfg(rscan, ssg, tmp_path / "fresh"))
    assert m["failed"] == [] and checksums(tmp_path / "sh") == checksums(tmp_path / "fresh")


def test_missing_shard_folder_named_by_the_reader(tiny_dataset, tmp_path):
    pp.run(cfg(*tiny_dataset, tmp_path / "sh"))
    shutil.rmtree(tmp_path / "sh" / "shard-00000.zarr")
    with pytest.raises(ShardError, match=r"shard-00000.zarr.*shard folder missing"):
        ShardSet(tmp_path / "sh", "train")


@pytest.mark.parametrize("bad, message", [({"points": 0}, "points = 0"), ({"seed": -1}, "seed = -1"),
                                          ({"jobs": 0}, "jobs = 0"), ({"shard_size_mb": 0}, "shard_size_mb = 0")])
def test_bad_settings_refused_before_any_work(tmp_path, bad, message):
    with pytest.raises(ValueError, match=message):
        cfg(tmp_path, tmp_path, tmp_path / "sh", **bad)


CHILD = """
import sys
sys.path.insert(0, {root!r})
import pipelines.preprocess as pp
pp.run(pp.PreprocessConfig(rscan={rscan!r}, ssg={ssg!r}, out={out!r}, shard_size_mb=0.2, progress=False))
"""


@pytest.mark.slow
def test_sigkill_mid_run_then_rerun_gives_identical_shards(tmp_path):
    rscan, ssg = str(SAMPLES / "3RScan"), str(SAMPLES / "3DSSG_subset")
    pp.run(cfg(rscan, ssg, tmp_path / "full", shard_size_mb=0.2))
    n_shards = len(checksums(tmp_path / "full"))
    assert n_shards >= 4
    out = tmp_path / "killed"
    code = CHILD.format(root=str(ROOT), rscan=rscan, ssg=ssg, out=str(out))
    child = subprocess.Popen([sys.executable, "-c", code])
    deadline = time.monotonic() + 60
    while not any((out / "records").glob("shard-00001.json")) and time.monotonic() < deadline:
        assert child.poll() is None, "the run ended before it could be killed"
        time.sleep(0.005)
    os.kill(child.pid, signal.SIGKILL)
    child.wait()
    # The kill happened, mid-run: the child died of it, after two shards and before the manifest.
    assert child.returncode == -signal.SIGKILL, f"the child ended by itself ({child.returncode})"
    finished = {p.name: p.read_bytes() for p in (out / "records").glob("*.json")}
    assert "shard-00001.json" in finished and not (out / "manifest.json").exists()
    assert 2 <= len(finished) < n_shards
    pp.run(cfg(rscan, ssg, out, shard_size_mb=0.2))
    assert checksums(out) == checksums(tmp_path / "full")


def test_labels_at_theta_agree_with_geometry_on_the_samples(sample_shards):
    n = 0
    for split in ("train", "validation"):
        s = ShardSet(sample_shards, split)
        for i in range(len(s)):
            for t in CARDINAL:
                it = s.item(i, t)
                mu = it["points"].mean(1)
                delta = mu[it["edges"][:, 0], :2] - mu[it["edges"][:, 1], :2]
                for name in DIRECTIONS:
                    rows = it["rel_labels"][:, s.predicates.index(name)] > 0
                    assert sign_agrees(name, delta[rows]).all(), (split, i, t, name)
                    n += int(rows.sum())
    assert n > 400  # directional labels checked, over all frames
