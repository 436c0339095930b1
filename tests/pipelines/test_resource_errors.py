"""Issue 36 item 5: a machine out of a resource (a full disk, the file size limit, open files, memory, a read-only
folder) is named, with the path, in one line; no good file is blamed, and nothing half-written stays.

The limits are real (``resource.setrlimit`` in the child, as `ulimit` sets them); SIGXFSZ is ignored there (Python
ignores it at startup, and oar_data.signals again), so a write past ``ulimit -f`` fails with EFBIG."""
from __future__ import annotations

import errno
import resource
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from cli import main
from oar_data.atomic import atomic_path
from oar_data.errors import (
    DiskFullError,
    FileSizeLimitError,
    OpenFileLimitError,
    OutOfMemoryError,
    ShardError,
    resource_error,
)

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "samples"


def oar_limited(limit: int, value: int, *args: str) -> subprocess.CompletedProcess:
    """`oar ARGS` with the soft and hard ``limit`` set to ``value`` (bytes for RLIMIT_FSIZE, files for NOFILE)."""
    return subprocess.run([sys.executable, str(ROOT / "cli.py"), *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=300, preexec_fn=lambda: resource.setrlimit(limit, (value, value)))


def assert_named(res: subprocess.CompletedProcess, path: Path, resource_words: str, folder: Path) -> None:
    assert res.returncode == 1, (res.returncode, res.stderr[-3000:])  # not 139 (a segfault), not a traceback
    assert "Traceback" not in res.stderr, res.stderr[-3000:]
    errors = [ln[ln.index("Error: "):] for ln in res.stderr.replace("\r", "\n").splitlines() if "Error: " in ln]
    assert len(errors) == 1, res.stderr[-3000:]  # one line (after a progress bar, where there is one)
    line = errors[0]
    assert line.startswith(f"Error: {path}") and resource_words in line, line
    assert "unreadable" not in line and "rerun `oar preprocess`" not in line  # no good file is blamed
    left = [str(p) for p in folder.rglob("*") if p.name == ".lock" or ".tmp" in p.name] if folder.exists() else []
    assert not left, left


FSIZE, NOFILE = resource.RLIMIT_FSIZE, resource.RLIMIT_NOFILE
SIZE_LIMIT = "file size limit"


# ------------------------------------------------------------------------------------- the file size limit
def test_graphs_h5_past_the_file_size_limit_is_named_not_a_segfault(tmp_path, tiny_shards, tiny_checkpoint):
    out = tmp_path / "out"
    res = oar_limited(FSIZE, 20 * 1024, "export-graphs", "--checkpoint", str(tiny_checkpoint), "--shards",
                      str(tiny_shards), "--out", str(out), "--format", "h5", "--threads", "1")
    assert_named(res, out / "graphs.h5", SIZE_LIMIT, out)
    assert "20480 bytes" in res.stderr and "ulimit -f" in res.stderr
    assert not out.exists()  # the folder it made, removed again


def test_preprocess_past_the_file_size_limit_names_the_shard(tmp_path):
    out = tmp_path / "shards"
    res = oar_limited(FSIZE, 8 * 1024, "preprocess", "--rscan", str(SAMPLES / "3RScan"), "--ssg",
                      str(SAMPLES / "3DSSG_subset"), "--out", str(out), "--jobs", "2")
    assert_named(res, out / "shard-00000.zarr", SIZE_LIMIT, out)


def test_train_past_the_file_size_limit_says_so_not_that_the_disk_is_full(tmp_path, tiny_shards):
    out = tmp_path / "run"
    res = oar_limited(FSIZE, 8 * 1024, "train", "--shards", str(tiny_shards), "--out", str(out), "--epochs", "1",
                      "--threads", "1")
    assert "the disk is full" not in res.stderr
    pt = next(ln for ln in res.stderr.splitlines() if "Error: " in ln).split("Error: ")[1].split(": ")[0]
    assert pt in (str(out / "best.pt"), str(out / "last.pt")), res.stderr[-2000:]
    assert_named(res, Path(pt), SIZE_LIMIT, out)


def test_view_past_the_file_size_limit_names_the_page(tmp_path, predicted):
    out = tmp_path / "v" / "page.html"
    res = oar_limited(FSIZE, 8 * 1024, "view", str(predicted), "--out", str(out))
    assert_named(res, out, SIZE_LIMIT, tmp_path)
    assert not out.parent.exists()


def test_make_samples_and_evaluate_past_the_file_size_limit_are_named(tmp_path, tiny_shards, tiny_checkpoint):
    res = oar_limited(FSIZE, 8 * 1024, "make-samples", str(tmp_path / "s"), "--scans", "2", "--density", "0.05")
    assert_named(res, tmp_path / "s", SIZE_LIMIT, tmp_path)
    ev = tmp_path / "ev"
    res = oar_limited(FSIZE, 4 * 1024, "evaluate", "--checkpoint", str(tiny_checkpoint), "--shards",
                      str(tiny_shards), "--out", str(ev), "--threads", "1")
    assert_named(res, ev, SIZE_LIMIT, ev)


# ---------------------------------------------------------------------------------------- open files
def test_preprocess_with_workers_at_the_open_file_limit_is_named(tmp_path):
    out = tmp_path / "shards"
    res = oar_limited(NOFILE, 16, "preprocess", "--rscan", str(SAMPLES / "3RScan"), "--ssg",
                      str(SAMPLES / "3DSSG_subset"), "--out", str(out), "--jobs", "2")
    assert_named(res, out, "open-file limit above 16", out)


def test_export_at_the_open_file_limit_is_named_and_its_temporary_folders_go(tmp_path, sample_shards,
                                                                          tiny_checkpoint):
    out = tmp_path / "out"
    res = oar_limited(NOFILE, 12, "export-graphs", "--checkpoint", str(tiny_checkpoint), "--shards",
                      str(sample_shards), "--out", str(out), "--pictures", "--threads", "1")
    assert_named(res, out, "open-file limit above 12", out)
    assert not out.exists()  # pictures/*.tmp too: removed with the descriptors held in reserve


def test_a_good_shard_read_at_the_open_file_limit_is_not_called_unreadable(tiny_shards, monkeypatch):
    import oar_data.shard_io as shard_io

    shard = next(Path(tiny_shards).glob("shard-*.zarr"))

    def no_more_files(*a, **k):
        raise OSError(errno.EMFILE, "Too many open files")

    monkeypatch.setattr(shard_io, "_open", no_more_files)
    with pytest.raises(OpenFileLimitError, match="open-file limit") as e:
        shard_io.read_shard(shard)
    assert not isinstance(e.value, ShardError) and e.value.path == str(shard)


# ---------------------------------------------------------------------------- memory and the others
def test_out_of_memory_in_a_stage_is_one_line_naming_its_folder(tmp_path, monkeypatch):
    import pipelines.evaluate as evaluate

    def too_big(cfg):
        raise MemoryError("Unable to allocate 80.0 GiB for an array")

    monkeypatch.setattr(evaluate, "run", too_big)
    res = CliRunner().invoke(main, prog_name="oar", args=["evaluate", "--checkpoint", __file__, "--shards",
                                                          str(tmp_path), "--out", str(tmp_path / "ev")])
    assert res.exit_code == 1 and "Traceback" not in res.output
    assert f"Error: {tmp_path / 'ev'}: running oar evaluate: expected free memory" in res.output


@pytest.mark.parametrize("error, kind, words", [
    (MemoryError(), OutOfMemoryError, "free memory"),
    (RuntimeError("[enforce fail at alloc_cpu.cpp:117] DefaultCPUAllocator: can't allocate memory"),
     OutOfMemoryError, "free memory"),
    (RuntimeError("Can't write data (file write failed: time = x, filename = 'g.h5.tmp', errno = 28, "
                  "error message = 'No space left on device')"), DiskFullError, "free disk space"),
    (OSError(errno.EDQUOT, "Disk quota exceeded"), DiskFullError, "free disk space"),
    (OSError(errno.ENFILE, "Too many open files in system"), OpenFileLimitError, "open-file limit"),
])
def test_a_write_that_runs_out_of_a_resource_names_it_and_leaves_nothing(tmp_path, error, kind, words):
    target = tmp_path / "out.bin"
    with pytest.raises(kind, match=words) as e:
        with atomic_path(target) as tmp:
            tmp.write_bytes(b"half")
            raise error
    assert e.value.path == str(target) and list(tmp_path.iterdir()) == []


def test_torch_short_write_at_the_size_limit_is_the_limit_and_elsewhere_a_full_disk(tmp_path):
    partial = tmp_path / "x.pt.tmp"
    partial.write_bytes(b"x" * 4096)
    e = RuntimeError("[enforce fail at inline_container.cc:664] . unexpected pos 4096 vs 4000")
    assert isinstance(resource_error(tmp_path / "x.pt", e, partial=partial), DiskFullError)  # no limit set here
    code = ("import resource, sys; from pathlib import Path; from oar_data.errors import resource_error\n"
            "resource.setrlimit(resource.RLIMIT_FSIZE, (8192, 8192))\n"
            f"print(type(resource_error('x.pt', RuntimeError('file write failed'), partial=Path({str(partial)!r})))"
            ".__name__)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    assert out.strip() == FileSizeLimitError.__name__


def test_view_into_a_read_only_folder_is_a_folder_error_not_a_traceback(tmp_path, predicted, monkeypatch):
    out = tmp_path / "ro"
    out.mkdir()
    real_unlink, real_write = Path.unlink, Path.write_text

    def read_only(fn):
        def guarded(self, *a, **k):
            if str(self).startswith(str(out)):
                raise OSError(errno.EROFS, "Read-only file system", str(self))
            return fn(self, *a, **k)
        return guarded

    monkeypatch.setattr(Path, "unlink", read_only(real_unlink))
    monkeypatch.setattr(Path, "write_text", read_only(real_write))
    res = CliRunner().invoke(main, prog_name="oar", args=["view", str(predicted), "--out", str(out / "page.html")])
    assert res.exit_code == 1 and "Traceback" not in res.output, res.output
    assert f"Error: {out / 'page.html'}: not writable (Read-only file system)" in res.output
    assert isinstance(res.exception, SystemExit) and list(out.iterdir()) == []
