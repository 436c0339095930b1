"""`oar turn-dataset`: per frame θ, a copy of a 3RScan + 3DSSG dataset in its own formats with the scene turned.

Frame θ is that of oar_data/frames.py: the scene rotated actively by +θ about +z. Another code base reads
``OUT/frame-<θ>/3RScan`` and ``OUT/frame-<θ>/3DSSG_subset`` unchanged and sees frame θ. Per scan the files a
reader uses are written: both labels PLYs, each turned in its own frame (same format, header, faces and vertex
order as the input, so the segments file is copied as is), ``semseg.v2.json`` with its boxes turned, and
``3RScan.json`` with every transform T made ``R T Rᵀ``: the unaligned PLY moved by it is the turned aligned one
(``R T U = (R T Rᵀ)(R U)``). The relationships JSONs take the directional labels of frame θ (``label_source``):
Π_θ at a cardinal θ (the paper's protocol), the benchmark's rule labels (oar_data/rule_labels.py) at any other
multiple of 15°, or at every angle with ``directional="rule"``. Anything else is refused with the reason.

The folder: OUT is absent, empty, or holds the stamp ``oar_turn.json`` of this command for the same dataset and
labelling. A scan folder appears only when complete (written whole under a temporary name) and is then logged in
``OUT/frame-<θ>.log`` with its inputs' names, sizes and times: a rerun skips the logged scans whose inputs are
unchanged and redoes the rest (a fixed scan, say); the small files (3RScan.json, 3DSSG_subset) are rewritten on
every run. One scan that fails is recorded in ``OUT/frame-<θ>.json`` (written last) and the rest go on.
"""
from __future__ import annotations

import json
import math
import re
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from oar_data import layout
from oar_data.atomic import (
    append_line,
    atomic_path,
    check_target,
    dumps,
    held,
    make_dirs,
    remove,
    write_json,
    write_text,
)
from oar_data.errors import FolderError, MissingFileError
from oar_data.folders import LOCK, is_our_lock, owned_folder
from oar_data.frames import is_cardinal, permutation, rotate_points, rotation_z
from oar_data.hashing import digest
from oar_data.ids import is_scan_id
from oar_data.jsonio import load_json
from oar_data.layout import (
    ALIGNED,
    RSCAN_JSON,
    RULE_FILE,
    SEGS,
    SEMSEG,
    TURN_FRAME,
    TURN_STAMP,
    UNALIGNED,
    decode_transform,
    encode_transform,
    relationships_file,
    scans_file,
    turn_frame,
    turn_log,
    turn_record,
)
from oar_data.ply import VERTEX_DTYPE, read_ply
from oar_data.rscan import read_3rscan_json, read_semseg, transforms_by_scan
from oar_data.rule_labels import RULE_ANGLES, read_rule_file, rule_index
from oar_data.schema import SPLITS
from oar_data.ssg import read_relationships, read_split_list
from oar_data.types import DIRECTIONAL
from oar_data.vocab import read_vocabulary

STAMP = TURN_STAMP
STAMP_FORMAT = "oar-turn-dataset/1"
FRAME = TURN_FRAME
SCAN_FILES = (ALIGNED, UNALIGNED, SEMSEG, SEGS)  # what a reader of a scan folder uses; the rest is not carried
DIRECTIONAL_SOURCES = ("permuted", "rule")


@dataclass(frozen=True)
class TurnConfig:
    rscan: str
    ssg: str
    out: str
    frames: tuple[float, ...] = (90, 180, 270)
    directional: str = "permuted"  # "rule": the rule's labels at cardinal frames too (ShardSet(directional="rule"))
    jobs: int = 1
    overwrite: bool = False  # OUT holds turned copies of other inputs: replace them (only this command's folders)
    progress: bool = True

    def __post_init__(self):
        frames = tuple(self.frames)
        if not frames or not all(isinstance(t, (int, float)) and math.isfinite(t) for t in frames):
            raise ValueError(f"turn-dataset: frames = {self.frames!r}; expected one or more finite angles in degrees")
        keys = [frame_key(t) for t in frames]
        if len(set(keys)) != len(keys):
            raise ValueError(f"turn-dataset: frames = {self.frames!r}; expected distinct frames modulo 360")
        if self.directional not in DIRECTIONAL_SOURCES:
            raise ValueError(f"turn-dataset: directional = {self.directional!r}; expected one of "
                             f"{DIRECTIONAL_SOURCES}")
        if self.jobs == 0 or self.jobs < -1:
            raise ValueError(f"turn-dataset: jobs = {self.jobs}; expected a process count >= 1, or -1 for one per core")


def frame_key(theta: float) -> float:
    """θ modulo 360, an int where θ is whole (so 90 and 450 are one frame, named ``frame-90``)."""
    t = float(theta) % 360
    return int(t) if t.is_integer() else t


def label_source(theta: float, directional: str, has_rule: bool) -> str:
    """Where frame θ's directional labels come from: "permuted" (Π_θ) or "rule"; ValueError with the reason when
    frame θ has none (the 3DSSG files define them in the reference frame only)."""
    at_rule = has_rule and rule_index(theta) is not None
    if directional == "rule" and not has_rule:
        raise ValueError(f"turn-dataset: directional = 'rule' needs rule labels ({layout.SSG_DIR}/{RULE_FILE}, "
                         "written by `oar make-samples`); this dataset has none")
    if at_rule and (directional == "rule" or not is_cardinal(theta)):
        return "rule"
    if is_cardinal(theta):
        return "permuted"
    if has_rule:
        raise ValueError(f"turn-dataset: frame {theta}: the rule labels of {RULE_FILE} were evaluated at multiples of "
                         f"{RULE_ANGLES[1]}° only; expected one of those or a cardinal frame")
    raise ValueError(f"turn-dataset: frame {theta} is not cardinal and the dataset has no rule labels "
                     f"({layout.SSG_DIR}/{RULE_FILE}): its directional labels are given in the reference frame, "
                     "and only 0/90/180/270° carry them over (re-indexed by Π_θ); at other angles "
                     "left/right/front/behind are undefined. Expected frames among 0, 90, 180, 270")


# ---------------------------------------------------------------- PLY

# Rows are turned in blocks of this many bytes, so that a block's masks and run arrays stay in the L2 cache (1 MiB
# here): measured on a 95k-row PLY, 1 MiB blocks were ~5% slower and 64 KiB blocks ~20% (per-block overhead).
_BLOCK = 1 << 18
_NL, _SPACE, _MINUS, _PLUS = 10, 32, ord("-"), ord("+")
_FROM_X, _FROM_REST = 1, 2  # codes of the output bytes copied from the input (distinct from '-' and ' ')


def _data_start(data: bytes) -> int:
    """Offset of the first byte after ``end_header`` (read_ply has checked the header already)."""
    m = re.search(rb"^end_header[ \t]*\r?\n", data, re.M)
    return m.end()


def _turn_ascii(data: bytes, start: int, n: int, theta: int) -> list | None:
    """The PLY text, as buffers to write in order, with each vertex row's x and y tokens moved and their signs
    flipped for a cardinal θ (exactly rotate_points' values, whose factors are 0 and ±1), the rest of every byte
    kept: formatting 80k rows anew costs ~0.4 s, this ~25 ms (bench/turn_dataset.py). None where the first n rows
    are not single-space separated, 11 tokens each (the caller then writes the rotated values instead)."""
    if n == 0:
        return [data]
    c, s = {90: (0, 1), 180: (-1, 0), 270: (0, -1)}[theta]
    # x' = c x - s y, y' = s x + c y: each is ±x or ±y; per output token (which input token, its sign flipped).
    plan = [(0, a < 0) if a else (1, b < 0) for a, b in ((c, -s), (s, c))]
    body = np.frombuffer(data, np.uint8, offset=start)
    pieces, pos, left, width = [memoryview(data)[:start]], 0, n, _BLOCK
    while left:
        block = body[pos:pos + width]
        sep = np.flatnonzero(block <= _SPACE)  # one compare; other control bytes are token bytes, dropped below
        kind = block[sep]
        ok = (kind == _SPACE) | (kind == _NL)
        if not ok.all():
            sep, kind = sep[ok], kind[ok]
        m = min(np.count_nonzero(kind == _NL), left)  # the block's whole rows
        if m == 0:
            if pos + width >= len(body):
                return None  # fewer than n rows
            width *= 2  # a row longer than the block
            continue
        # Exactly 10 spaces, then a newline, per row: the separators of the m rows fall in groups of 11.
        grid = kind[:11 * m].reshape(m, 11) if len(kind) >= 11 * m else None
        if grid is None or (grid[:, 10] != _NL).any() or (grid[:, :10] != _SPACE).any():
            return None
        sep = sep[:11 * m].reshape(m, 11)
        end = int(sep[-1, 10]) + 1
        rows = _turn_rows(block[:end], sep, plan)
        if rows is None:
            return None
        pieces.append(rows)
        pos, left, width = pos + end, left - m, _BLOCK
    pieces.append(memoryview(data)[start + pos:])
    return pieces


def _turn_rows(rows: np.ndarray, sep: np.ndarray, plan) -> np.ndarray | None:
    """Whole rows (uint8) turned; sep: (m, 11) offsets of each row's 10 spaces and newline. Each output row is
    [-] |a| ' ' [-] |b| rest (rest: from the space after y through the newline; a '+' sign is dropped, as a '-'
    written anew is), with a, b the tokens ``plan`` names. The bytes that keep their order are copied as one
    stream, by a boolean compaction and a masked assignment (byte-wide passes; a gather index per byte needs an
    int32 cumsum over the block, 2x slower here): at 180° all but the signs, at 90° and 270° |y| and the rest,
    with |x| moved behind |y| by a small (rows, width) index."""
    m = len(sep)
    s1, s2, nl = sep[:, 0], sep[:, 1], sep[:, 10]
    row_start = np.concatenate([[0], nl[:-1] + 1])
    if (s1 <= row_start).any() or (s2 <= s1 + 1).any():
        return None  # an empty x or y token
    neg, signed = [], []
    for lo in (row_start, s1 + 1):  # x, y: sign flag and whether a sign byte is there
        first = rows[lo]
        neg.append(first == _MINUS)
        signed.append(neg[-1] | (first == _PLUS))
    mag = (s1 - row_start - signed[0], s2 - s1 - 1 - signed[1])
    rest = nl + 1 - s2
    (ka, fa), (kb, fb) = plan
    minus = (neg[ka] ^ fa, neg[kb] ^ fb)
    stream = np.tile(np.array([False, True]), 2 * m)  # runs alternate: dropped, kept
    if ka == 0:  # 180°: x, y in place; the stream is all but the sign bytes
        kept = np.repeat(stream, np.stack([signed[0], mag[0] + 1, signed[1], mag[1] + rest], axis=1).ravel())
        runs = np.stack([minus[0], mag[0] + 1, minus[1], mag[1] + rest], axis=1).ravel()
        out = np.repeat(np.tile(np.array([_MINUS, _FROM_REST, _MINUS, _FROM_REST], np.uint8), m), runs)
        out[out == _FROM_REST] = rows[kept]
        return out
    y_at = s1 + 1 + signed[1] - row_start
    kept = np.repeat(stream[:2 * m], np.stack([y_at, nl + 1 - row_start - y_at], axis=1).ravel())
    runs = np.stack([minus[0], mag[1], np.ones(m, np.int64), minus[1], mag[0], rest], axis=1)
    out = np.repeat(np.tile(np.array([_MINUS, _FROM_REST, _SPACE, _MINUS, _FROM_X, _FROM_REST], np.uint8), m),
                    runs.ravel())
    to_rest = out == _FROM_REST  # before |x| is written: a copied byte may read as the code
    # |x| as `width` bytes a row: the bytes past it land in that row's rest, which the stream then overwrites.
    width = int(mag[0].max())
    row_len = minus[0] + mag[1] + 1 + minus[1] + mag[0] + rest
    col = np.arange(width, dtype=np.int32)  # int32 (a block is far below 2 GiB): half the index traffic
    src = ((row_start + signed[0]).astype(np.int32)[:, None] + col).ravel()  # flat: numpy's fast 1-d take, put
    dst = ((np.cumsum(row_len) - row_len + minus[0] + mag[1] + 1 + minus[1]).astype(np.int32)[:, None] + col).ravel()
    if (width - mag[0] > rest).any():  # a long x beside a short row would spill past its rest: exact bytes only
        take = (col < mag[0][:, None]).ravel()
        src, dst = src[take], dst[take]
    out[dst] = rows[src]
    out[to_rest] = rows[kept]
    return out


def turn_ply(src: Path, dst: Path, theta: float, data: bytes | None = None) -> str:
    """Write ``src`` turned by θ to ``dst`` in its own format; returns the format. read_ply validates it first.
    data: the file's bytes, where the caller has them (read from ``src`` otherwise); checked and turned alike."""
    data = src.read_bytes() if data is None else data
    scan = read_ply(src, data)
    start = _data_start(data)
    binary = not re.search(rb"^format ascii ", data[:start], re.M)
    fmt = "binary_little_endian" if binary else "ascii"
    key = frame_key(theta)
    out = None
    if key == 0:
        out = [data]
    elif is_cardinal(key) and binary:  # the vertex records in place: faces and header stay byte for byte
        n = len(scan.vertices)
        rec = np.frombuffer(data, VERTEX_DTYPE, count=n, offset=start).copy()
        turned = rotate_points(scan.vertices, key)
        rec["x"], rec["y"] = turned[:, 0], turned[:, 1]
        out = [memoryview(data)[:start], rec.view(np.uint8), memoryview(data)[start + n * VERTEX_DTYPE.itemsize:]]
    elif is_cardinal(key):
        out = _turn_ascii(data, start, len(scan.vertices), key)
    if out is None:  # another angle, or irregular ASCII rows: the rotated values, written anew (9 digits)
        from oar_samplegen.ply_writer import write_ply

        write_ply(dst, rotate_points(scan.vertices, key), scan.colors, scan.object_ids, scan.global_ids,
                  scan.nyu40, scan.eigen13, scan.rio27, scan.faces, binary=binary)
    else:
        with atomic_path(dst) as tmp, open(tmp, "xb") as fh:
            fh.writelines(out)  # the pieces in order: no joined copy of the file
    return fmt


# ---------------------------------------------------------------- JSON files


def _turn_vector(values, rot: np.ndarray) -> list[float]:
    return [float(v) for v in rot @ np.asarray(values, np.float64)]


def turn_semseg(data: dict, theta: float) -> dict:
    """semseg.v2.json content with every box turned: centroid and axes (column-major 3x3, axes as columns)
    rotated, lengths kept; a ``dominantNormal`` (a direction, in real files) rotated too."""
    rot = rotation_z(theta)
    for g in data["segGroups"]:
        obb = g["obb"]
        obb["centroid"] = _turn_vector(obb["centroid"], rot)
        axes = np.asarray(obb["normalizedAxes"], np.float64).reshape(3, 3).T
        obb["normalizedAxes"] = [float(v) for v in (rot @ axes).T.ravel()]
        if isinstance(g.get("dominantNormal"), list) and len(g["dominantNormal"]) == 3:
            g["dominantNormal"] = _turn_vector(g["dominantNormal"], rot)
    return data


def turn_rscan_json(data: list, theta: float) -> list:
    """3RScan.json with each rescan transform T (and each per-instance ``rigid`` transform) made R T Rᵀ: both frames
    it maps between are turned by R."""
    rot = np.eye(4)
    rot[:3, :3] = rotation_z(theta)
    for env in data:
        for scan in env.get("scans", []):
            items = [scan] + [r for r in scan.get("rigid", []) if isinstance(r, dict)]
            for item in items:
                if item.get("transform") is not None:
                    item["transform"] = encode_transform(rot @ decode_transform(item["transform"]) @ rot.T)
    return data


def turn_relationships(data: dict, theta: float, source: str, vocab, rule: dict | None) -> dict:
    """A relationships JSON (validated by read_relationships) with frame θ's directional rows: each renamed by Π_θ
    with its rel_idx, or (``source="rule"``) replaced by the rule's labels at θ for every ordered pair of the
    sub-graph's objects, after its other rows."""
    index = {name: vocab.relationships.index(name) for name in DIRECTIONAL}
    perm = permutation(frame_key(theta)) if source == "permuted" else None
    k = rule_index(theta) if source == "rule" else None
    for entry in data["scans"]:
        rows = entry["relationships"]
        if perm is not None:
            for row in rows:
                if row[3] in perm:
                    row[3] = perm[row[3]]
                    row[2] = index[row[3]]
            continue
        ids = {int(i) for i in entry["objects"]}
        kept = [row for row in rows if row[3] not in index]
        for (s, o), labels in rule[entry["scan"]].items():
            if s in ids and o in ids:
                kept += [[s, o, index[name], name] for j, name in enumerate(DIRECTIONAL) if labels[k, j]]
        entry["relationships"] = kept
    return data


def turn_rule(rule_path: Path, theta: float, source: str) -> tuple[str | None, str]:
    """The rule file of frame θ (rows' hex digits rotated: angle φ there is φ + θ here) and what was done; None
    where it cannot be carried: at a cardinal θ labelled by Π_θ it would contradict the relationships wherever the
    rule's own labels at θ differ from Π_θ's (preprocess checks they agree at 0°)."""
    body = load_json(rule_path)
    read_rule_file(rule_path)  # validated
    k = rule_index(theta)
    if source == "permuted":
        perm = permutation(frame_key(theta))
        cols = [DIRECTIONAL.index(perm[name]) for name in DIRECTIONAL]
        differ = 0
        for rows in body["scans"].values():
            for _, _, digits in rows:
                mask = int(digits[0], 16)
                moved = sum(1 << cols[j] for j in range(len(DIRECTIONAL)) if mask >> j & 1)
                differ += moved != int(digits[k], 16)
        if differ:
            return None, (f"left out: at {theta}° the rule's own labels differ from Π_θ's for {differ} pairs "
                          f"(use directional='rule' for the rule's labels)")
    for rows in body["scans"].values():
        for row in rows:
            row[2] = row[2][k:] + row[2][:k]
    return dumps(body, rule_path), "carried, turned"


# ---------------------------------------------------------------- one scan


def turn_scan(src: Path, dst: Path, theta: float, root: str) -> dict:
    """Write scan folder ``dst`` whole (under a temporary name) from ``src``; never raises: the reason is
    returned, so one bad scan does not stop the run. ``root``: OUT, held in this process too (a worker's own)."""
    try:
        with held(root), atomic_path(dst) as tmp:
            tmp.mkdir()
            plys, formats = {}, {}  # plys: name -> the bytes read, each PLY read once and checked as read
            for name in (ALIGNED, UNALIGNED):
                if (src / name).is_file():
                    data = (src / name).read_bytes()
                    same = next((p for p, d in plys.items() if d == data), None)
                    if same is not None:  # a reference's two PLYs are one file: turn it once
                        shutil.copyfile(tmp / same, tmp / name)
                    else:
                        formats[name] = turn_ply(src / name, tmp / name, theta, data)
                    plys[name] = data
            if not plys:
                raise MissingFileError(src / ALIGNED, "scan folder", f"{ALIGNED} or {UNALIGNED} in {src}")
            if (src / SEMSEG).is_file():
                read_semseg(src / SEMSEG)  # validated
                (tmp / SEMSEG).write_text(dumps(turn_semseg(load_json(src / SEMSEG), theta), src / SEMSEG))
            if (src / SEGS).is_file():
                shutil.copyfile(src / SEGS, tmp / SEGS)
        left = sorted(p.name for p in src.iterdir() if p.name not in SCAN_FILES)
        return {"scan": src.name, "error": None, "not_carried": left}
    except Exception as e:  # recorded per scan; the run goes on
        return {"scan": src.name, "error": f"{type(e).__name__}: {e}", "not_carried": []}


# ---------------------------------------------------------------- the folder


def scan_folders(rscan: Path) -> list[Path]:
    """The scan folders of --rscan (one per scan id), sorted."""
    return sorted(p for p in rscan.iterdir() if p.is_dir() and not p.is_symlink() and is_scan_id(p.name))


def scan_signature(src: Path) -> str:
    """A scan's inputs, cheap enough for 1,335 scans: the files read, by name, size and modification time."""
    stats = [[n, *((src / n).stat().st_size, (src / n).stat().st_mtime_ns)] for n in SCAN_FILES if (src / n).is_file()]
    return digest(stats)


def read_log(path: Path) -> dict[str, str]:
    """scan -> signature of the scans a frame's log says were finished (a line cut by a kill is ignored)."""
    done = {}
    if path.is_file() and not path.is_symlink():
        for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
            try:
                entry = json.loads(line)
                done[entry["scan"]] = entry["inputs"]
            except (ValueError, KeyError, TypeError):
                continue
    return done


def claim(out: Path, inputs: dict, overwrite: bool) -> None:
    """OUT is absent, empty, or this command's folder for the same dataset (with ``overwrite``, for any: its frame
    folders are removed); else FolderError naming what is there. Nothing but our own names is touched."""
    if not out.exists():
        return
    names = [p for p in out.iterdir() if not (p.name == LOCK and is_our_lock(p))]
    if not names:
        return
    stamp = out / STAMP
    how = (f"an empty folder or one `oar turn-dataset` wrote ({STAMP}): choose a new --out, or move these files "
           "away (nothing was deleted)")
    body = load_json(stamp, FolderError) if stamp.is_file() and not stamp.is_symlink() else None
    if not isinstance(body, dict) or body.get("format") != STAMP_FORMAT:
        raise FolderError(out, f"holds {', '.join(sorted(p.name for p in names)[:5])} and no {STAMP}", how)
    foreign = [p for p in names if p.name not in (STAMP, STAMP + ".tmp") and not FRAME.fullmatch(p.name)]
    if foreign:
        raise FolderError(foreign[0], "not written by `oar turn-dataset`", how)
    if {k: body.get(k) for k in inputs} != inputs:
        if not overwrite:
            raise FolderError(stamp, f"turned copies of another dataset or labelling ({body.get('rscan')}, "
                              f"{body.get('directional')})", f"those of this run ({inputs['rscan']}, "
                              f"{inputs['directional']}): rerun with --overwrite to replace them, or choose a new "
                              "--out")
        for p in names:
            if p.name != STAMP:
                remove(p)


def run(cfg: TurnConfig) -> dict:
    """Check every input and frame (nothing written yet), take OUT, write each frame; returns {θ: record}."""
    rscan, ssg = Path(cfg.rscan), Path(cfg.ssg)
    for d, what in ((rscan, "3RScan folder"), (ssg, "3DSSG_subset folder")):
        if not d.is_dir():
            raise MissingFileError(d, "folder", f"the {what}")
    vocab = read_vocabulary(ssg)
    meta = load_json(rscan / RSCAN_JSON)
    transforms_by_scan(read_3rscan_json(rscan / RSCAN_JSON))  # validated
    rels = {}
    for split in SPLITS:
        path = ssg / relationships_file(split)
        if path.is_file():
            subgraphs = read_relationships(path, vocab)
            rels[split] = (load_json(path), sorted({sg.scan for sg in subgraphs}))
        if (ssg / scans_file(split)).is_file():
            read_split_list(ssg / scans_file(split))
    rule_path = ssg / RULE_FILE
    rule = read_rule_file(rule_path) if rule_path.is_file() else None
    sources = {frame_key(t): label_source(frame_key(t), cfg.directional, rule is not None) for t in cfg.frames}
    if "rule" in sources.values():
        missing = sorted({s for _, scans in rels.values() for s in scans} - set(rule))
        if missing:
            raise MissingFileError(rule_path, f"scan {missing[0]}", "rule labels of every scan of the relationships "
                                   "files (this benchmark's own rule file)")
    scans = scan_folders(rscan)
    inputs = {"rscan": str(rscan.resolve()), "ssg": str(ssg.resolve()), "directional": cfg.directional}
    out = Path(cfg.out)
    claim(out, inputs, cfg.overwrite)  # only reads when refused: a folder not ours stays as it was
    with owned_folder(out, "oar turn-dataset"):
        claim(out, inputs, cfg.overwrite)  # again under the lock
        write_json(out / STAMP, {"format": STAMP_FORMAT, **inputs}, indent=1)
        return write_frames(cfg, out, scans, meta, rels, rule_path if rule else None, vocab, rule, sources)


def write_frames(cfg, out, scans, meta, rels, rule_path, vocab, rule, sources) -> dict:
    """Each frame: its scan folders (finished ones kept), then 3RScan.json and the 3DSSG_subset files (small:
    rewritten every run), then its record ``frame-<θ>.json``."""
    import copy

    from joblib import Parallel, delayed
    from tqdm import tqdm

    records = {}
    bar = tqdm(total=len(scans) * len(sources), unit="scan", desc="turn-dataset", disable=not cfg.progress)
    with Parallel(n_jobs=cfg.jobs, return_as="generator") as parallel:
        for theta, source in sources.items():
            frame = out / turn_frame(theta)
            (out / turn_record(theta)).unlink(missing_ok=True)  # a record means a finished frame: written last
            dst = frame / layout.RSCAN_DIR
            make_dirs([frame, dst])  # never through a link
            log = out / turn_log(theta)
            done, signature = read_log(log), {s.name: scan_signature(s) for s in scans}
            todo = [s for s in scans if not ((dst / s.name).is_dir() and done.get(s.name) == signature[s.name])]
            for p in [dst / s.name for s in todo] + [p for p in dst.iterdir() if is_scan_id(p.name)
                                                     and p.name not in signature]:
                check_target(p)  # a link is refused, never followed
                remove(p)  # unfinished, of changed inputs, or of a scan no longer in --rscan
            bar.update(len(scans) - len(todo))
            results = []
            for res in parallel(delayed(turn_scan)(s, dst / s.name, theta, str(out)) for s in todo):
                results.append(res)
                if res["error"] is None:  # after the folder's rename: a kill between the two redoes the scan
                    append_line(log, json.dumps({"scan": res["scan"], "inputs": signature[res["scan"]]}))
                bar.update(1)
            write_text(dst / RSCAN_JSON, dumps(turn_rscan_json(copy.deepcopy(meta), theta), indent=2) + "\n")
            rule_note = write_ssg(cfg, frame / layout.SSG_DIR, theta, source, rels, rule_path, vocab, rule)
            failed = [{"scan": r["scan"], "reason": r["error"]} for r in results if r["error"]]
            rec = {"theta": theta, "labels": source, "rule_file": rule_note, "scans": len(scans),
                   "turned": len(results) - len(failed), "kept": len(scans) - len(todo), "failed": failed,
                   "not_carried": sorted({n for r in results for n in r["not_carried"]})}
            write_json(out / turn_record(theta), rec, indent=1)
            records[theta] = rec
    bar.close()
    return records


def write_ssg(cfg, folder: Path, theta, source, rels, rule_path, vocab, rule) -> str:
    """The frame's 3DSSG_subset: vocabularies and split lists copied, relationships turned, the rule file turned
    where it can be carried; returns what became of the rule file."""
    import copy

    make_dirs([folder])
    ssg = Path(cfg.ssg)
    for name in (layout.CLASSES_TXT, layout.RELATIONSHIPS_TXT, *(scans_file(s) for s in SPLITS)):
        if (ssg / name).is_file():
            with atomic_path(folder / name) as tmp:
                shutil.copyfile(ssg / name, tmp)
    for split, (data, _) in rels.items():
        turned = turn_relationships(copy.deepcopy(data), theta, source, vocab, rule)
        write_text(folder / relationships_file(split), dumps(turned, folder / relationships_file(split)))
    if rule_path is None:
        return "none in the input"
    text, note = turn_rule(rule_path, theta, source)
    if text is None:
        (folder / RULE_FILE).unlink(missing_ok=True)
    else:
        write_text(folder / RULE_FILE, text)
    return note
