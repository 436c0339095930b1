"""`oar evaluate`, its metrics, `oar predict` and exact turning, timed on inputs of real size. A subcommand each:

    python bench/evaluate.py run [--encoder fsoe|pointnet] [--batch-size 32] [--georule] [--dense] [--items 548]
        [--threads 0] [--compare [--repeat 3]]
        pipelines.evaluate.run over a synthetic validation split of 548 sub-graphs of 5-9 objects (mean about 8.7,
        128 points per object, labels derived from the geometry, written by the preprocess writer and cached
        under bench/out/evaluate) with an untrained checkpoint: seconds per phase (load / predict / metrics /
        georule / report). --compare: 1 frame, 4 frames and the 12 dense angles, with and without sharing the
        frame-invariant part of the forward.
    python bench/evaluate.py metrics [--frames 4] [--items 548] [--seed 0] [--no-constraint]
        oar_eval.metrics.evaluate_all on random items of real 3DSSG size (9 objects, all 72 ordered edges, 160
        classes, 26 predicates).
    python bench/evaluate.py predict [--checkpoint CKPT] [--scan SCAN_DIR] [--repeats 3] [--threads N]
        [--context whole|subgraphs]
        `oar predict` on a real-size scan, in-process and as a whole command (start-up included; its CPU time is
        the steadier figure on a shared machine). Without --scan, 8 real-density scans are generated and the one
        with the most objects is used; without --checkpoint an untrained model (the time does not depend on the
        weights).

    python bench/evaluate.py turns [--rounds 3] [--items 548] [--threads 1] [--steps 10]
        what exact turning costs: the lifted head and --frame-average against the plain model on the `run`
        split, alternating rounds of evaluate_model for 1 and 4 cardinal frames (goal: the lifted head's 4 frames
        <= 1.1x its 1 frame) and of a training step (pipelines.train.train_step), plain and lifted

As the `oar` command, idle OpenMP threads sleep instead of spinning (pipelines.common.threads.passive_wait_env).
Figures: docs/performance.md.
"""
from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
from _common import seconds

from oar_data.convert import ScanResult, subgraph_arrays
from oar_data.layout import ALIGNED, MANIFEST, RSCAN_DIR, SEMSEG, UNALIGNED
from oar_data.registry import CONTEXTS, ENCODERS
from oar_data.types import SubGraph
from oar_data.vocab import N_CLASSES, N_PREDICATES, bundled_vocabulary
from oar_eval import metrics
from pipelines.common.threads import passive_wait_env

passive_wait_env()  # before torch starts, as the CLI does

REPO = Path(__file__).resolve().parents[1]

# ----------------------------------------------------------------------------------------------- run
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
    from pipelines.inputs.preprocess_plan import ShardPlan
    from pipelines.preprocess import PreprocessConfig, write_converted, write_manifest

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
    records = [write_converted(cfg, s, [results[k] for k in part], vocab)
               for s, part in enumerate(np.array_split(np.arange(len(results)), n_shards))]
    write_manifest(cfg, vocab, ShardPlan([], []), records, root)
    return root


def untrained_checkpoint(path: Path, shards: Path, encoder: str, seed: int = 0) -> Path:
    """A checkpoint as `oar train` writes it, holding a freshly initialised model (timing needs no training)."""
    import torch

    from oar_data.manifest import read_manifest
    from oar_model import ModelConfig, build_model
    from pipelines.training.checkpoint import save
    from pipelines.training.config import TrainConfig

    torch.manual_seed(seed)
    m = read_manifest(shards)
    mc = ModelConfig(encoder=encoder, n_points=m["config"]["points"])
    save(path, {"model": build_model(mc).state_dict(), "model_cfg": mc.to_dict(), "epoch": 0,
                "train_cfg": asdict(TrainConfig(shards=str(shards), out=str(path.parent), seed=seed,
                                                  precision="fp32")),
                "classes": m["classes"], "relationships": m["relationships"],
                "schema_version": m["schema_version"], "shards_config_hash": m["config_hash"]})
    return path


def bench_inputs(n_items: int = 548, encoder: str = "fsoe") -> tuple[Path, Path]:
    """(shard folder, checkpoint) under bench/out/evaluate: the synthetic shards, built once and then reused, and
    an untrained checkpoint of ``encoder`` (written each time: cheap, and always of today's model)."""
    shards = OUT / f"shards-{n_items}"
    if not (shards / MANIFEST).is_file():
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
    from pipelines.training.checkpoint import load_model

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


def run_evaluate(args) -> None:
    from pipelines.common.memory import keep_freed_memory
    from pipelines.evaluate import EvaluateConfig, run

    keep_freed_memory()  # as the `oar` command does (bench/bench_malloc.py compares the two settings)

    if args.repeat < 1:
        sys.exit(f"--repeat: got {args.repeat}, expected at least 1")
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


# ----------------------------------------------------------------------------------------------- metrics
def random_items(rng: np.random.Generator, n_items: int, n_obj: int = 9, n_cls: int = N_CLASSES,
                 n_pred: int = N_PREDICATES):
    """Items shaped like the model's output: float32 softmax/sigmoid, ~1.5 % GT predicate density."""
    edges = np.array([(i, j) for i in range(n_obj) for j in range(n_obj) if i != j], dtype=np.int64)
    items = []
    for _ in range(n_items):
        gt_obj = rng.integers(0, n_cls, n_obj)
        logits = rng.normal(size=(n_obj, n_cls)) * 2
        logits[np.arange(n_obj), gt_obj] += rng.normal(3.0, 2.0, n_obj)  # partly right, like a trained model
        obj_probs = np.exp(logits - logits.max(1, keepdims=True))
        obj_probs /= obj_probs.sum(1, keepdims=True)
        gt_rel = (rng.random((len(edges), n_pred)) < 0.015).astype(np.int64)
        rel_logits = rng.normal(-3.0, 2.0, gt_rel.shape) + 3.0 * gt_rel
        items.append(dict(obj_probs=obj_probs.astype(np.float32), gt_obj=gt_obj, edges=edges,
                          rel_probs=(1 / (1 + np.exp(-rel_logits))).astype(np.float32), gt_rel=gt_rel))
    return items


def run_metrics(args) -> None:
    rng = np.random.default_rng(args.seed)
    frames = [random_items(rng, args.items) for _ in range(args.frames)]
    n_edges = sum(len(it["edges"]) for it in frames[0])
    total = 0.0
    for f, items in enumerate(frames):
        t0 = time.perf_counter()
        res = metrics.evaluate_all(items)
        dt = time.perf_counter() - t0
        total += dt
        print(f"frame {f}: evaluate_all {dt:.2f} s ({len(items)} items, {n_edges} edges); "
              f"PredCls R@50 {res['predcls']['R@50']:.2f}, SGCls R@50 {res['sgcls']['R@50']:.2f}, "
              f"Triplet R@100 {res['triplet']['R@100']:.2f}")
    print(f"total evaluate_all over {args.frames} frames: {total:.2f} s")
    if args.no_constraint:
        for mode in ("predcls", "sgcls"):
            t0 = time.perf_counter()
            metrics.scene_recall(frames[0], mode, topk_each=None)
            print(f"{mode} topk_each=None, one frame: {time.perf_counter() - t0:.2f} s")


# ----------------------------------------------------------------------------------------------- predict
STAGES = ("setup", "read", "sample", "predict", "write", "total")


def largest_generated_scan(root: Path) -> Path:
    from oar_data.rscan import read_semseg
    from oar_samplegen import SampleConfig
    from pipelines.make_samples import run

    run(SampleConfig(out=str(root), scans=8, seed=11, density=1.0, progress=False))
    folders = [p for p in (root / RSCAN_DIR).iterdir() if p.is_dir()]
    return max(folders, key=lambda p: len(read_semseg(p / SEMSEG)))


def untrained_predict_checkpoint(path: Path) -> Path:
    import torch

    from oar_data.schema import SCHEMA_VERSION
    from oar_data.vocab import bundled_vocabulary
    from oar_model import ModelConfig, build_model
    from pipelines.training.checkpoint import save

    torch.manual_seed(0)
    cfg = ModelConfig()
    vocab = bundled_vocabulary()
    save(path, {"model": build_model(cfg).state_dict(), "model_cfg": cfg.to_dict(), "classes": list(vocab.classes),
                "relationships": list(vocab.relationships), "schema_version": SCHEMA_VERSION})
    return path


def run_predict(args) -> None:

    from oar_data.ply import read_ply
    from pipelines.predict_scan import PredictConfig, run

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        scan = Path(args.scan) if args.scan else largest_generated_scan(tmp / "samples")
        ck = args.checkpoint or str(untrained_predict_checkpoint(tmp / "untrained.pt"))
        ply = next(p for p in (scan / ALIGNED, scan / UNALIGNED) if p.is_file())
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



# ----------------------------------------------------------------------------------------------- turns
def timed_evaluate(model, shardset, frames, frame_average: bool) -> float:
    from pipelines.evaluate import EvaluateConfig, evaluate_model

    cfg = EvaluateConfig(checkpoints=("x",), shards=str(shardset.root), frames=frames, batch_size=32,
                         frame_average=frame_average, progress=False)
    t0 = time.perf_counter()
    evaluate_model(model, shardset, cfg, {})
    return time.perf_counter() - t0


def run_turns(args) -> None:
    import torch

    from oar_data.stream import ShardSet, collate
    from oar_model import ModelConfig, build_model
    from pipelines.common.memory import keep_freed_memory
    from pipelines.train import train_step

    keep_freed_memory()
    torch.set_num_threads(args.threads)
    shards, _ = bench_inputs(args.items, "fsoe")
    shardset = ShardSet(shards, "validation")
    cfgs = {"plain": ModelConfig(), "lifted": ModelConfig(dep_head="lifted")}
    models = {}
    for name, cfg in cfgs.items():
        torch.manual_seed(0)
        models[name] = build_model(cfg)
    cases = {"plain 1": ("plain", (0,), False), "plain 4": ("plain", (0, 90, 180, 270), False),
             "plain FA 4": ("plain", (0, 90, 180, 270), True), "lifted 1": ("lifted", (0,), False),
             "lifted 4": ("lifted", (0, 90, 180, 270), False)}
    batch = collate(shardset.items(range(8), 0))
    opts = {n: torch.optim.AdamW(m.parameters(), lr=1e-4, fused=True) for n, m in models.items()}
    rounds: dict[str, list[float]] = {k: [] for k in [*cases, "step plain", "step lifted"]}
    for r in range(args.rounds):
        for key, (name, frames, fa) in cases.items():
            rounds[key].append(timed_evaluate(models[name], shardset, frames, fa))
        for name, model in models.items():
            model.train()
            rounds[f"step {name}"].append(seconds(lambda m=model, n=name: train_step(m, batch, cfgs[n], opts[n]),
                                                  args.steps, warmup=0))
        print(f"round {r + 1}: " + ", ".join(f"{k} {v[-1]:.3f} s" for k, v in rounds.items()))
    med = {k: statistics.median(v) for k, v in rounds.items()}
    print(f"{len(shardset)} sub-graphs, {args.threads} thread(s), medians of {args.rounds} alternating rounds:")
    for key, value in med.items():
        print(f"  {key:<12} {value:7.3f} s")
    print(f"lifted 4 / lifted 1 frames {med['lifted 4'] / med['lifted 1']:.2f} (goal <= 1.1); "
          f"plain 4 / 1 {med['plain 4'] / med['plain 1']:.2f}; frame average 4 / plain 4 "
          f"{med['plain FA 4'] / med['plain 4']:.2f}; lifted 4 / plain 4 {med['lifted 4'] / med['plain 4']:.2f}; "
          f"training step lifted / plain {med['step lifted'] / med['step plain']:.2f}")



def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], formatter_class=argparse.RawTextHelpFormatter)
    sub = ap.add_subparsers(dest="what", required=True)
    p = sub.add_parser("run")
    p.add_argument("--encoder", default="fsoe", choices=ENCODERS)
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument("--items", type=int, default=548)
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--georule", action="store_true")
    p.add_argument("--dense", action="store_true")
    p.add_argument("--compare", action="store_true",
                   help="also time 1 / 4 / 12 angles with and without sharing the frame-invariant part")
    p.add_argument("--repeat", type=int, default=3, help="rounds of the shared path in --compare (medians)")
    p = sub.add_parser("metrics")
    p.add_argument("--frames", type=int, default=4)
    p.add_argument("--items", type=int, default=548)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-constraint", action="store_true", help="also time topk_each=None SGCls/PredCls")
    p = sub.add_parser("predict")
    p.add_argument("--checkpoint", default=None)
    p.add_argument("--scan", default=None)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--context", default="whole", choices=CONTEXTS)
    p = sub.add_parser("turns")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--items", type=int, default=548)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--steps", type=int, default=10, help="training steps per model and round (median taken)")
    args = ap.parse_args()
    {"run": run_evaluate, "metrics": run_metrics, "predict": run_predict, "turns": run_turns}[args.what](args)


if __name__ == "__main__":
    main()
