"""Time `oar evaluate` (pipelines.evaluate.run) on a synthetic validation split of real size.

Builds (once, cached under bench/out/) a shard set of 548 validation sub-graphs of 5-9 objects (mean ≈ 8.7),
128 points per object, labels derived from the geometry, written by the preprocess writer
(oar_data.convert.subgraph_arrays -> pipelines.preprocess.concat -> oar_data.shard_io.write_shard ->
oar_data.manifest.build_manifest); and an untrained checkpoint of the chosen encoder. Then runs the four
cardinal frames and prints seconds per phase (load / predict / metrics / georule / report) and the total.
Goal: four frames over 548 sub-graphs in <= 10 s on this machine, 4 frames <= 1.5x one frame and the dense
30° sweep (12 angles) <= 2.5x one frame (``--compare`` prints those ratios, with and without sharing).

    python bench/bench_evaluate.py [--encoder fsoe|pointnet] [--batch-size 32]
        [--georule] [--dense] [--items 548] [--threads 0] [--compare [--repeat 3]]
"""
from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from oar_data.convert import ScanResult, subgraph_arrays
from oar_data.types import SubGraph
from oar_data.vocab import bundled_vocabulary

OUT = Path(__file__).resolve().parent / "out" / "evaluate"
OBJECT_COUNTS, OBJECT_P = (5, 6, 7, 8, 9), (0.02, 0.03, 0.05, 0.10, 0.80)  # mean 8.63, like the real 8.7


def room(rng: np.random.Generator, n_objects: int, points: int) -> tuple[dict[int, str], dict[int, np.ndarray]]:
    """A 6 m × 6 m room of boxes: instance id -> class name and -> (points, 3) surface-ish samples."""
    vocab = bundled_vocabulary()
    names, pts = {}, {}
    for oid in range(1, n_objects + 1):
        centre = np.array([rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(0.2, 1.5)])
        size = rng.uniform(0.2, 1.5, 3)
        names[oid] = vocab.classes[int(rng.integers(len(vocab.classes)))]
        pts[oid] = (centre + (rng.random((points, 3)) - 0.5) * size).astype(np.float32)
    return names, pts


def geometric_relationships(ids: list[int], pts: dict[int, np.ndarray], rng) -> tuple[tuple, ...]:
    """Directional rows by the sign of the centroid displacement for pairs within 2 m, `close by` within 1 m,
    a few random observer-independent rows (so every metric has something to count)."""
    rels = bundled_vocabulary().relationships
    mu = {i: pts[i].mean(0) for i in ids}
    rows = []
    for s in ids:
        for o in ids:
            if s == o:
                continue
            d = mu[s] - mu[o]
            if np.hypot(d[0], d[1]) < 2.0:
                rows.append((s, o, rels.index("left" if d[0] < 0 else "right")))
                rows.append((s, o, rels.index("front" if d[1] < 0 else "behind")))
            if np.linalg.norm(d) < 1.0:
                rows.append((s, o, rels.index("close by")))
            if rng.random() < 0.05:
                rows.append((s, o, int(rng.integers(1, len(rels)))))
    return tuple((s, o, r, rels[r]) for s, o, r in dict.fromkeys(rows))


def synthetic_shards(root: Path, n_items: int, points: int = 128, seed: int = 0, n_shards: int = 2) -> Path:
    """A shard folder with ``n_items`` validation sub-graphs (about 3.5 per scan), written like preprocess."""
    from oar_data.manifest import build_manifest
    from oar_data.shard_io import write_shard
    from pipelines.preprocess import Plan, PreprocessConfig, atomic_write_json, concat, shard_stats

    vocab, rng = bundled_vocabulary(), np.random.default_rng(seed)
    results, made = [], 0
    while made < n_items:
        scan = f"00000000-0000-4000-8000-{len(results):012d}"
        names, pts = room(rng, 26, points)
        res = ScanResult(scan)
        for number in range(1, min(4, n_items - made) + 1):
            ids = sorted(rng.choice(list(names), rng.choice(OBJECT_COUNTS, p=OBJECT_P), replace=False).tolist())
            sg = SubGraph(scan, number, {i: names[i] for i in ids}, geometric_relationships(ids, pts, rng))
            res.subgraphs.append(subgraph_arrays(sg, 1, pts, vocab))
        results.append(res)
        made += len(res.subgraphs)
    root.mkdir(parents=True, exist_ok=True)
    cfg = PreprocessConfig(rscan="synthetic", ssg="synthetic", out=str(root), points=points, seed=seed)
    records = []
    for s, part in enumerate(np.array_split(np.arange(len(results)), n_shards)):
        chunk = [results[k] for k in part]
        arrays = concat(chunk, {r.scan_id: i for i, r in enumerate(chunk)})
        info = write_shard(root / f"shard-{s:05d}.zarr", arrays, points, "zstd")
        records.append({"name": f"shard-{s:05d}.zarr", **info, "scans": [r.scan_id for r in chunk], "failed": [],
                        "skipped": [], "timing": {"parse": 0.0, "sample": 0.0, "descriptors": 0.0, "write": 0.0},
                        **shard_stats(arrays, vocab)})
    atomic_write_json(root / "manifest.json", build_manifest(cfg, vocab, Plan([], []), records, root))
    return root


def untrained_checkpoint(path: Path, shards: Path, encoder: str, seed: int = 0) -> Path:
    """A checkpoint as `oar train` writes it, holding a freshly initialised model (timing needs no training)."""
    import torch

    from oar_data.manifest import read_manifest
    from oar_model import ModelConfig, build_model
    from pipelines.checkpoint import save
    from pipelines.train import TrainConfig

    torch.manual_seed(seed)
    m = read_manifest(shards)
    mc = ModelConfig(encoder=encoder, n_points=m["config"]["points"])
    save(path, {"model": build_model(mc).state_dict(), "model_cfg": mc.to_dict(), "epoch": 0,
                "train_cfg": asdict(TrainConfig(shards=str(shards), out=str(path.parent), seed=seed)),
                "classes": m["classes"], "relationships": m["relationships"],
                "schema_version": m["schema_version"], "shards_config_hash": m["config_hash"]})
    return path


def bench_inputs(n_items: int = 548, encoder: str = "fsoe") -> tuple[Path, Path]:
    """(shard folder, checkpoint) under bench/out/evaluate: the synthetic shards, built once and then reused, and
    an untrained checkpoint of ``encoder`` (written each time: cheap, and always of today's model)."""
    shards = OUT / f"shards-{n_items}"
    if not (shards / "manifest.json").is_file():
        t0 = time.perf_counter()
        shutil.rmtree(shards, ignore_errors=True)
        synthetic_shards(shards, n_items)
        print(f"built synthetic shards in {time.perf_counter() - t0:.1f} s: {shards}")
    return shards, untrained_checkpoint(OUT / f"untrained-{encoder}.pt", shards, encoder)


class PerFrame:
    """The model without ``forward_frames``: predict_batches then runs one full forward per angle (the old path)."""

    def __init__(self, model):
        self.model = model

    def eval(self):
        self.model.eval()
        return self

    def __call__(self, batch):
        return self.model(batch)


def time_angles(model, shardset, frames, dense: bool, batch_size: int) -> float:
    """Seconds of evaluate_model (prediction + metrics) for ``frames`` (+ the 12 dense angles)."""
    from pipelines.evaluate import EvaluateConfig, evaluate_model

    cfg = EvaluateConfig(checkpoints=("x",), shards=str(shardset.root), frames=frames, dense=dense,
                         batch_size=batch_size, progress=False)
    t0 = time.perf_counter()
    evaluate_model(model, shardset, cfg, {})
    return time.perf_counter() - t0


def compare(ckpt: Path, shards: Path, batch_size: int, repeat: int = 1) -> None:
    """1 frame, 4 frames and the dense sweep, with the frame-invariant part shared (``repeat`` rounds, medians:
    this machine's speed drifts within minutes) and without (once; its ratios are near 4 and 12)."""
    import statistics

    from oar_data.stream import ShardSet
    from pipelines.checkpoint import load_model

    model, _ = load_model(ckpt)
    shardset = ShardSet(shards, "validation")

    def triple(m) -> tuple[float, float, float]:
        one = time_angles(m, shardset, (0,), False, batch_size)
        four = time_angles(m, shardset, (0, 90, 180, 270), False, batch_size)
        dense = time_angles(m, shardset, (0,), True, batch_size)  # 0..330 every 30 degrees: 12 angles
        return one, four, dense

    rounds = [triple(model) for _ in range(repeat)]
    rows = {f"shared, median of {repeat}": tuple(statistics.median(r[i] for r in rounds) for i in range(3)),
            "per frame (before)": triple(PerFrame(model))}
    if repeat > 1:
        print("shared rounds (1 / 4 / 12 s): " + "; ".join(" / ".join(f"{x:.2f}" for x in r) for r in rounds)
              + "; ratios 4/1: " + ", ".join(f"{r[1] / r[0]:.2f}" for r in rounds)
              + "; 12/1: " + ", ".join(f"{r[2] / r[0]:.2f}" for r in rounds))
    print(f"{'path':<24} {'1 frame s':>9} {'4 frames s':>10} {'4/1':>5} {'12 angles s':>11} {'12/1':>5}")
    for name, (one, four, dense) in rows.items():
        print(f"{name:<24} {one:>9.2f} {four:>10.2f} {four / one:>5.2f} {dense:>11.2f} {dense / one:>5.2f}")


def main() -> None:
    from pipelines.evaluate import EvaluateConfig, run
    from pipelines.memory import keep_freed_memory

    keep_freed_memory()  # as the `oar` command does (bench/bench_malloc.py compares the two settings)

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--encoder", default="fsoe", choices=["fsoe", "pointnet"])
    ap.add_argument("--batch-size", type=int, default=32)
    ap.add_argument("--items", type=int, default=548)
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--georule", action="store_true")
    ap.add_argument("--dense", action="store_true")
    ap.add_argument("--compare", action="store_true",
                    help="also time 1 / 4 / 12 angles with and without sharing the frame-invariant part")
    ap.add_argument("--repeat", type=int, default=3, help="rounds of the shared path in --compare (medians)")
    args = ap.parse_args()
    if args.repeat < 1:
        ap.error(f"--repeat: got {args.repeat}, expected at least 1")
    shards, ckpt = bench_inputs(args.items, args.encoder)
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as out:
        cfg = EvaluateConfig(checkpoints=(str(ckpt),), shards=str(shards), georule=args.georule, dense=args.dense,
                             out=out, batch_size=args.batch_size, threads=args.threads, progress=False)
        t0 = time.perf_counter()
        res = run(cfg)
        total = time.perf_counter() - t0
    n_obj = res["n_subgraphs"]
    dense = f" + dense {len(res['dense_angles'])}" if args.dense else ""
    print(f"{n_obj} sub-graphs, frames {res['frames']}{dense}"
          f", encoder {args.encoder}, batch {args.batch_size}, georule {args.georule}")
    for phase, sec in res["timing_s"].items():
        print(f"  {phase:8s} {sec:6.2f} s")
    print(f"load average before / after: {load_before:.2f} / {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(f"total run(): {total:.2f} s (goal <= 10 s for the four cardinal frames)")
    if args.compare:
        compare(ckpt, shards, args.batch_size, args.repeat)


if __name__ == "__main__":
    main()
