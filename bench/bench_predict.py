"""Time `oar predict` on a real-size scan: PLY read, sampling, the model on every pair, writing; in-process and as
a whole `oar predict` command (interpreter and torch start-up included; its wall and CPU time: on a shared machine
the CPU time is the steadier figure).

Usage (from the repository root):
    python bench/bench_predict.py [--checkpoint CKPT] [--scan SCAN_DIR] [--repeats 3] [--threads N]
        [--context whole|subgraphs]
Without --scan, 8 real-density scans are generated (`oar make-samples DIR --scans 8 --seed 11 --density 1.0`) and
the one with the most objects (50, about 110k vertices, a 10 MB ASCII PLY) is used. Without --checkpoint an
untrained model of the default sizes is saved and used: the time does not depend on the weights.
"""
from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from pipelines.threads import passive_wait_env

REPO = Path(__file__).resolve().parents[1]

passive_wait_env()  # as the CLI does, before torch starts: idle OpenMP threads sleep instead of spinning

STAGES = ("setup", "read", "sample", "predict", "write", "total")


def largest_generated_scan(root: Path) -> Path:
    from oar_data.rscan import read_semseg
    from oar_data.samplegen import SampleConfig
    from pipelines.make_samples import run

    run(SampleConfig(out=str(root), scans=8, seed=11, density=1.0, progress=False))
    folders = [p for p in (root / "3RScan").iterdir() if p.is_dir()]
    return max(folders, key=lambda p: len(read_semseg(p / "semseg.v2.json")))


def untrained_checkpoint(path: Path) -> Path:
    import torch

    from oar_data.schema import SCHEMA_VERSION
    from oar_data.vocab import bundled_vocabulary
    from oar_model import ModelConfig, build_model
    from pipelines.checkpoint import save

    torch.manual_seed(0)
    cfg = ModelConfig()
    vocab = bundled_vocabulary()
    save(path, {"model": build_model(cfg).state_dict(), "model_cfg": cfg.to_dict(), "classes": list(vocab.classes),
                "relationships": list(vocab.relationships), "schema_version": SCHEMA_VERSION})
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--scan", default=None)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--context", default="whole", choices=("whole", "subgraphs"))
    args = ap.parse_args()

    from oar_data.ply import read_ply
    from pipelines.predict_scan import PredictConfig, run

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        scan = Path(args.scan) if args.scan else largest_generated_scan(tmp / "samples")
        ck = args.checkpoint or str(untrained_checkpoint(tmp / "untrained.pt"))
        ply = next(p for p in (scan / "labels.instances.align.annotated.v2.ply",
                               scan / "labels.instances.annotated.v2.ply") if p.is_file())
        mesh = read_ply(ply)
        n_obj = len([i for i in np.unique(mesh.object_ids) if i >= 1])
        print(f"scan {scan.name}: {n_obj} objects, {len(mesh.vertices)} vertices, {len(mesh.faces)} faces, "
              f"{ply.stat().st_size / 1e6:.1f} MB ({ply.name}); context {args.context}, "
              f"threads {args.threads or 'default'}")
        runs = []
        for k in range(args.repeats):
            cfg = PredictConfig(checkpoint=ck, scan=str(scan), out=str(tmp / f"out{k}"), yaw=30.0, progress=False,
                                threads=args.threads, context=args.context)
            runs.append(run(cfg)["timing"])
        med = {s: statistics.median(r[s] for r in runs) for s in STAGES}
        print("in-process, median of", args.repeats, ":", ", ".join(f"{s} {med[s]:.3f} s" for s in STAGES))
        print(f"  from the PLY read to the written graph: {med['total'] - med['setup']:.3f} s "
              f"(setup = reading the checkpoint and building the model)")
        import resource

        walls, cpus = [], []
        for k in range(args.repeats):
            cmd = [sys.executable, str(REPO / "cli.py"), "predict", "--checkpoint", ck, "--scan", str(scan),
                   "--out", str(tmp / f"cli{k}"), "--yaw", "30", "--context", args.context,
                   "--threads", str(args.threads)]
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True, cwd=REPO)
            walls.append(time.perf_counter() - t0)
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpus.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
        print(f"`oar predict` command (Python and torch start-up included): wall median "
              f"{statistics.median(walls):.2f} s of {', '.join(f'{w:.2f}' for w in walls)}; "
              f"CPU (user + system) median {statistics.median(cpus):.2f} s")


if __name__ == "__main__":
    main()
