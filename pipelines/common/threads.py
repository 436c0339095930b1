"""How many torch threads a process uses, and how idle threads wait.

On a shared 2-core machine OpenMP's default policy keeps idle worker threads spinning for a while after each
parallel region; beside another CPU-bound process those spinning threads steal the cores the real work needs
(docs/performance.md, `step.py busy`). ``OMP_WAIT_POLICY=PASSIVE`` makes idle threads sleep.
It must be in the environment before torch starts its OpenMP runtime, so ``cli.py`` and the tests set it first
(``passive_wait_env``); a value the user set is kept.
"""
from __future__ import annotations

import os

PASSIVE = {"OMP_WAIT_POLICY": "PASSIVE"}


def passive_wait_env() -> None:
    """Set OMP_WAIT_POLICY=PASSIVE unless the user chose a policy (call before torch is imported)."""
    for key, value in PASSIVE.items():
        os.environ.setdefault(key, value)


def usable_cpus() -> int:
    """CPUs this process may run on (its affinity mask; a container's or taskset's limit), not the machine's."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not Linux
        return max(1, os.cpu_count() or 1)


def choose_threads(requested: int = 0, share: int = 1) -> int:
    """``requested`` if > 0 (``--threads``), else one CPU fewer than this process may use, divided among ``share``
    processes (>= 1): what ``--threads 0`` means for every command that runs the model. Why one fewer: the step is
    thousands of small kernels; on a 2-core machine 2 threads are barely faster than 1 when idle but several times
    slower beside one busy process (spinning threads), and slower when idle with passive waiting, while 1 thread
    keeps its speed (`python bench/step.py busy`; the figures are in docs/performance.md). The spare CPU also serves
    the data loading, the metrics threads and other processes."""
    if requested < 0 or share < 1:
        raise ValueError(f"threads: requested = {requested}, share = {share}; expected requested >= 0, share >= 1")
    return requested if requested > 0 else max(1, (usable_cpus() - 1) // share)


def set_threads(requested: int = 0, share: int = 1) -> int:
    """Apply ``choose_threads`` to torch (intra-op) and return the number used."""
    import torch

    n = choose_threads(requested, share)
    torch.set_num_threads(n)
    return n
