"""Publishing a work folder's results without this machine's paths, and restoring a published report into a new
work folder elsewhere (`oar experiment --restore`), which then skips the published runs."""
from __future__ import annotations

import json
import os
from pathlib import Path

from oar_data.atomic import write_text
from oar_data.errors import MissingFileError
from oar_data.ids import check_scan_id
from pipelines.experiment.work import read_record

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
    still match when the shards come out the same) and runs only what is missing. Returns the restored run keys."""
    src, dst = Path(published), Path(work)
    if read_record(dst) is not None:
        raise ValueError(f"{dst / 'experiment.json'}: already there; expected a new work folder to restore into")
    rec = read_record(src)
    if rec is None:
        raise MissingFileError(src / "experiment.json", "published experiment record",
                               "OUT/results/experiment.json, written by `oar experiment --report WORK --out OUT`")
    keys = []
    for f in sorted((src / "runs").glob("*-seed*.json")):
        row, seed = f.stem.rsplit("-", 1)
        check_scan_id(f, "row", row)  # a name, never a path
        if not seed[4:].isdigit():
            raise ValueError(f"{f}: file name {f.name!r}; expected ROW-seedN.json")
        (dst / "metrics" / row).mkdir(parents=True, exist_ok=True)
        write_text(dst / "metrics" / row / f"{seed}.json", f.read_text(encoding="utf-8"))
        keys.append(f"{row}/{seed}")
    dst.mkdir(parents=True, exist_ok=True)
    write_text(dst / "experiment.json", json.dumps(rec, indent=1, allow_nan=False))
    return keys

