"""Where the runs of `oar experiment` execute side by side: worker processes on this machine (``--backend local``,
joblib's process executor, loky) or the workers of a Dask cluster (``--backend dask --scheduler ADDRESS``, the
optional extra ``oar[cluster]``). Either way ``workers`` gives a function that submits one run and returns a
``concurrent.futures.Future`` of ``schedule.execute``'s result; which runs go when is ``schedule.run_all``'s.

A worker writes straight into the work folder, as a run in this process does: the work folder stays the one
record, and a run stays resumable wherever it ran. So every Dask worker must see the work folder at the same path
(a shared filesystem): each one is checked when the experiment connects, and again by every run it starts (a
worker that joined later), against the bytes of WORK/experiment.json that this invocation wrote.
"""
from __future__ import annotations

import os
import socket
import time
from collections.abc import Callable, Iterator
from concurrent.futures import Future
from contextlib import contextmanager
from pathlib import Path

from oar_data.errors import FolderError
from oar_data.hashing import digest
from oar_data.layout import RECORD_FILE
from pipelines.experiment.estimates import announce
from pipelines.experiment.runs import RunSpec

CONNECT_S = 30.0  # how long to wait for the scheduler, and then for a first worker
DOCS = "docs/experiments.md, Running on a cluster"


@contextmanager
def workers(backend: str, scheduler: str | None, parallel: int, work: Path, threads: int,
            execute: Callable[[str, RunSpec, int, bool], dict]) -> Iterator[Callable[[RunSpec], Future]]:
    """For the block: ``submit(spec)``, which starts ``execute(work, spec, threads, False)`` (``schedule.execute``:
    one run) on a worker (``threads`` torch threads; 0 with Dask: its machine's CPUs, shared among the task slots
    of the workers there) and returns the Future of its result. An OARError raised in a run is the Future's
    exception, as itself. The block ends after the runs it submitted have ended."""
    if backend == "local":
        from joblib.externals.loky import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=parallel, initializer=_start_local_worker,
                                 initargs=(os.getpid(),)) as pool:
            yield lambda spec: pool.submit(execute, str(work), spec, threads, False)
        return
    with _dask_client(scheduler) as client:
        work = work.resolve()  # the path every worker opens
        seen = _record_digest(work)
        shares = _check_workers(client, scheduler, work, seen, parallel)
        pool = client.get_executor(pure=False)  # every run is its own task, even when submitted twice
        yield lambda spec: pool.submit(_execute_on_dask, execute, str(work), spec, threads, seen, shares)


# ----------------------------------------------------------------------------------------------------- local
def _start_local_worker(parent: int) -> None:
    from pipelines.common.memory import keep_freed_memory
    from pipelines.common.threads import passive_wait_env

    passive_wait_env()
    keep_freed_memory()
    end_with(parent)


def end_with(parent: int) -> None:
    """A worker ends when the `oar experiment` that started it is gone (killed, or its terminal closed): it would
    otherwise go on training into a work folder that a rerun then finds half written by another process (a busy
    loky worker does not notice its parent's end by itself)."""
    import threading

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


# ------------------------------------------------------------------------------------------------------ dask
@contextmanager
def _dask_client(scheduler: str):
    from distributed import Client  # installed: ExperimentConfig refuses --backend dask without it

    try:
        client = Client(scheduler, timeout=CONNECT_S, set_as_default=False)
    except (OSError, TimeoutError) as e:
        raise ValueError(f"experiment: --scheduler {scheduler}: no Dask scheduler answered in {CONNECT_S:.0f} s "
                         f"({e}); expected the address a running `dask scheduler` prints (see {DOCS})") from None
    with client:
        yield client


def _record_digest(work: Path) -> str:
    return digest((work / RECORD_FILE).read_text(encoding="utf-8"))


def _check_workers(client, scheduler: str, work: Path, seen: str, parallel: int) -> dict[str, int]:
    """Refuse (FolderError naming the worker) unless every connected worker sees this work folder. Returns each
    worker's share of its machine: the task slots of all the workers on its host (runs side by side there)."""
    try:
        client.wait_for_workers(1, timeout=CONNECT_S)
    except TimeoutError:
        raise ValueError(f"experiment: --scheduler {scheduler}: no Dask worker connected in {CONNECT_S:.0f} s; "
                         f"expected `dask worker {scheduler}` running on the machines that train") from None
    answers = client.run(sees_work, str(work), seen)
    for address, problem in sorted(answers.items()):
        if problem:
            raise FolderError(work, f"{problem} on Dask worker {address}", _SHARED)
    info = client.scheduler_info()["workers"]
    on_host = {}
    for w in info.values():
        on_host[w["host"]] = on_host.get(w["host"], 0) + w["nthreads"]
    announce(f"Dask scheduler {scheduler}: {len(answers)} worker(s) with {sum(on_host.values())} task slot(s) see "
             f"{work}; {parallel} run(s) at a time (--parallel)")
    return {address: on_host[w["host"]] for address, w in info.items()}


_SHARED = f"the same work folder at the same path on every worker (a shared filesystem; see {DOCS})"


def sees_work(work: str, seen: str) -> str | None:
    """On a worker: None when ``work`` holds the experiment.json of this invocation, else what is wrong (with the
    worker's host name)."""
    path = Path(work) / RECORD_FILE
    host = socket.gethostname()
    try:
        if _record_digest(Path(work)) == seen:
            return None
        return f"another experiment's record ({path} differs) on host {host}"
    except OSError as e:
        return f"not readable on host {host} ({e.strerror or e})"


def _execute_on_dask(execute, work: str, spec: RunSpec, threads: int, seen: str, shares: dict[str, int]) -> dict:
    """One run on a Dask worker (in the worker's process: a nanny's worker may not start processes of its own),
    with ``threads`` torch threads (0: its machine's CPUs shared among the task slots there, ``shares``)."""
    from distributed import get_worker

    from pipelines.common.memory import keep_freed_memory
    from pipelines.common.threads import choose_threads, passive_wait_env

    worker = get_worker()
    problem = sees_work(work, seen)
    if problem:
        raise FolderError(Path(work), f"{problem} on Dask worker {worker.address}", _SHARED)
    passive_wait_env()  # before torch starts in this worker process (a task's imports start it)
    keep_freed_memory()
    ended = _end_with_task(worker, worker.get_current_task())
    try:
        share = shares.get(worker.address, worker.state.nthreads)  # a worker that joined later: its own slots
        return execute(work, spec, threads or choose_threads(0, share=share), False)
    finally:
        ended.set()


def _end_with_task(worker, key):
    """The worker process ends when its run's experiment is gone (the nanny starts a fresh one): a Dask worker does
    not stop a task whose client left, it marks it cancelled and lets it run, and the run would go on writing into
    a work folder that a rerun then finds held by another process. Returns the Event that ends the watch."""
    import threading

    ended = threading.Event()

    def watch() -> None:
        while not ended.wait(1.0):
            task = worker.state.tasks.get(key)
            if task is None or task.state in ("cancelled", "released", "forgotten"):
                os._exit(1)

    threading.Thread(target=watch, daemon=True).start()
    return ended
