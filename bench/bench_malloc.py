"""glibc's default malloc thresholds against pipelines.common.memory.keep_freed_memory, in alternating fresh processes.

Each round runs the same child twice, once per setting (the order alternates), so slow drifts of a shared
machine hit both alike. Children: ``evaluate`` — evaluate_model over bench/evaluate.py run's 548 synthetic
validation sub-graphs in the 4 cardinal frames (untrained FSOE model); ``step`` — the median of 30 training
steps (pipelines.train.train_step) of the paper batch (bench/_common.py). Prints each child's figures, the
medians and their ratio.

    python bench/bench_malloc.py [--what evaluate|step] [--rounds 4]
"""
from __future__ import annotations

import argparse
import json
import resource
import statistics
import time

from _common import fresh_process


def child_evaluate() -> dict:
    from evaluate import bench_inputs

    from oar_data.stream import ShardSet
    from pipelines.common.threads import set_threads
    from pipelines.evaluate import EvaluateConfig, evaluate_model
    from pipelines.training.checkpoint import load_model

    set_threads(0)
    shards, ckpt = bench_inputs()
    model, _ = load_model(ckpt)
    shardset = ShardSet(shards, "validation")
    cfg = EvaluateConfig(checkpoints=("x",), shards=str(shards), batch_size=32, progress=False)
    timing: dict = {}
    t0 = time.perf_counter()
    evaluate_model(model, shardset, cfg, timing)
    return {"seconds": time.perf_counter() - t0, "predict_s": timing["predict"],
            "metrics_thread_s": timing["metrics"]}


def child_step() -> dict:
    import torch
    from _common import paper_batch, seconds

    from oar_model import ModelConfig, build_model
    from pipelines.train import train_step

    torch.set_num_threads(1)
    torch.manual_seed(0)
    cfg = ModelConfig()
    model, batch = build_model(cfg).train(), paper_batch()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4, fused=True)
    return {"seconds": seconds(lambda: train_step(model, batch, cfg, opt), 30, warmup=5)}


def child(what: str, mode: str) -> None:
    from pipelines.common.memory import keep_freed_memory

    applied = keep_freed_memory() if mode == "keep" else False
    res = child_evaluate() if what == "evaluate" else child_step()
    usage = resource.getrusage(resource.RUSAGE_SELF)
    print(json.dumps({**res, "applied": applied, "minor_faults": usage.ru_minflt,
                      "max_rss_mb": usage.ru_maxrss / 1024}))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--what", default="evaluate", choices=["evaluate", "step"])
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--child", choices=["default", "keep"], help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args.what, args.child)
        return
    rows: dict[str, list[dict]] = {"default": [], "keep": []}
    for r in range(args.rounds):
        for mode in (("default", "keep") if r % 2 == 0 else ("keep", "default")):
            res = json.loads(fresh_process([__file__, "--what", args.what, "--child", mode]).strip().splitlines()[-1])
            rows[mode].append(res)
            extra = "".join(f", {k} {v:.2f}" for k, v in res.items() if k in ("predict_s", "metrics_thread_s"))
            print(f"round {r + 1} {mode:7s}: {res['seconds']:.3f} s{extra}, {res['minor_faults']} minor faults, "
                  f"peak {res['max_rss_mb']:.0f} MB (applied: {res['applied']})", flush=True)
    med = {m: {k: statistics.median(x[k] for x in v) for k in v[0] if k != "applied"} for m, v in rows.items()}
    for key in med["default"]:
        d, k = med["default"][key], med["keep"][key]
        print(f"median {key:17s} default {d:10.3f}  keep {k:10.3f}  default / keep {d / k:5.2f}")


if __name__ == "__main__":
    main()
