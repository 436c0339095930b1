"""Preprocess throughput and memory on generated real-size scans.

    python bench/bench_preprocess.py --scans 400 --small 100 [--work WORK] [--rows j1,j2,small,mem]

Generates (once) N scans at real density, then runs `oar preprocess` in fresh processes: --jobs 1 and --jobs 2 on all
N scans, and --jobs 2 on the first `--small` scans, printing scans/s, the time split and peak memory, and the
projection for the real benchmark's 1,335 scans. Peak memory: "main MB" is the process that plans and writes shards,
"worker MB" the largest peak any converting process reported for itself (manifest `peak_rss_mb`; with --jobs 1 the
main process converts, so both are the same process). WORK (default: oar-bench in the system temporary folder) keeps
the generated scans between runs and the shard sets, e.g. WORK/samples-400-0 and WORK/sh-j2 for bench_read.py.
--rows picks the runs (the projection needs j2): on a shared machine, `--rows j1,j2` twice, interleaved with the
code before a change, compares faster than one full pass each.
"""
from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ROWS = ("j1", "j2", "small", "mem")
CHILD = """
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
    for name in ("relationships_train.json", "relationships_validation.json"):
        for e in json.loads((ssg / name).read_text())["scans"]:
            if e["scan"] not in keep:
                keep.append(e["scan"])
    keep_set = set(keep[:n_scans])
    for name in ("relationships_train.json", "relationships_validation.json"):
        d = json.loads((ssg / name).read_text())
        d["scans"] = [e for e in d["scans"] if e["scan"] in keep_set]
        (out / name).write_text(json.dumps(d))
    return out


def preprocess(rscan: Path, ssg: Path, out: Path, jobs: int, mb: float = 64.0) -> dict:
    if out.exists():
        shutil.rmtree(out)
    code = CHILD.format(root=str(ROOT), rscan=str(rscan), ssg=str(ssg), out=str(out), jobs=jobs, mb=mb)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scans", type=int, default=400)
    ap.add_argument("--small", type=int, default=100)
    ap.add_argument("--work", default=str(Path(tempfile.gettempdir()) / "oar-bench"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--memory-shard-mb", type=float, default=8.0,
                    help="shard size of the memory rows: small enough that both scan counts span several shards")
    ap.add_argument("--rows", default="j1,j2,small,mem",
                    help="comma-separated runs: j1, j2 (all scans, --jobs 1 / 2), small, mem (the memory rows)")
    a = ap.parse_args()
    wanted = set(a.rows.split(","))
    if not wanted <= set(ROWS):
        ap.error(f"--rows: expected names from {', '.join(ROWS)}, got {a.rows!r}")
    work = Path(a.work)
    data = work / f"samples-{a.scans}-{a.seed}"
    if not (data / "3DSSG_subset" / "relationships_validation.json").exists():
        from oar_data.samplegen import SampleConfig, make_samples

        t = time.perf_counter()
        make_samples(SampleConfig(out=str(data), scans=a.scans, seed=a.seed, density=1.0))
        print(f"generated {a.scans} real-size scans in {time.perf_counter() - t:.1f} s")
    rscan, ssg = data / "3RScan", data / "3DSSG_subset"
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


if __name__ == "__main__":
    main()
