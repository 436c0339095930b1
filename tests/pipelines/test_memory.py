"""pipelines.common.memory: glibc keeps a freed large array's pages for the next one, unless the user chose settings."""
import platform
import subprocess
import sys

from pipelines.common import memory

GLIBC = platform.system() == "Linux" and platform.libc_ver()[0] == "glibc"

# Faults taken while a second 64 MiB array is filled, after a first one of that size was freed.
SNIPPET = """
import resource, sys
import numpy as np
from pipelines.common.memory import keep_freed_memory
applied = keep_freed_memory() if sys.argv[1] == "keep" else False
a = np.ones(8 << 20); del a
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
b = np.ones(8 << 20)
print(int(applied), resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def faults(mode: str) -> tuple[int, int]:
    env = {k: v for k, v in __import__("os").environ.items() if k not in memory.USER_SETTINGS}
    out = subprocess.run([sys.executable, "-c", SNIPPET, mode], capture_output=True, text=True, check=True, env=env)
    applied, count = out.stdout.split()
    return int(applied), int(count)


def test_a_freed_large_array_is_reused_without_page_faults():
    kept, default = faults("keep"), faults("default")
    if not GLIBC:  # the thresholds are glibc's: elsewhere nothing is applied
        assert kept[0] == 0 and default[0] == 0
        return
    assert kept[0] == 1 and default[0] == 0
    # By default the 64 MiB are fresh pages again: at least one fault per 2 MiB (numpy asks for huge pages),
    # 16,384 with 4 KiB pages; kept, the freed pages are reused.
    assert default[1] >= 32 and kept[1] < default[1] / 10


def test_user_settings_are_left_alone(monkeypatch):
    monkeypatch.setenv("MALLOC_TRIM_THRESHOLD_", "131072")
    assert memory.keep_freed_memory() is False
    monkeypatch.delenv("MALLOC_TRIM_THRESHOLD_")
    monkeypatch.setattr(memory.platform, "system", lambda: "Darwin")
    assert memory.keep_freed_memory() is False
