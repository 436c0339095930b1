"""Fixtures shared by the whole test tree."""
from __future__ import annotations

from pathlib import Path

import pytest
from tiny_dataset import write_tiny_dataset

from pipelines.common.memory import keep_freed_memory
from pipelines.common.threads import passive_wait_env

passive_wait_env()  # before torch is imported by any test module (see pipelines/common/threads.py)
keep_freed_memory()  # as the CLI does (see pipelines/common/memory.py)


@pytest.fixture
def tiny_dataset(tmp_path) -> tuple[Path, Path]:
    """A literal 4-object scene in the real layout (see tests/tiny_dataset.py)."""
    return write_tiny_dataset(tmp_path)


@pytest.fixture(scope="session")
def rule_benchmark(tmp_path_factory) -> tuple[Path, Path, Path]:
    """A small generated benchmark with its rule-label file, and its shards: (3RScan, 3DSSG_subset, shards)."""
    from oar_samplegen import SampleConfig, make_samples
    from pipelines.preprocess import PreprocessConfig, run

    root = tmp_path_factory.mktemp("rule_benchmark")
    make_samples(SampleConfig(out=str(root), scans=6, seed=11, density=0.03, progress=False))
    rscan, ssg = root / "3RScan", root / "3DSSG_subset"
    run(PreprocessConfig(rscan=str(rscan), ssg=str(ssg), out=str(root / "shards"), progress=False))
    return rscan, ssg, root / "shards"
