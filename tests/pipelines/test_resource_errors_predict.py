"""Issue 36 items 4 and 5, the leftovers: `oar predict` past the file size limit or onto a full disk (graph.h5 is
built in memory and written in one plain write, as the export's graphs.h5), a good checkpoint read while the
machine is out of memory or open files (named as that, never "unreadable"), and a signal while a command is still
importing its stages (one line and 130 / 143, as during the command).

The limits are real where they can be (``resource.setrlimit`` in the child, as `ulimit` sets them; SIGXFSZ is
ignored, so a write past the limit fails with EFBIG); memory and open files are simulated at torch.load, and a
slow import by a stage import that waits to be signalled."""
from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from click.testing import CliRunner
from test_resource_errors import FSIZE, SIZE_LIMIT, assert_named, oar_limited
from test_signals import assert_stopped_cleanly, stop, wait_for
from tiny_dataset import REF, VIEW_YAWS

from cli import main
from oar_data.errors import OpenFileLimitError, OutOfMemoryError
from pipelines.common.errors import CheckpointError
from pipelines.graphs.graph_format import read_file_attrs, read_h5_items

ROOT = Path(__file__).resolve().parents[2]
YAWS = ",".join(f"{y:g}" for y in VIEW_YAWS)


def predict_args(checkpoint, shards, out: Path, *extra: str) -> list[str]:
    """`oar predict` of the reference scan in the frames of the ``predicted`` fixture."""
    return ["predict", "--checkpoint", str(checkpoint), "--scan", str(Path(shards).parent / "3RScan" / REF),
            "--out", str(out), "--yaw", YAWS, "--threads", "1", *extra]


# ------------------------------------------------------------------------ predict past the file size limit
def test_predict_graph_h5_past_the_file_size_limit_is_named_and_leaves_nothing(tmp_path, tiny_checkpoint,
                                                                               tiny_shards, predicted):
    json_size, h5_size = (predicted / "graph.json").stat().st_size, (predicted / "graph.h5").stat().st_size
    assert h5_size > json_size + 8192  # the limit below lets graph.json through and stops graph.h5
    out = tmp_path / "p"
    res = oar_limited(FSIZE, json_size + 4096, *predict_args(tiny_checkpoint, tiny_shards, out))
    assert_named(res, out / "graph.h5", SIZE_LIMIT, tmp_path)  # before: HDF5's own crash, .lock and .tmp left
    assert f"{json_size + 4096} bytes" in res.stderr and "ulimit -f" in res.stderr
    assert not (out / "graph.json").exists()  # the outputs are renamed together or not at all


def test_predict_with_pictures_past_the_limit_names_graph_h5_and_an_earlier_result_stays(tmp_path, tiny_checkpoint,
                                                                                         tiny_shards, predicted):
    out = tmp_path / "p"
    first = CliRunner().invoke(main, prog_name="oar", args=predict_args(tiny_checkpoint, tiny_shards, out))
    assert first.exit_code == 0, first.output
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    limit = (predicted / "graph.json").stat().st_size + 4096
    res = oar_limited(FSIZE, limit, *predict_args(tiny_checkpoint, tiny_shards, out, "--pictures"))
    assert_named(res, out / "graph.h5", SIZE_LIMIT, out)
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before  # the earlier run, whole


def test_predict_under_a_smaller_limit_names_graph_json_and_a_rerun_gives_the_same_graph(tmp_path, tiny_checkpoint,
                                                                                         tiny_shards, predicted):
    out = tmp_path / "p"
    res = oar_limited(FSIZE, 1024, *predict_args(tiny_checkpoint, tiny_shards, out))
    assert_named(res, out / "graph.json", SIZE_LIMIT, tmp_path)
    again = CliRunner().invoke(main, prog_name="oar", args=predict_args(tiny_checkpoint, tiny_shards, out))
    assert again.exit_code == 0, again.output
    with h5py.File(predicted / "graph.h5", "r") as f:
        frames = [float(tag) for tag in read_file_attrs(predicted / "graph.h5", f)["frames"]]
    assert len(frames) == len(VIEW_YAWS)
    for theta in frames:
        got, want = read_h5_items(out / "graph.h5", theta), read_h5_items(predicted / "graph.h5", theta)
        assert len(got) == len(want) == 1
        for key in ("obj_probs", "rel_probs", "edges", "object_ids"):
            np.testing.assert_array_equal(got[0][key], want[0][key])


def test_predict_onto_a_full_disk_names_graph_h5(tmp_path, tiny_checkpoint, tiny_shards, monkeypatch):
    import pipelines.graphs.graph_format as graph_format

    class FullDisk:
        def __init__(self, path, mode):
            assert mode == "wb" and str(path).endswith("graph.h5.tmp")  # the one plain write of the image

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

        def write(self, data):
            raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(graph_format, "open", FullDisk, raising=False)
    out = tmp_path / "p"
    res = CliRunner().invoke(main, prog_name="oar", args=predict_args(tiny_checkpoint, tiny_shards, out))
    assert res.exit_code == 1 and "Traceback" not in res.output, res.output
    assert f"Error: {out / 'graph.h5'}: writing: expected free disk space" in res.output
    assert isinstance(res.exception, SystemExit)
    left = [p.name for p in tmp_path.rglob("*") if p.name == ".lock" or ".tmp" in p.name]
    assert not left and not (out / "graph.json").exists(), left


# --------------------------------------------------------------- a good checkpoint, the machine out of something
@pytest.mark.parametrize("error, kind, words", [
    (MemoryError(), OutOfMemoryError, "free memory"),
    (RuntimeError("[enforce fail at alloc_cpu.cpp:117] DefaultCPUAllocator: can't allocate memory: you tried to "
                  "allocate 68719476736 bytes"), OutOfMemoryError, "free memory"),
    (OSError(errno.EMFILE, "Too many open files"), OpenFileLimitError, "open-file limit"),
    (OSError(errno.ENFILE, "Too many open files in system"), OpenFileLimitError, "open-file limit"),
])
def test_a_good_checkpoint_read_out_of_memory_or_files_is_not_called_unreadable(tiny_checkpoint, monkeypatch, error,
                                                                                kind, words):
    import torch

    from pipelines.training.checkpoint import load

    def out_of_it(*a, **k):
        raise error

    monkeypatch.setattr(torch, "load", out_of_it)
    with pytest.raises(kind, match=words) as e:
        load(tiny_checkpoint)
    assert not isinstance(e.value, CheckpointError) and "unreadable" not in str(e.value)
    assert e.value.path == str(tiny_checkpoint) and "reading" in str(e.value)


def test_predict_out_of_memory_loading_the_checkpoint_is_one_line_naming_it(tmp_path, tiny_checkpoint, tiny_shards,
                                                                            monkeypatch):
    import torch

    def out_of_memory(*a, **k):
        raise MemoryError("Unable to allocate 64.0 GiB")

    monkeypatch.setattr(torch, "load", out_of_memory)
    out = tmp_path / "p"
    res = CliRunner().invoke(main, prog_name="oar", args=predict_args(tiny_checkpoint, tiny_shards, out))
    assert res.exit_code == 1 and "Traceback" not in res.output, res.output
    assert f"Error: {tiny_checkpoint}: reading: expected free memory" in res.output
    assert "unreadable" not in res.output and not out.exists()


def test_a_file_that_is_not_a_checkpoint_is_still_unreadable(tmp_path):
    from pipelines.training.checkpoint import load

    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a zip archive, nor a pickle" * 8)
    with pytest.raises(CheckpointError, match="unreadable"):
        load(bad)


# --------------------------------------------------------------------------- a signal while importing stages
DRIVER = """
import importlib, sys, time
from pathlib import Path

marker, args = Path(sys.argv[1]), sys.argv[2:]
real = importlib.import_module


def slow(name, *a, **k):
    # A stage's import that takes long (torch's does, seconds): the test signals the process while it waits here.
    if name.startswith(("pipelines.", "oar_samplegen.")):
        marker.write_text(name)
        time.sleep(60)
    return real(name, *a, **k)


importlib.import_module = slow
import cli

cli.main(args, prog_name="oar")
"""


def start_importing(tmp_path: Path, *args: str) -> tuple[subprocess.Popen, Path]:
    """`oar ARGS` whose stage import waits to be signalled, in a session of its own (a terminal's foreground job)."""
    driver, marker = tmp_path / "driver.py", tmp_path / "importing"
    driver.write_text(DRIVER)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, str(driver), str(marker), *args], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    return proc, marker


@pytest.mark.parametrize("sig, group, command", [
    (signal.SIGINT, True, "predict"),    # Ctrl-C: before, click's "Aborted!" and exit 1
    (signal.SIGTERM, False, "predict"),  # `kill`: before, killed (-15) with no word
    (signal.SIGTERM, True, "train"),
    (signal.SIGINT, False, "make-samples"),
])
def test_a_signal_while_the_stage_imports_is_one_line_and_130_or_143(tmp_path, sig, group, command):
    out = tmp_path / "out"
    args = {"predict": ["predict", "--checkpoint", __file__, "--scan", str(tmp_path), "--out", str(out)],
            "train": ["train", "--shards", str(tmp_path), "--out", str(out), "--resume"],
            "make-samples": ["make-samples", str(out)]}[command]
    proc, marker = start_importing(tmp_path, *args)
    wait_for(proc, marker.exists, timeout=60)
    time.sleep(0.1)
    rc, err = stop(proc, sig, group)
    assert_stopped_cleanly(rc, err, sig, tmp_path)
    assert "Aborted!" not in err and f"oar {command}: stopped by" in err, err
    if command == "train":
        assert "rerun with --resume" in err  # the same advice as a stop during the command
    assert not out.exists()  # stopped before the command made anything


def test_a_signal_while_help_imports_is_one_line_too(tmp_path):
    proc, marker = start_importing(tmp_path, "export-graphs", "--help")
    wait_for(proc, marker.exists, timeout=60)
    rc, err = stop(proc, signal.SIGTERM, False)
    assert_stopped_cleanly(rc, err, signal.SIGTERM, tmp_path)
