"""Write and read one zarr v3 shard (atomically; verified by checksum), following oar_data.schema."""
from __future__ import annotations

import hashlib
import os
import stat
from pathlib import Path

import numpy as np

from oar_data.atomic import atomic_path
from oar_data.errors import OARDataError, ShardError, resource_error
from oar_data.registry import COMPRESSORS
from oar_data.schema import SCHEMA_VERSION, check_arrays, present, shape_of

# Chunks along the first axis of about 2 MiB, inside the 1-4 MiB range measured best for reading whole shards:
# each chunk is one file and one zstd frame, and a 64 MiB shard (the default size) still spans several.
CHUNK_BYTES = 2 << 20


def compressors(name: str):
    """Plain lookup of the codecs we measured (python bench/data.py shards)."""
    from zarr.codecs import BloscCodec, ZstdCodec

    table = {"none": None, "zstd": [ZstdCodec(level=3)],
             "lz4": [BloscCodec(cname="lz4", clevel=5, shuffle="shuffle")]}
    if name not in COMPRESSORS:
        raise ValueError(f"unknown compressor {name!r}; expected one of {list(COMPRESSORS)}")
    return table[name]


def check_plain_tree(folder: Path) -> None:
    """Every entry of a shard folder is a plain folder or a regular file; else ShardError naming it. zarr would
    block forever on a FIFO, and follow a link out of the folder; neither is anything oar writes."""
    for top, dirs, files in os.walk(folder):
        for name in sorted(dirs) + sorted(files):
            p = Path(top) / name
            mode = p.lstat().st_mode
            if not (stat.S_ISDIR(mode) or stat.S_ISREG(mode)):
                kind = "a symbolic link" if stat.S_ISLNK(mode) else "not a regular file (a FIFO, socket or device)"
                raise ShardError(p, kind, "only the plain files and folders `oar preprocess` writes (a damaged or "
                                 "replaced shard: rerun `oar preprocess` with the same --out)")


def _shard_files(folder: Path) -> list[Path]:
    """The files of a shard folder in checksum order (sorted), after ``check_plain_tree``."""
    check_plain_tree(folder)
    return sorted(p for p in folder.rglob("*") if p.is_file())


def _hash_file(h, folder: Path, f: Path, data: bytes) -> None:
    h.update(f.relative_to(folder).as_posix().encode() + b"\0")
    h.update(data)


def checksum(folder: str | os.PathLike) -> tuple[str, int]:
    """sha256 over every file of a shard (relative path + bytes, sorted) and the total bytes."""
    folder = Path(folder)
    h, total = hashlib.sha256(), 0
    for f in _shard_files(folder):
        data = f.read_bytes()
        _hash_file(h, folder, f, data)
        total += len(data)
    return h.hexdigest(), total


class ShardChangedError(ShardError):
    """A shard's bytes are not those manifest.json records: corrupted, or rewritten since the reader read the
    manifest (another `oar preprocess` on the folder)."""


def read_verified(path: Path, expected_checksum: str) -> dict:
    """Every file of the shard in memory ({key: bytes}, as zarr names them), their checksum compared with
    ``expected_checksum``; ShardChangedError naming the shard when it differs, ShardError when a file went away
    while it was read (the folder is being rewritten).

    The bytes hashed are the bytes decoded afterwards (read_shard opens them from memory): no other process can
    change a shard between its check and its use. That makes the check on every load cheap as well: one read of
    the files, plus sha256 over bytes already in memory, instead of one read to hash and one to decode."""
    h, files = hashlib.sha256(), {}
    try:
        for f in _shard_files(path):
            data = f.read_bytes()
            _hash_file(h, path, f, data)
            files[f.relative_to(path).as_posix()] = data
    except (FileNotFoundError, NotADirectoryError) as e:
        raise ShardError(path, f"changed while it was read ({e.filename} went away)",
                         "a shard no other process rewrites while it is read (another `oar preprocess` on this "
                         "folder?): rerun once it has finished") from None
    digest = h.hexdigest()
    if digest != expected_checksum:
        raise ShardChangedError(path, f"checksum {digest[:16]}…",
                                f"{expected_checksum[:16]}… from manifest.json (corrupted shard)")
    return files


def write_file(path: Path, data: bytes) -> None:
    """One file of a shard being written (its folders created)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)


def write_shard(path: str | os.PathLike, arrays: dict[str, np.ndarray], points: int, compressor: str) -> dict:
    """Write ``arrays`` as a zarr group at ``path`` (atomically: under ``<path>.tmp``, renamed when complete; a full
    disk raises DiskFullError naming ``path`` and leaves no ``.tmp``); returns counts, bytes, checksum."""
    import zarr

    path = Path(path)
    counts = check_arrays(arrays, points)
    # Encode into memory first, then write the files one by one: zarr writes a store's files concurrently, and
    # when one write fails (a full disk) the others go on after the error, re-creating files of a removed temp.
    files: dict = {}
    group = zarr.open_group(zarr.storage.MemoryStore(files), mode="w", zarr_format=3,
                            attributes={"schema_version": SCHEMA_VERSION})
    for spec in present(arrays):
        a = arrays[spec.name]
        row = max(1, int(np.prod(a.shape[1:])) * a.dtype.itemsize)
        chunks = (max(1, min(len(a), CHUNK_BYTES // row)),) + a.shape[1:]
        arr = group.create_array(spec.name, shape=a.shape, dtype=a.dtype, chunks=chunks,
                                 compressors=compressors(compressor), fill_value=0)
        if len(a):
            arr[...] = a
    with atomic_path(path) as tmp:
        for key in sorted(files):
            write_file(tmp / key, files[key].to_bytes())
        digest, nbytes = checksum(tmp)
    return {"S": counts["S"], "K": counts["K"], "E": counts["E"], "bytes": nbytes, "checksum": digest}


def _open(path: Path, files: dict | None = None):
    """The shard's zarr group, its schema version checked: from the folder, or from ``files`` (read_verified)."""
    import zarr

    if files is None:
        group = zarr.open_group(path, mode="r")
    else:
        from zarr.core.buffer import default_buffer_prototype

        buffer = default_buffer_prototype().buffer
        store = zarr.storage.MemoryStore({k: buffer.from_bytes(v) for k, v in files.items()}, read_only=True)
        group = zarr.open_group(store, mode="r")
    version = group.attrs.get("schema_version")
    if version != SCHEMA_VERSION:
        raise ShardError(path, f"schema version {version}", f"schema version {SCHEMA_VERSION}")
    return group


def _unreadable(path: Path, e: Exception) -> OARDataError:
    resource = resource_error(path, e, "reading")  # out of open files or memory: the shard is not to blame
    if resource is not None:
        return resource
    return ShardError(path, f"unreadable ({type(e).__name__}: {e})",
                      "a readable zarr v3 shard (rerun `oar preprocess` with the same --out to rewrite it)")


def read_array(path: str | os.PathLike, name: str) -> np.ndarray:
    """One array of a shard (no checksum: the caller checks it against the manifest); zarr errors name the shard."""
    path = Path(path)
    if not path.is_dir():
        raise ShardError(path, "shard folder missing",
                         "every shard that manifest.json lists (rerun `oar preprocess` with the same --out)")
    check_plain_tree(path)
    try:
        return _open(path)[name][...]
    except ShardError:
        raise
    except Exception as e:  # zarr/codec errors on damaged metadata or chunks
        raise _unreadable(path, e) from None


def check_counts(path: Path, arrays: dict[str, np.ndarray], counts: dict[str, int], points: int) -> None:
    """The arrays have the dtypes and shapes of the schema for the manifest's S, K, E and points per object, and
    CSR offsets that run from 0 to K (objects) and 0 to E (edges) without going back; else ShardError naming the
    shard and the array."""
    for spec in present(arrays):
        a, want = arrays[spec.name], shape_of(spec, counts, points)
        if a.dtype != np.dtype(spec.dtype) or a.shape != want:
            raise ShardError(path, f"{spec.name} {a.dtype} {a.shape}",
                             f"{spec.dtype} {want} for S={counts['S']}, K={counts['K']}, E={counts['E']} of "
                             f"manifest.json (a damaged or replaced shard: rerun `oar preprocess` with the same --out)")
    for ptr, total in (("obj_ptr", "K"), ("edge_ptr", "E")):
        p = arrays[ptr]
        if p[0] != 0 or p[-1] != counts[total] or (np.diff(p) < 0).any():
            raise ShardError(path, f"{ptr} from {p[0]} to {p[-1]}",
                             f"offsets rising from 0 to {total} = {counts[total]} (a damaged shard)")


def read_shard(path: str | os.PathLike, expected_checksum: str | None = None,
               counts: dict[str, int] | None = None, points: int | None = None,
               optional: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """All required arrays of a shard and the ``optional`` ones named (those manifest.json says it holds) in memory;
    a checksum or schema mismatch raises ShardError naming the shard. With ``expected_checksum`` the arrays are
    decoded from the very bytes that were checked (read_verified). With ``counts`` ({"S", "K", "E"}, as the
    manifest records them) and ``points``, the arrays are checked against them."""
    path = Path(path)
    if not path.is_dir():
        raise ShardError(path, "shard", "a zarr group folder listed in manifest.json")
    files = None
    if expected_checksum is None:
        check_plain_tree(path)
    else:
        files = read_verified(path, expected_checksum)
    try:
        group = _open(path, files)
        specs = present(optional)
        missing = [spec.name for spec in specs if spec.name not in group]
        if missing:
            raise ShardError(path, f"array {missing[0]} missing", "every array manifest.json lists for its shards "
                             "(a damaged or replaced shard: rerun `oar preprocess` with the same --out)")
        arrays = {spec.name: group[spec.name][...] for spec in specs}
    except ShardError:
        raise
    except Exception as e:  # zarr/codec errors on damaged files
        raise _unreadable(path, e) from None
    if counts is not None:
        if points is None:  # then only the counts are checked, not the points per object
            points = arrays["obj_points"].shape[1] if arrays["obj_points"].ndim == 3 else -1
        check_counts(path, arrays, counts, points)
    return arrays
