"""`oar make-samples`: synthetic scans in the real 3RScan v2 + 3DSSG layout (oar_samplegen)."""
from __future__ import annotations

import os
import re
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from oar_data.atomic import names_full_disk, remove
from oar_data.errors import FolderError
from oar_data.folders import owned_folder
from oar_data.ids import is_scan_id
from oar_data.layout import (
    ALIGNED,
    CLASSES_TXT,
    RELATIONSHIPS_TXT,
    RSCAN_DIR,
    RSCAN_JSON,
    SEGS,
    SEMSEG,
    SSG_DIR,
    UNALIGNED,
    relationships_file,
    scans_file,
)
from oar_data.schema import SPLITS
from oar_samplegen import SampleConfig, Summary, make_samples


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


SETS = (RSCAN_DIR, SSG_DIR)  # what make_samples writes in OUT
SCAN_FILES = frozenset((ALIGNED, UNALIGNED, SEMSEG, SEGS))
SSG_FILES = frozenset((CLASSES_TXT, RELATIONSHIPS_TXT, *(relationships_file(s) for s in SPLITS),
                       *(scans_file(s) for s in SPLITS)))
TEMP = re.compile(r"\.?(.+?)(\.[0-9a-f]{32})?\.tmp")  # oar_data.atomic's temporaries, left by a killed run


def _is_one_of(p: Path, names: frozenset) -> bool:
    m = TEMP.fullmatch(p.name)
    return p.is_file() and not p.is_symlink() and (p.name in names or m is not None and m.group(1) in names)


def foreign_in_set(folder: Path) -> Path | None:
    """The first entry of a sample set (OUT/3RScan or OUT/3DSSG_subset) that make-samples does not write, or None
    when all of it is its own: only such a set is replaced (--overwrite) or removed after a failure."""
    if folder.is_symlink() or not folder.is_dir():
        return folder
    for p in sorted(folder.iterdir()):
        if folder.name == SSG_DIR:
            ok = _is_one_of(p, SSG_FILES)
        elif p.is_dir() and not p.is_symlink() and is_scan_id(p.name):
            bad = next((q for q in sorted(p.iterdir()) if not _is_one_of(q, SCAN_FILES)), None)
            if bad is not None:
                return bad
            ok = True
        else:
            ok = _is_one_of(p, frozenset((RSCAN_JSON,)))
        if not ok:
            return p
    return None


def check_replaceable(out: Path) -> None:
    """Before --overwrite deletes the sets in OUT: each holds only what make-samples writes; else FolderError
    naming the first other file (nothing is deleted)."""
    for name in SETS:
        bad = foreign_in_set(out / name) if (out / name).exists() else None
        if bad is not None:
            raise FolderError(bad, "not written by `oar make-samples`", "only the files of a sample set in a set it "
                              "replaces (nothing was deleted): move it out of the folder, or choose another OUT")


def run(cfg: SampleConfig) -> Summary:
    """Generate the sample set with a progress bar of scans and print a summary. OUT is held for the run (one
    writer, no write through a link); a run that fails (a full disk) removes the sets it had begun, so that a
    rerun starts clean instead of refusing them."""
    start = time.perf_counter()
    with owned_folder(cfg.out, "oar make-samples") as out:
        if cfg.overwrite:
            check_replaceable(out)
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
