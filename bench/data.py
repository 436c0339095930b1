"""Reading and preprocessing: the PLY reader, training items from shards, `oar preprocess` throughput and
memory, a converting worker's memory, the shard codecs. One tool, a subcommand each:

    python bench/data.py ply
        read_ply against trimesh on a real-size synthetic ASCII file (80k vertices, 110k faces), best of 3
    python bench/data.py preprocess --scans 400 --small 100 [--work WORK] [--rows j1,j2,small,mem]
        generates (once) N real-density scans into WORK, then `oar preprocess` in fresh processes: --jobs 1 and
        --jobs 2 on all N, --jobs 2 on the first --small; scans/s, the time split, peak memory, and the
        projection to the real benchmark's 1,335 scans
    python bench/data.py read --data WORK/samples-400-0 --shards WORK/sh-j2
        training items from the shards (ShardSet.item + collate, as the trainer streams) against re-parsing each
        item's PLY as the anchor codebases do (trimesh, and our reader)
    python bench/data.py worker-memory --data WORK/samples-400-0 --counts 100 200 400
        a converting process's peak memory against the scans it has converted (a fresh process per count)
    python bench/data.py shards --shards WORK/sh-j2
        bytes on disk, write and full-read time of the first shard rewritten with each codec

WORK is the --work folder of `preprocess`, which generates and preprocesses what the others read.
Figures: docs/performance.md.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from oar_data.layout import ALIGNED, RSCAN_DIR, SSG_DIR, relationships_file
from oar_data.ply import read_ply
from oar_samplegen.ply_writer import write_ply

# ----------------------------------------------------------------------------------------------- ply
# Time the PLY reader against trimesh on a real-size synthetic ASCII file (80k vertices, 110k faces).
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
    import trimesh

    mesh = trimesh.load(path, process=False)
    raw = mesh.metadata["_ply_raw"]["vertex"]["data"]
    return np.asarray(mesh.vertices), np.asarray(raw["objectId"]).reshape(-1), np.asarray(mesh.faces)


def run_ply(a) -> None:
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


# ----------------------------------------------------------------------------------------------- preprocess
# Preprocess throughput and memory on generated real-size scans.
ROWS = ("j1", "j2", "small", "mem")
PREPROCESS_CHILD = """
import json, resource, sys, time
from pipelines.preprocess import PreprocessConfig, run
t = time.perf_counter()
m = run(PreprocessConfig(rscan={rscan!r}, ssg={ssg!r}, out={out!r}, jobs={jobs}, shard_size_mb={mb},
                         progress=False))
wall = time.perf_counter() - t
from joblib.externals.loky import get_reusable_executor
get_reusable_executor().shutdown(wait=True)  # reaps the workers, so RUSAGE_CHILDREN holds their CPU time
me = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
cpu = sum(r.ru_utime + r.ru_stime for r in map(resource.getrusage, (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)))
print(json.dumps({{"wall": wall, "cpu": cpu, "rss_main_mb": me, "rss_worker_mb": m["peak_rss_mb"]["converting"],
                  "timing": m["timing_s"],
                  "scans": sum(len(s["scans"]) for s in m["shards"]), "failed": len(m["failed"]),
                  "subgraphs": m["n_subgraphs"], "bytes": sum(s["bytes"] for s in m["shards"]),
                  "shards": len(m["shards"])}}))
"""


def subset_ssg(ssg: Path, out: Path, n_scans: int) -> Path:
    """A 3DSSG folder whose relationships keep only the first n scans (in file order) of both splits."""
    out.mkdir(parents=True, exist_ok=True)
    for f in ssg.iterdir():
        if f.suffix == ".txt":
            shutil.copy(f, out / f.name)
    keep: list[str] = []
    for name in (relationships_file("train"), relationships_file("validation")):
        for e in json.loads((ssg / name).read_text())["scans"]:
            if e["scan"] not in keep:
                keep.append(e["scan"])
    keep_set = set(keep[:n_scans])
    for name in (relationships_file("train"), relationships_file("validation")):
        d = json.loads((ssg / name).read_text())
        d["scans"] = [e for e in d["scans"] if e["scan"] in keep_set]
        (out / name).write_text(json.dumps(d))
    return out


def preprocess(rscan: Path, ssg: Path, out: Path, jobs: int, mb: float = 64.0) -> dict:
    if out.exists():
        shutil.rmtree(out)
    code = PREPROCESS_CHILD.format(rscan=str(rscan), ssg=str(ssg), out=str(out), jobs=jobs, mb=mb)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def run_preprocess(a) -> None:
    wanted = set(a.rows.split(","))
    if not wanted <= set(ROWS):
        sys.exit(f"--rows: expected names from {', '.join(ROWS)}, got {a.rows!r}")
    work = Path(a.work)
    data = work / f"samples-{a.scans}-{a.seed}"
    if not (data / SSG_DIR / relationships_file("validation")).exists():
        from oar_samplegen import SampleConfig, make_samples

        t = time.perf_counter()
        make_samples(SampleConfig(out=str(data), scans=a.scans, seed=a.seed, density=1.0))
        print(f"generated {a.scans} real-size scans in {time.perf_counter() - t:.1f} s")
    rscan, ssg = data / RSCAN_DIR, data / SSG_DIR
    small = subset_ssg(ssg, work / f"ssg-first-{a.small}", a.small)
    mb = a.memory_shard_mb
    runs = {"j1": ("all", 1, 64.0, lambda: preprocess(rscan, ssg, work / "sh-j1", 1)),
            "j2": ("all", 2, 64.0, lambda: preprocess(rscan, ssg, work / "sh-j2", 2)),
            "small": (f"first {a.small}", 2, mb, lambda: preprocess(rscan, small, work / "sh-small-mem", 2, mb)),
            "mem": ("all", 2, mb, lambda: preprocess(rscan, ssg, work / "sh-all-mem", 2, mb))}
    rows = [(name, jobs, size, run()) for key, (name, jobs, size, run) in runs.items() if key in wanted]
    print(f"{'set':<10}{'jobs':>5}{'shardMB':>8}{'shards':>7}{'scans':>7}{'wall s':>9}{'scans/s':>9}{'parse':>8}"
          f"{'sample':>8}{'descr':>8}{'write':>8}{'cpu s':>8}{'main MB':>9}{'worker MB':>10}")
    for name, jobs, size, r in rows:
        t = r["timing"]
        print(f"{name:<10}{jobs:>5}{size:>8.0f}{r['shards']:>7}{r['scans']:>7}{r['wall']:>9.1f}"
              f"{r['scans'] / r['wall']:>9.2f}{t['parse']:>8.1f}{t['sample']:>8.1f}{t['descriptors']:>8.1f}"
              f"{t['write']:>8.1f}{r['cpu']:>8.1f}{r['rss_main_mb']:>9.0f}{r['rss_worker_mb']:>10.0f}")
    if "j1" in wanted:  # one process converts: its CPU per scan is what a quiet core would spend
        print(f"CPU at --jobs 1: {1000 * rows[0][3]['cpu'] / rows[0][3]['scans']:.1f} ms/scan (on a busy machine "
              "compare this: wall and the split grow with the other load)")
    if "j2" not in wanted:
        return
    j2 = rows[[key for key in runs if key in wanted].index("j2")][3]
    print(f"per scan at --jobs 2: {1000 * j2['wall'] / j2['scans']:.1f} ms wall; split (ms/scan summed over "
          "workers): " + ", ".join(f"{k} {1000 * v / j2['scans']:.1f}" for k, v in j2["timing"].items()))
    projected = 1335 / (j2['scans'] / j2['wall'])
    print(f"projected 1,335 real scans at --jobs 2: {projected:.0f} s = {projected / 60:.2f} min "
          f"(goal <= 90 s); shards {j2['bytes'] / 2**20:.1f} MiB for {j2['subgraphs']} sub-graphs")
    print("(parse/sample/descr/write are summed over workers: seconds each worker spent, not run wall; cpu s: all\n"
          " processes' CPU seconds, which another load inflates far less; memory is set by the shard size,\n"
          " which the writing process holds once, not by the number of scans: compare the last two rows)")


# ----------------------------------------------------------------------------------------------- read
# Reading training items: from the shards vs re-parsing each item's PLY as the anchor codebases do.
def anchor_item(folder: Path, sg, use_trimesh: bool, rng) -> list[np.ndarray]:
    from oar_data.ply import read_ply

    path = folder / sg.scan / ALIGNED
    if use_trimesh:
        import trimesh

        mesh = trimesh.load(path, process=False)
        v = np.asarray(mesh.vertices)
        ids = np.asarray(mesh.metadata["_ply_raw"]["vertex"]["data"]["objectId"]).ravel()
    else:
        s = read_ply(path)
        v, ids = s.vertices, s.object_ids
    out = []
    for oid in sg.objects:
        pts = v[ids == oid]
        if len(pts):
            out.append(pts[rng.choice(len(pts), 128, replace=len(pts) < 128)])
    return out


def run_read(a) -> None:
    from oar_data.ssg import read_relationships
    from oar_data.stream import ShardSet, collate
    from oar_data.vocab import bundled_vocabulary

    s = ShardSet(a.shards, "train")
    t = time.perf_counter()
    for start in range(0, len(s), 8):
        collate([s.item(i, 0) for i in range(start, min(start + 8, len(s)))])
    shard_per_item = (time.perf_counter() - t) / len(s)
    sgs = read_relationships(Path(a.data) / SSG_DIR / relationships_file("train"), bundled_vocabulary())
    sgs = sgs[: a.anchor_items]
    rng = np.random.default_rng(0)
    res = {}
    for name, tm in (("trimesh", True), ("read_ply", False)):
        t = time.perf_counter()
        for sg in sgs:
            anchor_item(Path(a.data) / RSCAN_DIR, sg, tm, rng)
        res[name] = (time.perf_counter() - t) / len(sgs)
    print(f"shards: {shard_per_item * 1e3:.3f} ms per item over {len(s)} train sub-graphs (first epoch, cold cache)")
    for name, v in res.items():
        print(f"re-parse PLY per item ({name}): {v * 1e3:.1f} ms per item over {len(sgs)} items "
              f"-> shards {v / shard_per_item:.0f}x faster")


# ----------------------------------------------------------------------------------------------- worker-memory
# A converting process's peak memory against the number of scans it has converted.
CONVERT_CHILD = """
import json, sys
from pathlib import Path
from pipelines.preprocess import PreprocessConfig
from pipelines.inputs.preprocess_plan import make_plan
from oar_data.convert import convert_scan, process_peak_rss_mb
from oar_data.layout import RSCAN_JSON
from oar_data.rscan import read_3rscan_json, transforms_by_scan
from oar_data.vocab import read_vocabulary
cfg = PreprocessConfig(rscan={rscan!r}, ssg={ssg!r}, out="unused")
vocab = read_vocabulary(cfg.ssg)
transforms = transforms_by_scan(read_3rscan_json(Path(cfg.rscan) / RSCAN_JSON))
jobs = make_plan(cfg, vocab).jobs
base = process_peak_rss_mb()
def size(job):
    d = Path(cfg.rscan) / job.scan_id
    return max((p.stat().st_size for p in d.glob("labels.instances*.ply")), default=0)
chosen = [max(jobs, key=size)] if {n} == 0 else jobs[:{n}]
for job in chosen:
    convert_scan(cfg.rscan, job, vocab, transforms, cfg.points, cfg.seed)
print(json.dumps({{"base": base, "peak": process_peak_rss_mb(), "scans": len(chosen),
                  "largest_mb": max(size(j) for j in chosen) / 1e6}}))
"""


def run_worker_memory(a) -> None:
    data = Path(a.data)
    print(f"{'scans':>12}{'largest PLY MB':>16}{'start MB':>10}{'peak MB':>9}")
    for n in [0, *a.counts]:
        code = CONVERT_CHILD.format(rscan=str(data / RSCAN_DIR), ssg=str(data / SSG_DIR), n=n)
        r = json.loads(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                                      check=True).stdout.strip().splitlines()[-1])
        label = "largest only" if n == 0 else str(r["scans"])
        print(f"{label:>12}{r['largest_mb']:>16.1f}{r['base']:>10.0f}{r['peak']:>9.0f}")


# ----------------------------------------------------------------------------------------------- shards
# Choose the shard compressor by measurement: bytes on disk, write and full-read time per codec.
def run_shards(a) -> None:
    from oar_data.manifest import read_manifest
    from oar_data.shard_io import read_shard, write_shard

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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], formatter_class=argparse.RawTextHelpFormatter)
    sub = ap.add_subparsers(dest="what", required=True)
    p = sub.add_parser("ply")
    p = sub.add_parser("preprocess")
    p.add_argument("--scans", type=int, default=400)
    p.add_argument("--small", type=int, default=100)
    p.add_argument("--work", default=str(Path(tempfile.gettempdir()) / "oar-bench"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--memory-shard-mb", type=float, default=8.0,
                    help="shard size of the memory rows: small enough that both scan counts span several shards")
    p.add_argument("--rows", default="j1,j2,small,mem",
                    help="comma-separated runs: j1, j2 (all scans, --jobs 1 / 2), small, mem (the memory rows)")
    p = sub.add_parser("read")
    p.add_argument("--data", required=True)
    p.add_argument("--shards", required=True)
    p.add_argument("--anchor-items", type=int, default=40)
    p = sub.add_parser("worker-memory")
    p.add_argument("--data", required=True,
                    help="a folder with 3RScan/ and 3DSSG_subset/ (bench/data.py preprocess makes one)")
    p.add_argument("--counts", type=int, nargs="+", default=[100, 200, 400])
    p = sub.add_parser("shards")
    p.add_argument("--shards", required=True)
    args = ap.parse_args()
    {"ply": run_ply, "preprocess": run_preprocess, "read": run_read, "worker-memory": run_worker_memory,
     "shards": run_shards}[args.what](args)


if __name__ == "__main__":
    main()
