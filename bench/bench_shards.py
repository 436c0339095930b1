"""Choose the shard compressor by measurement: bytes on disk, write and full-read time per codec.

    python bench/bench_shards.py --shards WORK/sh-j2

(WORK: the --work folder of bench/bench_preprocess.py, which generates and preprocesses these.)

Rewrites the first shard of a preprocessed folder with each codec in oar_data.shard_io.compressors and reads it back
(checksum verified, as the trainer does), best of 3.
"""
from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path


def main() -> None:
    from oar_data.manifest import read_manifest
    from oar_data.shard_io import read_shard, write_shard

    ap = argparse.ArgumentParser()
    ap.add_argument("--shards", required=True)
    a = ap.parse_args()
    m = read_manifest(a.shards)
    sh = m["shards"][0]
    arrays = read_shard(Path(a.shards) / sh["name"])
    raw = sum(v.nbytes for v in arrays.values())
    print(f"shard {sh['name']}: {sh['S']} sub-graphs, {raw / 2**20:.1f} MiB in memory")
    print(f"{'codec':<7}{'MiB':>8}{'ratio':>7}{'write s':>9}{'read s':>8}{'read GB/s':>10}")
    with tempfile.TemporaryDirectory() as tmp:
        for codec in ("none", "lz4", "zstd"):
            path = Path(tmp) / f"{codec}.zarr"
            t = time.perf_counter()
            info = write_shard(path, arrays, m["config"]["points"], codec)
            w = time.perf_counter() - t
            best = min(_timed(read_shard, path, info["checksum"]) for _ in range(3))
            print(f"{codec:<7}{info['bytes'] / 2**20:>8.1f}{raw / info['bytes']:>7.2f}{w:>9.2f}{best:>8.3f}"
                  f"{raw / best / 1e9:>10.2f}")
            shutil.rmtree(path)


def _timed(fn, *args) -> float:
    t = time.perf_counter()
    fn(*args)
    return time.perf_counter() - t


if __name__ == "__main__":
    main()
