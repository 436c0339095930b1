"""Time the PLY reader against trimesh on a real-size synthetic ASCII file (80k vertices, 110k faces).

Run from the repository root: ``python bench/bench_ply.py``. Prints best-of-3 seconds.
"""
from __future__ import annotations

import os
import tempfile
import time

import numpy as np
import trimesh

from oar_data.ply import read_ply
from oar_data.samplegen.ply_writer import write_ply

N_VERTICES, N_FACES, SEED, REPEATS = 80_000, 110_000, 0, 3


def synthetic_scan(n: int, m: int, seed: int) -> dict[str, np.ndarray]:
    """Room-sized coordinates, label values over their full ranges, random triangles."""
    rng = np.random.default_rng(seed)
    return dict(
        vertices=(rng.uniform(0, 1, (n, 3)) * [8.0, 6.0, 3.0] - [4.0, 3.0, 0.2]).astype(np.float32),
        colors=rng.integers(0, 256, (n, 3), dtype=np.uint8),
        object_ids=rng.integers(0, 60, n).astype(np.uint16),
        global_ids=rng.integers(0, 600, n).astype(np.uint16),
        nyu40=rng.integers(0, 41, n).astype(np.uint8),
        eigen13=rng.integers(0, 14, n).astype(np.uint8),
        rio27=rng.integers(0, 28, n).astype(np.uint8),
        faces=rng.integers(0, n, (m, 3)),
    )


def best_of(fn, repeats: int = REPEATS) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - start)
    return min(times), out


def trimesh_labels(path: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What a trimesh user gets: vertices, objectId (custom properties live only in _ply_raw), faces."""
    mesh = trimesh.load(path, process=False)
    raw = mesh.metadata["_ply_raw"]["vertex"]["data"]
    return np.asarray(mesh.vertices), np.asarray(raw["objectId"]).reshape(-1), np.asarray(mesh.faces)


def main() -> None:
    scan = synthetic_scan(N_VERTICES, N_FACES, SEED)
    with tempfile.TemporaryDirectory() as tmp:
        ascii_path, binary_path = os.path.join(tmp, "a.ply"), os.path.join(tmp, "b.ply")
        t_write_a, _ = best_of(lambda: write_ply(ascii_path, **scan))
        t_write_b, _ = best_of(lambda: write_ply(binary_path, **scan, binary=True))
        t_trimesh, (tv, tobj, tf) = best_of(lambda: trimesh_labels(ascii_path))
        t_read_a, got = best_of(lambda: read_ply(ascii_path))
        t_read_b, got_b = best_of(lambda: read_ply(binary_path))
        size_mb = os.path.getsize(ascii_path) / 1e6
    same = (np.array_equal(got.vertices, tv.astype(np.float32)) and np.array_equal(got.object_ids, tobj)
            and np.array_equal(got.faces, tf) and np.array_equal(got_b.vertices, got.vertices))
    print(f"file: {N_VERTICES} vertices, {N_FACES} faces, ascii {size_mb:.1f} MB, best of {REPEATS}")
    print(f"trimesh.load(process=False) ascii : {t_trimesh:.3f} s")
    print(f"read_ply ascii                    : {t_read_a:.3f} s   (trimesh / read_ply = {t_trimesh / t_read_a:.1f}x)")
    print(f"read_ply binary                   : {t_read_b:.4f} s")
    print(f"write_ply ascii / binary          : {t_write_a:.3f} s / {t_write_b:.4f} s")
    print(f"read_ply == trimesh (vertices, objectId, faces) and ascii == binary: {same}")


if __name__ == "__main__":
    main()
