"""Issue 36 item 4: Ctrl-C (SIGINT to the process group) and SIGTERM stop every `oar` command cleanly: one line on
stderr, exit 130 / 143, no temporary and no lock left, and a rerun gives what an uninterrupted run gives.

Each case runs the real command in a subprocess and signals it once it is at work (its lock taken, its workers
started, its first temporary made, its first epoch logged)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from oar_data import signals
from oar_data.atomic import atomic_path
from oar_data.manifest import data_digest, read_manifest

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "samples"


def start(*args: str) -> subprocess.Popen:
    """`oar ARGS` in a session of its own (its own process group, as a terminal's foreground job)."""
    return subprocess.Popen([sys.executable, str(ROOT / "cli.py"), *args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def wait_for(proc: subprocess.Popen, ready, timeout: float = 120.0) -> None:
    end = time.monotonic() + timeout
    while not ready():
        assert proc.poll() is None, f"ended before it was signalled: {proc.communicate()}"
        assert time.monotonic() < end, "never got to work"
        time.sleep(0.01)


def children(pid: int) -> list[str]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return path.read_text().split() if path.exists() else []


def stop(proc: subprocess.Popen, sig: int, group: bool) -> tuple[int, str]:
    """Send ``sig`` (to the whole group, as Ctrl-C does, or to the main process, as `kill` does); wait for the end
    (a hang is a failure, not a wait for a second Ctrl-C)."""
    (os.killpg if group else os.kill)(proc.pid, sig)
    try:
        _, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        pytest.fail("still running 60 s after the signal")
    return proc.returncode, err


def assert_stopped_cleanly(rc: int, err: str, sig: int, folder: Path) -> None:
    assert rc == 128 + sig, err[-3000:]
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err[-3000:]
    lines = [ln for ln in err.replace("\r", "\n").splitlines() if "stopped by" in ln]
    assert len(lines) == 1 and ("SIGINT (Ctrl-C)" if sig == signal.SIGINT else "SIGTERM") in lines[0], err[-2000:]
    assert "nothing half-written was kept" in lines[0]
    left = [str(p) for p in folder.rglob("*") if p.name == ".lock" or p.name.endswith(".tmp")]
    assert not left, left


def preprocess_args(out: Path) -> list[str]:
    return ["preprocess", "--rscan", str(SAMPLES / "3RScan"), "--ssg", str(SAMPLES / "3DSSG_subset"),
            "--out", str(out), "--jobs", "2"]


@pytest.mark.parametrize("sig, group", [(signal.SIGINT, True), (signal.SIGTERM, False), (signal.SIGTERM, True)])
def test_preprocess_with_workers_stops_in_one_line_and_a_rerun_gives_the_same_shards(tmp_path, sample_shards, sig,
                                                                                     group):
    out = tmp_path / "shards"
    proc = start(*preprocess_args(out))
    wait_for(proc, lambda: (out / ".lock").exists() and len(children(proc.pid)) >= 2)  # the workers at work
    time.sleep(0.3)
    rc, err = stop(proc, sig, group)
    assert_stopped_cleanly(rc, err, sig, out)
    assert not (out / "manifest.json").exists()
    again = subprocess.run([sys.executable, str(ROOT / "cli.py"), *preprocess_args(out)], cwd=ROOT,
                           capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr[-2000:]
    assert data_digest(read_manifest(out)) == data_digest(read_manifest(sample_shards))


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_export_graphs_stopped_while_drawing_leaves_no_temporary_and_reruns_to_the_same_files(tmp_path, tiny_shards,
                                                                                             tiny_checkpoint, sig):
    args = ["export-graphs", "--checkpoint", str(tiny_checkpoint), "--shards", str(tiny_shards), "--pictures",
            "--format", "json,h5", "--threads", "1"]
    whole = subprocess.run([sys.executable, str(ROOT / "cli.py"), *args, "--out", str(tmp_path / "whole")],
                           cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert whole.returncode == 0, whole.stderr[-2000:]
    out = tmp_path / "out"
    proc = start(*args, "--out", str(out))
    wait_for(proc, lambda: any((out / "pictures").glob("*.tmp/*.png")))  # graphs.h5.tmp and pictures/*.tmp open
    rc, err = stop(proc, sig, group=True)
    assert_stopped_cleanly(rc, err, sig, out)
    assert not out.exists() or not any(p.suffix in (".json", ".h5") for p in out.iterdir())
    again = subprocess.run([sys.executable, str(ROOT / "cli.py"), *args, "--out", str(out)], cwd=ROOT,
                           capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr[-2000:]
    for name in ("graphs_0.json", "graphs_90.json", "graphs.h5"):
        assert (out / name).read_bytes() == (tmp_path / "whole" / name).read_bytes(), name


def test_train_stopped_by_sigterm_keeps_its_finished_epoch_and_resumes(tmp_path, tiny_shards):
    run = tmp_path / "run"
    args = ["train", "--shards", str(tiny_shards), "--out", str(run), "--epochs", "30", "--warmup-epochs", "1",
            "--precision", "fp32", "--threads", "1"]
    proc = start(*args)
    wait_for(proc, lambda: (run / "last.pt").exists())
    rc, err = stop(proc, signal.SIGTERM, group=False)
    assert_stopped_cleanly(rc, err, signal.SIGTERM, run)
    assert "rerun with --resume" in err
    assert (run / "last.pt").exists()  # the last finished epoch stays; the one in progress left nothing
    resumed = subprocess.run([sys.executable, str(ROOT / "cli.py"), *args, "--resume"], cwd=ROOT,
                             capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr[-2000:]


def test_a_signal_inside_a_write_removes_its_temporary_and_a_second_one_does_not_cut_the_cleanup(tmp_path):
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    signals.install()
    try:
        target = tmp_path / "file.bin"
        with pytest.raises(signals.Stopped) as e:
            with atomic_path(target) as tmp:
                tmp.write_bytes(b"half")
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(1)  # the handler raises here
        assert e.value.exit_code == 143 and signals.received() == signal.SIGTERM
        os.kill(os.getpid(), signal.SIGINT)  # a second signal while stopping: noted, not raised
        time.sleep(0.05)
        assert not target.exists() and not tmp.exists()
    finally:
        for s, h in before.items():
            signal.signal(s, h)


def test_a_signal_landing_in_a_finalizer_still_stops_the_command_once_the_finalizer_returns():
    """Python drops an exception raised in __del__ or a weakref callback ("Exception ignored in ..."): the stop
    must not be lost with it, nor printed as a traceback."""
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    hook = sys.unraisablehook
    caught = []

    class SignalledWhileCollected:
        def __del__(self):
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(10 ** 6):  # the handler raises here, inside the finalizer, and Python drops it
                pass
            caught.append("finalizer ran to its end")

    signals.install()
    try:
        with pytest.raises(signals.Stopped) as e:
            obj = SignalledWhileCollected()
            del obj
            time.sleep(1)
        assert e.value.exit_code == 130 and signals.received() == signal.SIGINT
        assert caught == []  # the handler did raise inside the finalizer (and the raise was dropped there)
    finally:
        sys.unraisablehook = hook
        for s, h in before.items():
            signal.signal(s, h)


def test_workers_started_in_the_shield_ignore_sigint_and_the_main_process_does_not():
    code = ("import signal, subprocess, sys\nfrom oar_data.signals import workers_ignore_sigint\n"
            "with workers_ignore_sigint():\n"
            "    p = subprocess.Popen([sys.executable, '-c', 'import signal; "
            "print(signal.getsignal(signal.SIGINT) is signal.SIG_IGN)'], stdout=subprocess.PIPE, text=True)\n"
            "print(p.communicate()[0].strip(), signal.getsignal(signal.SIGINT) is signal.SIG_IGN)\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    assert out.split() == ["True", "False"]
