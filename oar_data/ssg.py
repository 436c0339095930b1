"""Reader for the 3DSSG_subset relationships JSON and split lists."""
from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

from oar_data.errors import JSONFormatError, MissingFileError, RelIndexError, UnknownObjectError
from oar_data.types import SubGraph, Vocabulary


def load_json(path: str | os.PathLike):
    """json.load with the dataset's errors: a missing file or malformed JSON names the file and position."""
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(path, "file", "an existing JSON file")
    try:
        with open(path, "rb") as f:
            return json.load(f)
    except json.JSONDecodeError as e:
        raise JSONFormatError(path, f"line {e.lineno} column {e.colno}: {e.msg}", "valid JSON") from None


@dataclass(frozen=True)
class Filtered:
    """What the reader dropped: objects of a raw label outside the 160 classes (and their rows)."""

    dropped_objects: int
    dropped_rows: int


def _parse_entry(path: Path, k: int, entry, vocab: Vocabulary) -> SubGraph:
    where = f"scans[{k}]"
    if not isinstance(entry, dict) or not {"scan", "split", "objects", "relationships"} <= set(entry):
        raise JSONFormatError(path, where, "an object with keys scan, split, objects, relationships")
    try:
        objects = {int(i): str(label) for i, label in entry["objects"].items()}
    except (AttributeError, ValueError, TypeError):
        raise JSONFormatError(path, f"{where}.objects", "a mapping of integer ids to labels") from None
    rows = []
    for r, row in enumerate(entry["relationships"]):
        item = f"{where} (scan {entry['scan']}, split {entry['split']}) relationships[{r}]"
        # A 5th element is the score of our own predicted-graph export; the 3DSSG files have 4.
        if not (isinstance(row, list) and len(row) in (4, 5)) or len(row) == 5 and not isinstance(row[4], (int, float)):
            raise JSONFormatError(path, item, "[subject_id, object_id, rel_idx, name] (optionally a 5th score)")
        s, o, idx, name = row[:4]
        if not all(isinstance(v, int) for v in (s, o, idx)):
            raise JSONFormatError(path, f"{item} = {row}", "integer subject_id, object_id and rel_idx")
        for oid in (s, o):
            if oid not in objects:
                raise UnknownObjectError(path, f"{item} = {row} names object {oid}", f"one of the objects {sorted(objects)}")
        if not 1 <= idx < len(vocab.relationships):
            raise RelIndexError(path, f"{item} rel_idx {idx}", f"1..{len(vocab.relationships) - 1}")
        if vocab.relationships[idx] != name:
            raise RelIndexError(path, f"{item} rel_idx {idx} named {name!r}", f"name {vocab.relationships[idx]!r}")
        rows.append((s, o, idx, name))
    return SubGraph(scan=str(entry["scan"]), split=int(entry["split"]), objects=objects, relationships=tuple(rows))


def read_relationships(path: str | os.PathLike, vocab: Vocabulary) -> list[SubGraph]:
    """All sub-graphs of a relationships_*.json, in file order, validated against the vocabulary."""
    path = Path(path)
    data = load_json(path)
    if not isinstance(data, dict) or not isinstance(data.get("scans"), list):
        raise JSONFormatError(path, "top level", 'an object {"scans": [...]}')
    return [_parse_entry(path, k, e, vocab) for k, e in enumerate(data["scans"])]


def filter_to_classes(sg: SubGraph, vocab: Vocabulary) -> tuple[SubGraph, Filtered]:
    """Drop objects whose raw label is not exactly one of the 160 classes (as the benchmark does), and their rows."""
    keep = {i: lab for i, lab in sg.objects.items() if lab in vocab.classes}
    rows = tuple(r for r in sg.relationships if r[0] in keep and r[1] in keep)
    out = SubGraph(scan=sg.scan, split=sg.split, objects=keep, relationships=rows)
    return out, Filtered(len(sg.objects) - len(keep), len(sg.relationships) - len(rows))


def read_split_list(path: str | os.PathLike) -> list[str]:
    """train_scans.txt / validation_scans.txt: one scan id per line."""
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(path, "file", "a split list with one scan id per line")
    return [line.strip() for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]
