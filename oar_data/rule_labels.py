"""The directional labels a generated benchmark's own relation rule gives at every 15° (an OAR extension file).

The 3DSSG files carry directional labels in the reference frame only; off the cardinal frames the paper's
protocol leaves them undefined, and at 90° / 180° / 270° it re-indexes them by Π_θ. `oar make-samples` knows the
rule that made its labels (oar_samplegen/relations.py), so it writes beside the 3DSSG files what that rule
says for an observer turned by θ = 0, 15, ..., 345° (frame θ: the scene rotated actively by +θ about +z, as in
oar_data/frames.py). Layout of ``3DSSG_subset/oar_directional_rule.json`` (docs/formats.md)::

    {"format": "oar-directional-rule/1", "angles": [0, 15, ..., 345], "predicates": ["left", "right", "front",
     "behind"], "scans": {"<scan id>": [[subject_id, object_id, "<24 hex digits>"], ...], ...}}

Hex digit k of a row is the bit mask of the pair's labels at ``angles[k]`` (bit j: ``predicates[j]``). Every
scan of the benchmark is listed; a pair of a listed scan without a row has no directional label at any angle.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from oar_data.atomic import write_text
from oar_data.errors import JSONFormatError
from oar_data.ids import is_scan_id
from oar_data.layout import RULE_FILE  # noqa: F401  (its name, for the readers of this module)
from oar_data.types import DIRECTIONAL

RULE_FORMAT = "oar-directional-rule/1"
RULE_STEP = 15
RULE_ANGLES = tuple(range(0, 360, RULE_STEP))
_BITS = 1 << np.arange(len(DIRECTIONAL))

# scan id -> {(subject objectId, object objectId): (len(RULE_ANGLES), 4) uint8 labels in DIRECTIONAL order}
RulePairs = dict[tuple[int, int], np.ndarray]


def rule_index(theta: float) -> int | None:
    """Position of θ (degrees, modulo 360) in RULE_ANGLES, or None when the rule was not evaluated there."""
    if not float(theta).is_integer() or int(theta) % RULE_STEP:
        return None
    return RULE_ANGLES.index(int(theta) % 360)


def encode(labels: np.ndarray) -> str:
    """(len(RULE_ANGLES), 4) 0/1 -> one hex digit per angle."""
    return "".join(f"{m:x}" for m in (np.asarray(labels, np.int64) @ _BITS).tolist())


def decode(digits: str) -> np.ndarray:
    """One hex digit per angle -> (len(RULE_ANGLES), 4) uint8 (ValueError when not hex digits of that count)."""
    if len(digits) != len(RULE_ANGLES) or not all(c in "0123456789abcdef" for c in digits):
        raise ValueError(digits)
    masks = np.array([int(c, 16) for c in digits], np.int64)
    return ((masks[:, None] & _BITS[None, :]) > 0).astype(np.uint8)


def write_rule_file(path: str | os.PathLike, scans: dict[str, list[tuple[int, int, np.ndarray]]]) -> None:
    """scans: scan id -> rows (subject, object, (len(RULE_ANGLES), 4) labels), written in the given order."""
    body = {"format": RULE_FORMAT, "angles": list(RULE_ANGLES), "predicates": list(DIRECTIONAL),
            "scans": {scan: [[int(s), int(o), encode(lab)] for s, o, lab in rows] for scan, rows in scans.items()}}
    write_text(Path(path), json.dumps(body))


def read_rule_file(path: str | os.PathLike) -> dict[str, RulePairs]:
    """The file's labels per scan and pair; anything not as written by ``write_rule_file`` raises JSONFormatError
    naming the file and the item."""
    path = Path(path)
    try:
        body = json.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise JSONFormatError(path, "text", "UTF-8 JSON") from None
    except json.JSONDecodeError as e:
        raise JSONFormatError(path, f"line {e.lineno}: {e.msg}", "valid JSON") from None
    if not isinstance(body, dict):
        raise JSONFormatError(path, "top level", f"an object with format {RULE_FORMAT!r}")
    for key, want in (("format", RULE_FORMAT), ("angles", list(RULE_ANGLES)), ("predicates", list(DIRECTIONAL))):
        if body.get(key) != want:
            raise JSONFormatError(path, f"{key} = {body.get(key)!r}", f"{want!r} (this oar's rule-label layout)")
    if not isinstance(body.get("scans"), dict):
        raise JSONFormatError(path, "scans", "an object: scan id -> rows [subject_id, object_id, hex digits]")
    out: dict[str, RulePairs] = {}
    for scan, rows in body["scans"].items():
        if not is_scan_id(scan) or not isinstance(rows, list):
            raise JSONFormatError(path, f"scans[{scan!r}]", "a scan id with a list of rows")
        pairs: RulePairs = {}
        for k, row in enumerate(rows):
            parsed = _row(row)
            if parsed is None or parsed[0] in pairs:
                raise JSONFormatError(path, f"scans[{scan!r}][{k}] = {row!r}",
                                      f"[subject_id, object_id, {len(RULE_ANGLES)} hex digits] with two distinct "
                                      "objectIds, each pair once per scan")
            pairs[parsed[0]] = parsed[1]
        out[scan] = pairs
    return out


def _row(row) -> tuple[tuple[int, int], np.ndarray] | None:
    """One row of a scan -> ((subject, object), labels), or None when it is not as ``write_rule_file`` writes it."""
    if not (isinstance(row, list) and len(row) == 3 and isinstance(row[2], str)):
        return None
    s, o, digits = row
    if not all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in (s, o)) or s == o:
        return None
    try:
        return (s, o), decode(digits)
    except ValueError:
        return None


def edge_rule_labels(pairs: RulePairs, ids: list[int], edges: np.ndarray) -> np.ndarray:
    """A scan's rule pairs -> (E, len(RULE_ANGLES), 4) uint8 for a sub-graph's ``edges`` (local index pairs into
    ``ids``, the objects' objectIds); an edge without a row has no label at any angle."""
    none = np.zeros((len(RULE_ANGLES), len(DIRECTIONAL)), np.uint8)
    out = [pairs.get((ids[s], ids[o]), none) for s, o in np.asarray(edges).tolist()]
    return np.stack(out) if out else np.zeros((0,) + none.shape, np.uint8)


def protocol_disagreement(rule: np.ndarray, thetas=(90, 180, 270)) -> dict:
    """How the two protocols label frame θ: the rule's own labels there, and its 0° labels re-indexed by Π_θ.

    rule: (E, len(RULE_ANGLES), 4) an edge set's rule labels -> {θ: {predicate: {"permuted", "rule", "both"}}}
    edge counts, plus per θ "any": the edges whose four labels differ ("differ") and those with a directional
    label under either protocol ("labelled")."""
    from oar_data.frames import column_permutation

    rule = np.asarray(rule, bool)
    out = {}
    for theta in thetas:
        permuted = np.zeros_like(rule[:, 0])
        permuted[:, column_permutation(theta, DIRECTIONAL)] = rule[:, 0]
        own = rule[:, rule_index(theta)]
        per = {name: {"permuted": int(permuted[:, j].sum()), "rule": int(own[:, j].sum()),
                      "both": int((permuted[:, j] & own[:, j]).sum())} for j, name in enumerate(DIRECTIONAL)}
        per["any"] = {"differ": int((permuted != own).any(axis=1).sum()),
                      "labelled": int((permuted | own).any(axis=1).sum())}
        out[theta] = per
    return out
