"""`oar make-samples`: synthetic scans in the real 3RScan v2 + 3DSSG layout (oar_data.samplegen)."""
from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from oar_data.atomic import names_full_disk, remove
from oar_data.folders import owned_folder
from oar_data.samplegen import SampleConfig, Summary, make_samples


def _disk_mb(folder: Path) -> float:
    return sum(f.stat().st_size for f in folder.rglob("*") if f.is_file()) / 1e6


def render(summary: Summary, seconds: float) -> str:
    """Human-readable summary of one run."""
    v = np.array(summary.vertices)
    n = len(v)
    lines = [
        f"wrote {n} scans of {summary.environments} environments to {summary.out} in {seconds:.1f} s "
        f"({n / max(seconds, 1e-9):.2f} scans/s, {_disk_mb(Path(summary.out)):.1f} MB)",
        f"  train: {summary.scans['train']} scans, {summary.subgraphs['train']} sub-graphs; "
        f"validation: {summary.scans['validation']} scans, {summary.subgraphs['validation']} sub-graphs",
        f"  vertices per scan: median {int(np.median(v))}, min {int(v.min())}, max {int(v.max())}",
        f"  3RScan: {os.path.join(summary.out, '3RScan')}  3DSSG: {os.path.join(summary.out, '3DSSG_subset')}",
    ]
    return "\n".join(lines)


SETS = ("3RScan", "3DSSG_subset")  # what make_samples writes in OUT


def run(cfg: SampleConfig) -> Summary:
    """Generate the sample set with a progress bar of scans and print a summary. OUT is held for the run (one
    writer, no write through a link); a run that fails (a full disk) removes the sets it had begun, so that a
    rerun starts clean instead of refusing them."""
    start = time.perf_counter()
    with owned_folder(cfg.out, "oar make-samples") as out:
        before = {name: (out / name).exists() for name in SETS}
        try:
            with names_full_disk(out), tqdm(total=cfg.scans, unit="scan", desc="make-samples",
                                            disable=not cfg.progress) as bar:
                summary = make_samples(cfg, on_scan=lambda _scan_id: bar.update(1))
        except BaseException:
            for name in SETS:
                if cfg.overwrite or not before[name]:  # this run's own (an old one it replaced is gone already)
                    remove(out / name)
            raise
    print(render(summary, time.perf_counter() - start))
    return summary
