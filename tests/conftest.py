"""Fixtures shared by the whole test tree."""
from __future__ import annotations

from pathlib import Path

import pytest
from tiny_dataset import write_tiny_dataset

from pipelines.memory import keep_freed_memory
from pipelines.threads import passive_wait_env

passive_wait_env()  # before torch is imported by any test module (see pipelines/threads.py)
keep_freed_memory()  # as the CLI does (see pipelines/memory.py)


@pytest.fixture
def tiny_dataset(tmp_path) -> tuple[Path, Path]:
    """A literal 4-object scene in the real layout (see tests/tiny_dataset.py)."""
    return write_tiny_dataset(tmp_path)
