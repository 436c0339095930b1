"""A converting process's peak memory against the number of scans it has converted.

    python bench/bench_worker_memory.py --data WORK/samples-400-0 --counts 100 200 400

(WORK: the --work folder of bench/bench_preprocess.py, which generates and preprocesses these.)

Each figure comes from a fresh process that converts the first n scans of the plan one after another (as one joblib
worker does) and reads its own peak RSS; the first row converts only the largest scan. Flat rows mean a worker's
memory is one scan's working set, whatever the length of the run.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CHILD = """
import json, sys
from pathlib import Path
from pipelines.preprocess import PreprocessConfig, make_plan
from oar_data.convert import convert_scan, process_peak_rss_mb
from oar_data.rscan import read_3rscan_json, transforms_by_scan
from oar_data.vocab import read_vocabulary
cfg = PreprocessConfig(rscan={rscan!r}, ssg={ssg!r}, out="unused")
vocab = read_vocabulary(cfg.ssg)
transforms = transforms_by_scan(read_3rscan_json(Path(cfg.rscan) / "3RScan.json"))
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


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", required=True,
                    help="a folder with 3RScan/ and 3DSSG_subset/ (bench_preprocess makes one)")
    ap.add_argument("--counts", type=int, nargs="+", default=[100, 200, 400])
    a = ap.parse_args()
    data = Path(a.data)
    print(f"{'scans':>12}{'largest PLY MB':>16}{'start MB':>10}{'peak MB':>9}")
    for n in [0, *a.counts]:
        code = CHILD.format(root=str(ROOT), rscan=str(data / "3RScan"), ssg=str(data / "3DSSG_subset"), n=n)
        r = json.loads(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                                      check=True).stdout.strip().splitlines()[-1])
        label = "largest only" if n == 0 else str(r["scans"])
        print(f"{label:>12}{r['largest_mb']:>16.1f}{r['base']:>10.0f}{r['peak']:>9.0f}")


if __name__ == "__main__":
    main()
