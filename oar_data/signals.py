"""Stopping a command by a signal: Ctrl-C (SIGINT) and SIGTERM end every `oar` command the same clean way.

``install()`` (the CLI calls it before a command runs) turns both signals into ``Stopped``, a KeyboardInterrupt
raised in the main thread. It unwinds like any error: ``oar_data.atomic.atomic_path`` removes its temporary
(``except BaseException``), ``oar_data.folders.folder_lock`` releases and removes the lock (``finally``), joblib
stops its workers, and the CLI prints one line and exits 128 + the signal's number (130, 143). A rerun then
finds the folder as the last finished write left it, so it gives what an uninterrupted run gives.

Only the first signal raises: a second Ctrl-C while the first unwinds is noted and ignored, so that it cannot cut
the cleanup short and leave a temporary or a lock behind (kill -9 still stops it; a rerun recovers from that too).

A signal can land while Python runs a finalizer (``__del__``, a weakref callback during garbage collection),
where an exception is printed as "ignored" and dropped: the command would then run to its end. The unraisable
hook catches that ``Stopped`` before it is printed and has a helper thread send the signal again, a moment later
and to the main thread (so that a blocking call there is interrupted as by the first): it raises once the
finalizer and the hook have returned.

SIGXFSZ is ignored, as Python does at startup, so that a write past the file size limit (``ulimit -f``) fails with
EFBIG, which oar names (oar_data.errors.FileSizeLimitError), instead of killing the process with its temporaries.

Ctrl-C goes to the terminal's whole process group, worker processes included; a worker interrupted in the middle
of an import or a task prints its own traceback, and one dying that way can leave its pool waiting. Workers are
started inside ``workers_ignore_sigint()``: they inherit SIGINT ignored (a disposition that survives exec, unlike
a handler) and leave stopping to the main process, which ends them.
"""
from __future__ import annotations

import signal
import sys
import threading
import time
from contextlib import contextmanager

_NAMES = {signal.SIGINT: "SIGINT (Ctrl-C)", signal.SIGTERM: "SIGTERM"}
_received: list[int] = []  # the signals this process received, in order (a stop delivered again counts again)
_raising: list[int] = []  # the signal whose Stopped is unwinding the command (empty: none raised yet, or dropped)


class Stopped(KeyboardInterrupt):
    """The command was stopped by a signal (``signum``); exit status 128 + signum, as a shell reports it."""

    def __init__(self, signum: int):
        self.signum = signum
        self.exit_code = 128 + signum
        super().__init__(f"stopped by {_NAMES.get(signum, signal.Signals(signum).name)}")


def _stop(signum, frame) -> None:
    _received.append(signum)
    if not _raising:
        _raising.append(signum)
        raise Stopped(signum)


def _redeliver_dropped(unraisable) -> None:
    """sys.unraisablehook: a Stopped raised inside a finalizer was dropped; raise it again after the finalizer.
    Anything else goes to the hook that was there before."""
    if isinstance(unraisable.exc_value, Stopped):
        _raising.clear()
        threading.Thread(target=_deliver_again, args=(unraisable.exc_value.signum,), daemon=True).start()
        return
    _previous_hook[0](unraisable)


_previous_hook = [sys.unraisablehook]
REDELIVERIES = 500  # tries 10 ms apart: a stop that cannot land in five seconds is left to a second Ctrl-C


def _deliver_again(signum: int) -> None:
    """Send the signal to the main thread until its stop is raised: a delivery can land in another finalizer
    (whose drop starts another helper) or in a block that ignores SIGINT (workers_ignore_sigint)."""
    for _ in range(REDELIVERIES):
        time.sleep(0.01)  # the hook returns first: a raise inside the hook itself would be printed and dropped
        if _raising:
            return
        signal.pthread_kill(threading.main_thread().ident, signum)


def install() -> None:
    """In the main thread, before the command: SIGINT and SIGTERM raise ``Stopped``; SIGXFSZ is ignored."""
    _received.clear()
    _raising.clear()
    if sys.unraisablehook is not _redeliver_dropped:
        _previous_hook[0] = sys.unraisablehook
        sys.unraisablehook = _redeliver_dropped
    for sig in (signal.SIGINT, signal.SIGTERM):
        if signal.getsignal(sig) is not signal.SIG_IGN:  # ignored by whoever started us (nohup, a `&` job): kept
            signal.signal(sig, _stop)
    if hasattr(signal, "SIGXFSZ"):
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)


def received() -> int | None:
    """The first signal that stopped this command, if one did: an error raised while it unwound (a worker pool
    broken by the same signal) is reported as the stop it is."""
    return _received[0] if _received else None


def stopped_message(signum: int, resume: bool = False) -> str:
    """The line the CLI prints; ``resume``: a command that continues with --resume (train, pretrain)."""
    again = "rerun with --resume to continue from the last finished epoch" if resume else \
        "rerun the same command to continue"
    return (f"stopped by {_NAMES.get(signum, signal.Signals(signum).name)}: nothing half-written was kept (the "
            f"temporaries were removed, the folder's lock released); {again}")


@contextmanager
def workers_ignore_sigint():
    """Processes started in the block (joblib's loky workers) ignore SIGINT. The main process ignores it only
    for the block, which starts processes and returns (they inherit the disposition at their start): a Ctrl-C in
    those few milliseconds is lost, and the user presses it again. Outside the main thread, signals cannot be
    changed, and workers started there inherit nothing: a no-op."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
