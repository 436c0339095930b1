"""Publishing a work folder's results without this machine's paths, and restoring a published report into a new
work folder elsewhere (`oar experiment --restore`), which then skips the published runs."""
from __future__ import annotations

import json
import os
import stat
from pathlib import Path

from oar_data.atomic import atomic_path, check_file_targets, check_target, write_text
from oar_data.errors import JSONFormatError, MissingFileError
from oar_data.jsonio import read_utf8
from oar_data.layout import METRICS_DIR, PUBLISHED_DIR, PUBLISHED_RUNS, RECORD_FILE, metrics_file
from pipelines.experiment.plan import check_row_name
from pipelines.experiment.work import read_metrics, read_record

PATH_NAMES = {"--work": "WORK", "--rscan": "RSCAN", "--ssg": "SSG"}


def portable(command: str) -> str:
    """A recorded command as published: absolute paths after --work / --rscan / --ssg become WORK / RSCAN / SSG
    (they name one machine's folders; relative ones are kept)."""
    words = command.split(" ")
    for i, word in enumerate(words[:-1]):
        if word in PATH_NAMES and os.path.isabs(words[i + 1]):
            words[i + 1] = PATH_NAMES[word]
    return " ".join(words)



def published_record(rec: dict) -> dict:
    """WORK/experiment.json as published: commands and dataset folders without this machine's paths."""
    bench = dict(rec["benchmark"])
    for key, name in (("rscan", "RSCAN"), ("ssg", "SSG")):
        if key in bench:
            bench[key] = name
    return rec | {"commands": [portable(c) for c in rec["commands"]], "benchmark": bench}


def restore(published: str, work: str) -> list[str]:
    """Start WORK from a published report (OUT/results: experiment.json and runs/ROW-seedN.json), so that
    `oar experiment --work WORK` on any machine regenerates the benchmark, skips the published runs (their hashes
    still match when the shards come out the same) and runs only what is missing. Returns the restored run keys.

    The publication is not trusted: every file is read and checked (plain regular files only, so a FIFO cannot
    block the restore; names and contents of runs oar writes) before anything is written. WORK is held
    (oar_data.folders.owned_folder: one writer, no write through a link in it) and must be new; its metrics/
    appears whole (one atomic folder) or not at all, then its experiment.json."""
    from oar_data.folders import owned_folder

    src = Path(published)
    rec = read_record(src)
    if rec is None:
        raise MissingFileError(src / RECORD_FILE, "published experiment record",
                               "OUT/results/experiment.json, written by `oar experiment --report WORK --out OUT`")
    runs = [_published_run(f) for f in sorted((src / PUBLISHED_DIR).glob(PUBLISHED_RUNS))]
    with owned_folder(work, "oar experiment --restore") as dst:
        metrics = dst / METRICS_DIR
        check_file_targets([dst / RECORD_FILE])
        check_target(metrics)
        if read_record(dst) is not None:
            raise ValueError(f"{dst / RECORD_FILE}: already there; expected a new work folder to restore into")
        if metrics.exists():
            raise ValueError(f"{metrics}: already there; expected a new work folder to restore into (move it away "
                             "if an earlier restore left it)")
        with atomic_path(metrics) as tmp:
            tmp.mkdir()
            for row, seed, text in runs:
                (tmp / row).mkdir(parents=True, exist_ok=True)  # inside the temporary oar just made
                (tmp / row / metrics_file(seed.removeprefix("seed"))).write_text(text, encoding="utf-8")
        write_text(dst / RECORD_FILE, json.dumps(rec, indent=1, allow_nan=False))
    return [f"{row}/{seed}" for row, seed, _ in runs]


def _published_run(f: Path) -> tuple[str, str, str]:
    """(row, "seedN", text) of a published run file, checked: a regular file (not a link, FIFO or device) named
    ROW-seedN.json whose row is a safe name, holding the metrics of that row and seed (work.read_metrics)."""
    row, seed = f.stem.rsplit("-", 1)
    check_row_name(f, row, JSONFormatError)  # a name, never a path
    if not (seed[4:].isascii() and seed[4:].isdigit()):  # isdigit alone takes '²', which int() refuses
        raise ValueError(f"{f}: file name {f.name!r}; expected ROW-seedN.json")
    mode = f.lstat().st_mode
    if not stat.S_ISREG(mode):
        kind = "a symbolic link" if stat.S_ISLNK(mode) else "not a regular file (a folder, FIFO, socket or device)"
        raise JSONFormatError(f, kind, "a published metrics file, a plain file (`oar experiment --report` writes "
                              "one per run)")
    m = read_metrics(f)
    if (m["row"], f"seed{m['seed']}") != (row, seed):  # so the restored file is where the next run looks for it
        raise JSONFormatError(f, f"row {m['row']!r}, seed {m['seed']}", f"the run its name gives ({row}, {seed})")
    return row, seed, read_utf8(f, JSONFormatError, "a published metrics file (UTF-8)")
