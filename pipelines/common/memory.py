"""Keep freed memory in the process for the next array instead of handing it back to the kernel each time.

glibc's malloc serves a request above its mmap threshold (dynamic, from 128 KiB up to 32 MiB) with fresh pages
from the kernel and unmaps them when the array is freed; it also returns the heap's free top above 128 KiB.
Every such array is then paid for again: a page fault and a zeroed page per 4 KiB. Evaluation allocates many
arrays of several MB per frame (predictions, candidate rankings), so raising both thresholds cuts the page
faults of `oar evaluate` and its metrics time, with the same peak memory (``bench/bench_malloc.py``; the figures
are in docs/performance.md). The cost: memory a process freed stays
reserved to it for reuse (its free heap top up to ``TRIM_BYTES``; freed chunks below live ones, as always), so a
process stays near its peak heap size until it exits.

Only glibc (Linux) has these knobs; elsewhere, or when the user set glibc's own MALLOC_* variables or
GLIBC_TUNABLES, nothing is changed.
"""
from __future__ import annotations

import ctypes
import os
import platform

M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3  # glibc's <malloc.h> parameter numbers
MMAP_BYTES = 256 << 20   # requests up to 256 MiB come from the heap, whose pages are reused
TRIM_BYTES = 1 << 30     # the heap top is returned to the kernel only beyond 1 GiB free
USER_SETTINGS = ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_", "GLIBC_TUNABLES")


def keep_freed_memory() -> bool:
    """Raise glibc's mmap and trim thresholds for this process; True when applied (see the module docstring)."""
    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return False
    if any(os.environ.get(name) for name in USER_SETTINGS):
        return False
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return False
    libc.mallopt.argtypes, libc.mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return bool(libc.mallopt(M_MMAP_THRESHOLD, MMAP_BYTES)) and bool(libc.mallopt(M_TRIM_THRESHOLD, TRIM_BYTES))
