"""oar_data.folders and the link rule of oar_data.atomic: one writer per folder, no write through a link in it."""
from __future__ import annotations

import errno
import os
import subprocess
import sys
from pathlib import Path

import pytest

from oar_data.atomic import append_line, dumps, make_dirs, write_json, write_text
from oar_data.errors import FolderError, NonFiniteError
from oar_data.folders import folder_lock, owned_folder

ROOT = Path(__file__).resolve().parents[2]


def test_lock_that_links_outside_is_refused_and_its_target_untouched(tmp_path):
    outside = tmp_path / "precious.txt"
    outside.write_text("mine")
    out = tmp_path / "out"
    out.mkdir()
    (out / ".lock").symlink_to(outside)
    with pytest.raises(FolderError, match=r"out/\.lock: a symbolic link: expected the lock file oar creates"):
        with owned_folder(out, "oar test"):
            pass
    assert outside.read_text() == "mine"


def test_dangling_lock_link_creates_nothing_outside(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / ".lock").symlink_to(tmp_path / "elsewhere")
    with pytest.raises(FolderError, match="a symbolic link"):
        with owned_folder(out, "oar test"):
            pass
    assert not (tmp_path / "elsewhere").exists()


def test_fifo_lock_refused_without_hanging(tmp_path):
    os.mkfifo(tmp_path / ".lock")
    with pytest.raises(FolderError, match=r"\.lock: not a regular file"):
        with folder_lock(tmp_path, "oar test"):
            pass


@pytest.mark.parametrize("write", ["atomic", "append", "json", "mkdir"])
def test_writes_under_a_held_folder_refuse_links(tmp_path, write):
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "x.json").write_text("theirs")
    out = tmp_path / "out"
    with owned_folder(out, "oar test"):
        (out / "sub").symlink_to(outside)  # a folder inside the held one that leads elsewhere
        (out / "x.json").symlink_to(outside / "x.json")
        with pytest.raises(FolderError, match=r"out/(sub|x\.json): a symbolic link"):
            if write == "atomic":
                write_text(out / "sub" / "new.txt", "a")
            elif write == "append":
                append_line(out / "x.json", "a")
            elif write == "json":
                write_json(out / "x.json", {"a": 1})
            else:
                make_dirs([out / "sub", out / "sub" / "deeper"])
    assert sorted(p.name for p in outside.iterdir()) == ["x.json"] and (outside / "x.json").read_text() == "theirs"


def test_the_folder_named_by_the_user_may_be_a_link(tmp_path):
    real = tmp_path / "real"
    real.mkdir()
    (tmp_path / "named").symlink_to(real)
    with owned_folder(tmp_path / "named", "oar test"):
        write_text(tmp_path / "named" / "a.txt", "a")
    assert (real / "a.txt").read_text() == "a" and sorted(p.name for p in real.iterdir()) == ["a.txt"]


def test_a_refused_command_leaves_no_folder_it_made(tmp_path):
    with pytest.raises(RuntimeError):
        with owned_folder(tmp_path / "a" / "b", "oar test"):
            raise RuntimeError("refused")
    assert list(tmp_path.iterdir()) == []


HOLDER = """
import sys
sys.path.insert(0, {root!r})
from oar_data.folders import owned_folder
with owned_folder({out!r}, "oar export-graphs"):
    print("locked", flush=True)
    sys.stdin.read()
"""


def test_second_writer_is_refused_by_name(tmp_path):
    out = tmp_path / "out"
    holder = subprocess.Popen([sys.executable, "-c", HOLDER.format(root=str(ROOT), out=str(out))],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline() == "locked\n"
        with pytest.raises(FolderError, match=rf"held by `oar export-graphs`, pid {holder.pid} on .+: expected no "
                                              r"other oar command writing this folder \(oar evaluate writes"):
            with owned_folder(out, "oar evaluate"):
                pass
    finally:
        holder.stdin.close()
        holder.wait()
    with owned_folder(out, "oar evaluate"):
        pass
    assert list(out.iterdir()) == []  # the lock goes with its holder


def test_strict_json_refuses_nan_naming_the_file(tmp_path):
    with pytest.raises(NonFiniteError, match=r"m\.json: a number that is NaN or infinite"):
        write_json(tmp_path / "m.json", {"x": float("nan")})
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(NonFiniteError):
        dumps([float("inf")])


def test_read_only_folder_is_a_named_error(tmp_path, monkeypatch):
    def read_only(*args, **kwargs):
        raise OSError(errno.EROFS, "Read-only file system")

    monkeypatch.setattr(Path, "mkdir", read_only)
    with pytest.raises(FolderError, match=r"ro: not writable \(Read-only file system\): expected a folder oar may"):
        make_dirs([tmp_path / "ro"])
    monkeypatch.undo()
    monkeypatch.setattr(os, "replace", read_only)
    with pytest.raises(FolderError, match=r"f\.txt: not writable"):
        write_text(tmp_path / "f.txt", "a")
    assert list(tmp_path.iterdir()) == []


def test_a_folder_where_a_file_goes_is_named(tmp_path):
    (tmp_path / "metrics.json").mkdir()
    with pytest.raises(FolderError, match=r"metrics\.json: a folder: expected a file"):
        write_text(tmp_path / "metrics.json", "{}")
