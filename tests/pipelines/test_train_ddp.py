"""`oar train` under torchrun with 2 processes (gloo): equal batches per rank, rank 0 writes the run."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from pipelines.training.checkpoint import load

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_two_process_torchrun(tiny_shards, tmp_path):
    out = tmp_path / "ddp"
    torchrun = Path(sys.executable).with_name("torchrun")
    cmd = [str(torchrun), "--standalone", "--nproc_per_node=2", str(ROOT / "cli.py"), "train", "--shards",
           str(tiny_shards), "--out", str(out), "--epochs", "2", "--warmup-epochs", "1"]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env, cwd=ROOT)
    assert res.returncode == 0, res.stderr[-3000:]
    assert res.stdout.count("best validation") == 1  # only rank 0 reports
    steps = [json.loads(x) for x in (out / "log.jsonl").read_text().splitlines()]
    # 1 train sub-graph, 2 ranks: padded to one batch per rank, so 1 step per epoch on each rank.
    assert [r["step"] for r in steps if r["kind"] == "step"] == [1, 2]
    assert load(out / "last.pt")["epoch"] == 1
