"""`oar turn-dataset` throughput: generated scans of real size turned to one frame, projected to the 1,335 real scans.

    python bench/turn_dataset.py [--data DIR] [--scans 8] [--frames 90] [--jobs 1,2] [--repeat 2]

--data: a folder `oar make-samples DIR --scans 8` wrote (made in a temporary folder when not given). Each
(frame, jobs) is timed --repeat times into a fresh --out, best kept; prints seconds per scan and frame and the
projection to 1,335 scans per frame (the goal of issue 35: ≤ 2 min per frame). Also times the parts of one
scan's largest PLY (read, check, token move, and the general writer the text path replaces). Figures:
docs/performance.md.
"""
from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

from oar_data.layout import ALIGNED, RSCAN_DIR, SSG_DIR

REAL_SCANS = 1335


def parts(rscan: Path) -> str:
    """The parts of turn_ply (the text path at 90°) on the largest aligned PLY, and the general ASCII writer the
    text path replaces: reading the bytes, read_ply's check of them, the token move, the write."""
    from oar_data.frames import rotate_points
    from oar_data.ply import read_ply
    from oar_samplegen.ply_writer import write_ply
    from pipelines.turn_dataset import _data_start, _turn_ascii, turn_ply

    ply = max(rscan.glob(f"*/{ALIGNED}"), key=lambda p: p.stat().st_size)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        data = ply.read_bytes()
        t1 = time.perf_counter()
        s = read_ply(ply, data)
        t2 = time.perf_counter()
        pieces = _turn_ascii(data, _data_start(data), len(s.vertices), 90)
        t3 = time.perf_counter()
        turn_ply(ply, Path(tmp) / "a.ply", 90)  # all of it: read, check, move, write
        t4 = time.perf_counter()
        write_ply(Path(tmp) / "b.ply", rotate_points(s.vertices, 90), s.colors, s.object_ids, s.global_ids, s.nyu40,
                  s.eigen13, s.rio27, s.faces)
        t5 = time.perf_counter()
    assert pieces is not None, "the text path did not take the generated rows"
    return (f"largest PLY ({len(s.vertices)} vertices, {ply.stat().st_size / 1e6:.1f} MB): read {t1 - t0:.3f} s, "
            f"read_ply check {t2 - t1:.3f} s, token move {t3 - t2:.3f} s, turn_ply {t4 - t3:.3f} s (all of it), "
            f"general ASCII writer {t5 - t4:.3f} s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", help="a make-samples folder (default: 8 real-size scans made in a temporary folder)")
    ap.add_argument("--scans", type=int, default=8)
    ap.add_argument("--frames", default="90")
    ap.add_argument("--jobs", default="1,2")
    ap.add_argument("--repeat", type=int, default=2)
    a = ap.parse_args()
    from pipelines.turn_dataset import TurnConfig, run

    work = Path(tempfile.mkdtemp(prefix="bench-turn-"))
    try:
        data = Path(a.data) if a.data else work / "samples"
        if not a.data:
            from oar_samplegen import SampleConfig, make_samples

            make_samples(SampleConfig(out=str(data), scans=a.scans, progress=False))
        rscan, ssg = data / RSCAN_DIR, data / SSG_DIR
        n = sum(1 for p in rscan.iterdir() if p.is_dir())
        print(parts(rscan))
        # cpu s/scan: this process's CPU time at --jobs 1 (workers' is not counted), steadier than the wall time
        # on a machine that other jobs share.
        print(f"{'frame':>6}{'jobs':>5}{'scans':>6}{'best s':>8}{'s/scan':>8}{'1,335 scans':>13}{'cpu s/scan':>12}")
        for theta in (int(t) for t in a.frames.split(",")):
            for jobs in (int(j) for j in a.jobs.split(",")):
                best, cpu = float("inf"), float("inf")
                for _ in range(a.repeat):
                    out = work / "out"
                    shutil.rmtree(out, ignore_errors=True)
                    t, c = time.perf_counter(), time.process_time()
                    rec = run(TurnConfig(rscan=str(rscan), ssg=str(ssg), out=str(out), frames=(theta,), jobs=jobs,
                                         progress=False))
                    best, cpu = min(best, time.perf_counter() - t), min(cpu, time.process_time() - c)
                    assert not rec[theta]["failed"], rec[theta]["failed"]
                per = best / n
                cpu_text = f"{cpu / n:>12.3f}" if jobs == 1 else f"{'-':>12}"
                print(f"{theta:>6}{jobs:>5}{n:>6}{best:>8.2f}{per:>8.3f}{per * REAL_SCANS / 60:>10.1f} min{cpu_text}")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
