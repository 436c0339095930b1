"""What exact turning costs: the lifted head and --frame-average against the plain model, in one process.

On bench_evaluate's synthetic validation split of real size (548 sub-graphs, untrained models of the paper's
sizes), alternating rounds of:
- evaluate_model (prediction + metrics) for 1 and for the 4 cardinal frames: plain OAR, plain OAR with
  frame_average, the lifted head (goal: its 4 frames <= 1.1x its 1 frame: the four frames share its four turns);
- one training step (forward + backward + AdamW) on 8 sub-graphs, plain and lifted.
Prints every round and the medians.

    PYTHONPATH=. python bench/bench_turns.py [--rounds 3] [--items 548] [--threads 1]
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from anywhere without installing
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_evaluate import bench_inputs  # noqa: E402


def timed_evaluate(model, shardset, frames, frame_average: bool) -> float:
    from pipelines.evaluate import EvaluateConfig, evaluate_model

    cfg = EvaluateConfig(checkpoints=("x",), shards=str(shardset.root), frames=frames, batch_size=32,
                         frame_average=frame_average, progress=False)
    t0 = time.perf_counter()
    evaluate_model(model, shardset, cfg, {})
    return time.perf_counter() - t0


def timed_step(model, cfg, batch, opt) -> float:
    from oar_model.losses import compute_loss

    t0 = time.perf_counter()
    loss, _ = compute_loss(model(batch), batch, cfg)
    opt.zero_grad()
    loss.backward()
    opt.step()
    return time.perf_counter() - t0


def main() -> None:
    import torch

    from oar_data.stream import ShardSet, collate
    from oar_model import ModelConfig, build_model
    from pipelines.memory import keep_freed_memory

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--items", type=int, default=548)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--steps", type=int, default=10, help="training steps per model and round (median taken)")
    args = ap.parse_args()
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
            steps = [timed_step(model, cfgs[name], batch, opts[name]) for _ in range(args.steps)]
            rounds[f"step {name}"].append(statistics.median(steps))
        print(f"round {r + 1}: " + ", ".join(f"{k} {v[-1]:.3f} s" for k, v in rounds.items()))
    med = {k: statistics.median(v) for k, v in rounds.items()}
    print(f"{len(shardset)} sub-graphs, {args.threads} thread(s), medians of {args.rounds} alternating rounds:")
    for key, value in med.items():
        print(f"  {key:<12} {value:7.3f} s")
    print(f"lifted 4 / lifted 1 frames {med['lifted 4'] / med['lifted 1']:.2f} (goal <= 1.1); "
          f"plain 4 / 1 {med['plain 4'] / med['plain 1']:.2f}; frame average 4 / plain 4 "
          f"{med['plain FA 4'] / med['plain 4']:.2f}; lifted 4 / plain 4 {med['lifted 4'] / med['plain 4']:.2f}; "
          f"training step lifted / plain {med['step lifted'] / med['step plain']:.2f}")


if __name__ == "__main__":
    main()
