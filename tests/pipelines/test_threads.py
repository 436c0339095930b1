"""pipelines.common.threads: thread count from the affinity mask, --threads override, passive waiting by default."""
import os

import pytest

from pipelines.common import threads


def test_thread_count_follows_the_affinity_mask_not_the_machine(monkeypatch):
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    monkeypatch.setattr(os, "cpu_count", lambda: 64)
    assert threads.usable_cpus() == 2
    assert threads.choose_threads() == 1


def test_thread_count_is_shared_between_processes_and_overridden_by_request(monkeypatch):
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(9)), raising=False)
    assert threads.choose_threads() == 8  # one CPU is left over
    assert threads.choose_threads(0, share=2) == 4
    assert threads.choose_threads(0, share=16) == 1
    assert threads.choose_threads(3, share=2) == 3
    with pytest.raises(ValueError, match="requested = -1"):
        threads.choose_threads(-1)


def test_passive_wait_is_set_unless_the_user_chose(monkeypatch):
    monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)
    threads.passive_wait_env()
    assert os.environ["OMP_WAIT_POLICY"] == "PASSIVE"
    monkeypatch.setenv("OMP_WAIT_POLICY", "ACTIVE")
    threads.passive_wait_env()
    assert os.environ["OMP_WAIT_POLICY"] == "ACTIVE"
