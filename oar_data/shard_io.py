"""Write and read one zarr v3 shard (atomically; verified by checksum), following oar_data.schema."""
from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path

import numpy as np

from oar_data.errors import ShardError
from oar_data.schema import ARRAYS, SCHEMA_VERSION, check_arrays

CHUNK_BYTES = 2 << 20  # measured-facts: chunk along the first axis at 1-4 MiB


def compressors(name: str):
    """Plain lookup of the codecs we measured (bench/bench_shards.py)."""
    from zarr.codecs import BloscCodec, ZstdCodec

    table = {"none": None, "zstd": [ZstdCodec(level=3)],
             "lz4": [BloscCodec(cname="lz4", clevel=5, shuffle="shuffle")]}
    if name not in table:
        raise ValueError(f"unknown compressor {name!r}; expected one of {sorted(table)}")
    return table[name]


def checksum(folder: str | os.PathLike) -> tuple[str, int]:
    """sha256 over every file of a shard (relative path + bytes, sorted) and the total bytes."""
    folder = Path(folder)
    h, total = hashlib.sha256(), 0
    for f in sorted(p for p in folder.rglob("*") if p.is_file()):
        data = f.read_bytes()
        h.update(f.relative_to(folder).as_posix().encode() + b"\0")
        h.update(data)
        total += len(data)
    return h.hexdigest(), total


def write_shard(path: str | os.PathLike, arrays: dict[str, np.ndarray], points: int, compressor: str) -> dict:
    """Write ``arrays`` as a zarr group at ``path`` via a temporary name; returns counts, bytes, checksum."""
    import zarr

    path = Path(path)
    counts = check_arrays(arrays, points)
    tmp = path.with_name(path.name + ".tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    group = zarr.open_group(tmp, mode="w", zarr_format=3, attributes={"schema_version": SCHEMA_VERSION})
    for spec in ARRAYS:
        a = arrays[spec.name]
        row = max(1, int(np.prod(a.shape[1:])) * a.dtype.itemsize)
        chunks = (max(1, min(len(a), CHUNK_BYTES // row)),) + a.shape[1:]
        arr = group.create_array(spec.name, shape=a.shape, dtype=a.dtype, chunks=chunks,
                                 compressors=compressors(compressor), fill_value=0)
        if len(a):
            arr[...] = a
    digest, nbytes = checksum(tmp)
    os.replace(tmp, path)
    return {"S": counts["S"], "K": counts["K"], "E": counts["E"], "bytes": nbytes, "checksum": digest}


def read_shard(path: str | os.PathLike, expected_checksum: str | None = None) -> dict[str, np.ndarray]:
    """All arrays of a shard in memory; a checksum or schema mismatch raises ShardError naming the shard."""
    import zarr

    path = Path(path)
    if not path.is_dir():
        raise ShardError(path, "shard", "a zarr group folder listed in manifest.json")
    if expected_checksum is not None:
        digest, _ = checksum(path)
        if digest != expected_checksum:
            raise ShardError(path, f"checksum {digest[:16]}…", f"{expected_checksum[:16]}… from manifest.json (corrupted shard)")
    try:
        group = zarr.open_group(path, mode="r")
        version = group.attrs.get("schema_version")
        if version != SCHEMA_VERSION:
            raise ShardError(path, f"schema version {version}", f"schema version {SCHEMA_VERSION}")
        return {spec.name: group[spec.name][...] for spec in ARRAYS}
    except ShardError:
        raise
    except Exception as e:  # zarr/codec errors on damaged files
        raise ShardError(path, f"unreadable ({type(e).__name__}: {e})", "a readable zarr v3 shard") from None
