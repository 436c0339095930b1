"""Would bf16 (oneDNN on AVX512-BF16 / AMX CPUs) speed OAR up here? fp32, bf16 matmuls and autocast, in one process.

Two ways: "bf16": torch >= 2.9 runs float32 matmuls and Linear layers with bf16 inputs and fp32 accumulation
(``torch.backends.mkldnn.matmul.fp32_precision = "bf16"``), tensors stay float32; "autocast":
``torch.autocast("cpu", torch.bfloat16)`` around the forward, so the outputs of matmuls and Linear layers are bf16
tensors and the ops after them run in bf16 (the loss in fp32). This script alternates the three settings round by
round (this machine drifts within minutes) and prints, per setting:
the median matmul FLOP/s of one (576 x 256) @ (256 x 256) product, the training step of bench_model.py's paper
batch (forward + backward + fused AdamW), and an inference forward of the same batch; then the ratios and how
far the bf16 outputs are from the fp32 ones. "autocast" is `oar train --precision bf16` (opt-in; fp32 is the default).

    PYTHONPATH=. python bench/bench_precision.py [--threads 1] [--rounds 3] [--steps 10]
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_model import EPOCH_SUBGRAPHS, paper_batch  # noqa: E402

from oar_model import ModelConfig, build_model, compute_loss  # noqa: E402
from pipelines.precision import as_float, forward_context  # noqa: E402

# our name -> (torch.backends.mkldnn.matmul.fp32_precision, autocast to bf16)
SETTINGS = {"fp32": ("none", False), "bf16": ("bf16", False), "autocast": ("none", True)}


def seconds(fn, repeats: int) -> float:
    """Median seconds of ``repeats`` calls of fn, after two warm-up calls."""
    fn(), fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=10)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    if not torch.ops.mkldnn._is_mkldnn_bf16_supported():
        sys.exit("this CPU has no fast bf16 matmul in oneDNN (AVX512-BF16 or AMX): nothing to compare")
    torch.manual_seed(0)
    cfg = ModelConfig()
    model, batch = build_model(cfg), paper_batch()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4, weight_decay=1e-4, fused=True)
    a, b, cpu = torch.randn(576, 256), torch.randn(256, 256), torch.device("cpu")

    cast = [False]

    def run_model():  # as pipelines/train.py's step does
        with forward_context("bf16" if cast[0] else "fp32", cpu):
            out = model(batch)
        return as_float(out)

    def step():
        loss, _ = compute_loss(run_model(), batch, cfg)
        model.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    def matmul():
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=cast[0]):
            return a @ b

    def forward():
        with torch.no_grad():
            return run_model()

    rows = {name: {"matmul": [], "step": [], "forward": []} for name in SETTINGS}
    for _ in range(args.rounds):
        for name, (value, cast[0]) in SETTINGS.items():
            torch.backends.mkldnn.matmul.fp32_precision = value
            model.train()
            rows[name]["step"].append(seconds(step, args.steps))
            model.eval()
            rows[name]["forward"].append(seconds(forward, args.steps))
            rows[name]["matmul"].append(2 * 576 * 256 * 256 / seconds(matmul, 30))
    model.eval()
    outs = {}
    for name, (value, cast[0]) in SETTINGS.items():
        torch.backends.mkldnn.matmul.fp32_precision = value
        outs[name] = forward()["rel_logits"].sigmoid()
    torch.backends.mkldnn.matmul.fp32_precision, cast[0] = "none", False
    med = {n: {k: statistics.median(v) for k, v in r.items()} for n, r in rows.items()}
    print(f"threads {args.threads}, {args.rounds} alternating rounds, {args.steps} timed calls each")
    for name, m in med.items():
        print(f"{name}: matmul {m['matmul'] / 1e9:6.0f} GFLOP/s, training step {m['step'] * 1e3:6.1f} ms "
              f"(epoch of {EPOCH_SUBGRAPHS} sub-graphs: {m['step'] * EPOCH_SUBGRAPHS / 8:.0f} s), "
              f"inference forward {m['forward'] * 1e3:6.1f} ms")
    f = med["fp32"]
    for name in ("bf16", "autocast"):
        h, gap = med[name], (outs[name] - outs["fp32"]).abs()
        print(f"{name} / fp32 speed: matmul {h['matmul'] / f['matmul']:.2f}x, training step "
              f"{f['step'] / h['step']:.2f}x, inference forward {f['forward'] / h['forward']:.2f}x; "
              f"probabilities {name} - fp32, one batch: max {gap.max().item():.2e}, mean {gap.mean().item():.2e}")


if __name__ == "__main__":
    main()
