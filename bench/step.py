"""The training step at the paper's sizes (8 sub-graphs x 9 objects), timed as `oar train` takes it
(``pipelines.train.train_step``) on this machine's CPU. One tool, one question per subcommand:

    python bench/step.py speed [--encoder fsoe|pointnet] [--threads 1] [--steps 20] [--compile] [--profile]
        step time without / with AdamW / with fused AdamW, FLOPs per step against the machine's matmul FLOP/s,
        and the projected epoch; --compile: opt-in torch.compile (compile_model below)
    python bench/step.py precision [--threads 1] [--rounds 3]
        fp32, bf16 matmuls and bf16 autocast in alternating rounds: step, inference forward, matmul FLOP/s
    python bench/step.py busy [--policies default,PASSIVE] [--threads 0]
        the step alone and beside one CPU-bound process, per OpenMP wait policy (each in a fresh process)
    python bench/step.py gnns [--threads 1] [--rounds 3]
        an upper bound of batching the two relation GNNs: both as the model runs them against one over both
        edge sets (the same edge FLOPs in half the kernels)
    python bench/step.py dropout [--threads 1] [--rounds 3]
        an upper bound of any cheaper dropout: the step with the model's dropout (0.4) against none
    python bench/step.py attention [--rounds 7] [--reps 100]
        FSOE's patch attention: scaled_dot_product_attention with a bias against the hand-written softmax

The per-module split of a step is bench/profile_step.py. Figures: docs/performance.md.
"""
from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import time

from _common import EPOCH_SUBGRAPHS, PAPER_BATCH, fresh_process, matmul_flops_per_s, paper_batch, seconds, times

from oar_data.registry import ENCODERS


def _model(encoder: str = "fsoe", train: bool = True, **fields):
    import torch

    from oar_model import ModelConfig, build_model

    torch.manual_seed(0)
    cfg = ModelConfig(encoder=encoder, **fields)
    model = build_model(cfg)
    return cfg, model.train(train)


def compile_available() -> str | None:
    """None when ``torch.compile`` can run here on the CPU, else why not (no torch.compile, no C++ compiler)."""
    import torch
    from torch import nn

    if not hasattr(torch, "compile") or not hasattr(nn.Module, "compile"):
        return f"torch {torch.__version__} has no torch.compile / nn.Module.compile"
    try:
        from torch._inductor import config as inductor_config
        cxx = inductor_config.cpp.cxx
    except Exception as exc:  # noqa: BLE001 -- any import failure means "not here"
        return f"torch._inductor unavailable ({exc})"
    names = [c for c in (cxx if isinstance(cxx, tuple) else (cxx,)) if c]
    if not any(shutil.which(c) for c in names):
        return f"no C++ compiler found (looked for {', '.join(names)})"
    return None


def compile_model(model, parts: tuple[str, ...] = ("",), **options) -> bool:
    """Opt-in ``torch.compile`` of ``model`` in place (``nn.Module.compile``: the module object, its
    state_dict keys and its other methods stay as they are); ``parts`` names submodules ("" is the whole
    model's forward). Returns False, with a warning and the model untouched, where compiling is unavailable.
    ``options`` go to torch.compile (e.g. ``dynamic=True``: batches change their object and edge counts).
    """
    reason = compile_available()
    if reason is not None:
        import warnings
        warnings.warn(f"compile_model: not compiling: {reason}", RuntimeWarning, stacklevel=2)
        return False
    for name in parts:
        model.get_submodule(name).compile(**options)
    return True


def _adamw(model, fused: bool = True):
    import torch

    return torch.optim.AdamW(model.parameters(), lr=1e-4, weight_decay=1e-4, fused=fused)


# ----------------------------------------------------------------------------------------------- speed
def speed(args) -> None:
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    from pipelines.train import train_step

    torch.set_num_threads(args.threads)
    cfg, model = _model(args.encoder)
    batch = paper_batch()
    params = sum(p.numel() for p in model.parameters())
    print(f"model: encoder={cfg.encoder} hidden={cfg.hidden} params={params / 1e6:.2f} M; batch: "
          f"{len(batch['obj_batch'])} objects x {cfg.n_points} points, {batch['edge_index'].shape[1]} edges; "
          f"threads={torch.get_num_threads()}; load average {os.getloadavg()[0]:.2f}")
    with FlopCounterMode(display=False) as counter:  # before compiling: the counter sees the eager ops
        train_step(model, batch, cfg)
    flops = counter.get_total_flops()
    if args.compile and compile_model(model):
        t0 = time.perf_counter()
        train_step(model, batch, cfg)
        print(f"torch.compile: the first step (compiling) {time.perf_counter() - t0:.1f} s")
    steps = {}
    for name, opt in (("forward+backward", None), ("+ AdamW step", _adamw(model, False)),
                      ("+ fused AdamW", _adamw(model))):
        t = times(lambda o=opt: train_step(model, batch, cfg, o), args.steps, warmup=5)
        steps[name] = (statistics.median(t), min(t))
        print(f"{name:>17}: median {steps[name][0] * 1e3:6.1f} ms, min {steps[name][1] * 1e3:6.1f} ms per batch")
    print(f"FLOPs per step (fwd+bwd, matmul/linear): {flops / 1e9:.2f} GFLOP")
    for shape in ((4096, 256, 256), (2048, 2048, 2048), (576, 256, 256)):
        rate = matmul_flops_per_s(*shape)
        median, best = steps["forward+backward"]
        print(f"({shape[0]}x{shape[1]})@({shape[1]}x{shape[2]}) {rate / 1e9:.0f} GFLOP/s: the median step achieves "
              f"{flops / median / rate:.0%}, the fastest {flops / best / rate:.0%}")
    median, best = (t * EPOCH_SUBGRAPHS / PAPER_BATCH for t in steps["+ fused AdamW"])
    print(f"projected epoch of {EPOCH_SUBGRAPHS} sub-graphs: median {median:.0f} s, fastest {best:.0f} s")
    if args.profile:
        from torch.profiler import ProfilerActivity, profile

        with profile(activities=[ProfilerActivity.CPU]) as prof:
            for _ in range(5):
                train_step(model, batch, cfg)
        print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=25))


# ----------------------------------------------------------------------------------------------- precision
# our name -> (torch.backends.mkldnn.matmul.fp32_precision, `oar train --precision`)
PRECISION_SETTINGS = {"fp32": ("none", "fp32"), "bf16": ("bf16", "fp32"), "autocast": ("none", "bf16")}


def precision(args) -> None:
    import torch

    from pipelines.train import train_step
    from pipelines.training.precision import as_float, forward_context

    torch.set_num_threads(args.threads)
    if not torch.ops.mkldnn._is_mkldnn_bf16_supported():
        sys.exit("this CPU has no fast bf16 matmul in oneDNN (AVX512-BF16 or AMX): nothing to compare")
    cfg, model = _model()
    batch, opt, cpu = paper_batch(), _adamw(model), torch.device("cpu")
    a, b = torch.randn(576, 256), torch.randn(256, 256)

    def forward(prec: str):
        with torch.no_grad(), forward_context(prec, cpu):
            return as_float(model(batch))

    def matmul(prec: str):
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=prec == "bf16"):
            return a @ b

    rows = {name: {"matmul": [], "step": [], "forward": []} for name in PRECISION_SETTINGS}
    for _ in range(args.rounds):
        for name, (matmuls, prec) in PRECISION_SETTINGS.items():
            torch.backends.mkldnn.matmul.fp32_precision = matmuls
            model.train()
            rows[name]["step"].append(seconds(lambda p=prec: train_step(model, batch, cfg, opt, p, cpu), args.steps))
            model.eval()
            rows[name]["forward"].append(seconds(lambda p=prec: forward(p), args.steps))
            rows[name]["matmul"].append(2 * 576 * 256 * 256 / seconds(lambda p=prec: matmul(p), 30))
    model.eval()
    outs = {}
    for name, (matmuls, prec) in PRECISION_SETTINGS.items():
        torch.backends.mkldnn.matmul.fp32_precision = matmuls
        outs[name] = forward(prec)["rel_logits"].sigmoid()
    torch.backends.mkldnn.matmul.fp32_precision = "none"
    med = {n: {k: statistics.median(v) for k, v in r.items()} for n, r in rows.items()}
    print(f"threads {args.threads}, {args.rounds} alternating rounds, {args.steps} timed calls each")
    for name, m in med.items():
        print(f"{name}: matmul {m['matmul'] / 1e9:6.0f} GFLOP/s, training step {m['step'] * 1e3:6.1f} ms "
              f"(epoch of {EPOCH_SUBGRAPHS} sub-graphs: {m['step'] * EPOCH_SUBGRAPHS / PAPER_BATCH:.0f} s), "
              f"inference forward {m['forward'] * 1e3:6.1f} ms")
    f = med["fp32"]
    for name in ("bf16", "autocast"):
        h, gap = med[name], (outs[name] - outs["fp32"]).abs()
        print(f"{name} / fp32 speed: matmul {h['matmul'] / f['matmul']:.2f}x, training step "
              f"{f['step'] / h['step']:.2f}x, inference forward {f['forward'] / h['forward']:.2f}x; "
              f"probabilities {name} - fp32, one batch: max {gap.max().item():.2e}, mean {gap.mean().item():.2e}")


# ----------------------------------------------------------------------------------------------- busy
def busy_child(args) -> None:
    """In the fresh process: the median fused-AdamW step, and the threads it ran with."""
    from pipelines.common.threads import set_threads
    from pipelines.train import train_step

    n = set_threads(args.threads)
    cfg, model = _model()
    batch, opt = paper_batch(), _adamw(model)
    print(f"{seconds(lambda: train_step(model, batch, cfg, opt), args.steps, warmup=3) * 1e3:.1f} {n}")


def busy(args) -> None:
    import subprocess

    print(f"{'policy':>8} {'threads':>7} {'quiet ms':>9} {'busy ms':>8} {'busy/quiet':>10}")
    for policy in args.policies.split(","):
        env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")}
        if policy.startswith("spin="):  # libgomp: spin this many times before sleeping
            env["GOMP_SPINCOUNT"] = policy.removeprefix("spin=")
        elif policy != "default":
            env["OMP_WAIT_POLICY"] = policy
        ms = []
        for competing in (False, True):
            hog = subprocess.Popen([sys.executable, "-c", "while True: pass"]) if competing else None
            try:
                out = fresh_process([__file__, "busy-child", "--steps", str(args.steps), "--threads",
                                     str(args.threads)], env).split()
            finally:
                if hog is not None:
                    hog.kill()
                    hog.wait()
            ms.append(float(out[0]))
        print(f"{policy:>8} {int(out[1]):>7} {ms[0]:>9.1f} {ms[1]:>8.1f} {ms[1] / ms[0]:>10.2f}")


# ----------------------------------------------------------------------------------------------- gnns
def gnns(args) -> None:
    import torch

    torch.set_num_threads(args.threads)
    cfg, model = _model()
    batch = paper_batch()
    ind, dep = model.gnn_ind, model.gnn_dep  # the model's own two relation GNNs
    src, dst = batch["edge_index"]
    h = torch.randn(len(batch["obj_batch"]), cfg.hidden, requires_grad=True)
    e_ind, e_dep = (torch.randn(len(src), cfg.hidden, requires_grad=True) for _ in range(2))
    both_src, both_dst = torch.cat([src, src]), torch.cat([dst, dst])

    def two():
        _, z_ind = ind(h, e_ind, src, dst)
        _, z_dep = dep(h, e_dep, src, dst)
        (z_ind.sum() + z_dep.sum()).backward()

    def one_over_both():
        _, z = ind(h, torch.cat([e_ind, e_dep]), both_src, both_dst)
        z.sum().backward()

    for r in range(args.rounds):
        a, b = seconds(two, 15), seconds(one_over_both, 15)
        print(f"round {r + 1}: two relation GNNs {a * 1e3:.1f} ms, one over both edge sets {b * 1e3:.1f} ms "
              f"(forward + backward, {args.threads} thread(s)): batching saves at most {(a - b) * 1e3:.1f} ms")


# ----------------------------------------------------------------------------------------------- dropout
def dropout(args) -> None:
    import torch

    from oar_model import ModelConfig
    from pipelines.train import train_step

    torch.set_num_threads(args.threads)
    batch, paper = paper_batch(), ModelConfig().dropout
    runs = {}
    for p in (paper, 0.0):  # 0: mlp() builds no dropout layers at all
        cfg, model = _model(dropout=p)
        runs[p] = (cfg, model, _adamw(model))
    ms = {p: [] for p in runs}
    for _ in range(args.rounds):  # alternating, so both see the same machine load
        for p, (cfg, model, opt) in runs.items():
            ms[p].append(seconds(lambda c=cfg, m=model, o=opt: train_step(m, batch, c, o), args.steps) * 1e3)
    with_p, without = (statistics.median(ms[p]) for p in runs)
    print(f"{args.threads} thread(s), {args.rounds} alternating rounds of {args.steps} steps: dropout "
          f"{paper} {with_p:.1f} ms, none {without:.1f} ms per step: a dropout without its mask "
          f"work saves at most {with_p - without:.1f} ms ({(with_p - without) / with_p:.1%})")


# ----------------------------------------------------------------------------------------------- attention
def attention(args) -> None:
    import torch
    import torch.nn.functional as F

    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    n_obj, heads, tokens, dh = 72, 4, 16, 32  # one paper batch's objects, FSOE's patches and heads
    q, k, v = (torch.randn(n_obj, heads, tokens, dh, requires_grad=True) for _ in range(3))
    bias = torch.randn(n_obj, heads, tokens, tokens, requires_grad=True)

    def hand():
        return ((q @ k.transpose(-1, -2)) * dh ** -0.5 + bias).softmax(-1) @ v

    def sdpa():
        return F.scaled_dot_product_attention(q, k, v, attn_mask=bias)

    print(f"max |hand - sdpa| forward: {(hand() - sdpa()).abs().max().item():.2e}")
    ms = {"hand": [], "sdpa": []}
    for _ in range(args.rounds):  # interleaved, so both see the same machine load
        for name, fn in (("hand", hand), ("sdpa", sdpa)):
            ms[name].append(seconds(lambda f=fn: f().sum().backward(), args.reps, warmup=0) * 1e3)
    med = {n: statistics.median(t) for n, t in ms.items()}
    print(f"hand {med['hand']:.3f} ms, sdpa {med['sdpa']:.3f} ms per forward+backward; sdpa / hand = "
          f"{med['sdpa'] / med['hand']:.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], formatter_class=argparse.RawTextHelpFormatter)
    sub = ap.add_subparsers(dest="what", required=True)
    p = sub.add_parser("speed")
    p.add_argument("--encoder", default="fsoe", choices=ENCODERS)
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--compile", action="store_true")
    p.add_argument("--profile", action="store_true")
    p = sub.add_parser("precision")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--steps", type=int, default=10)
    for name in ("busy", "busy-child"):
        p = sub.add_parser(name)
        p.add_argument("--steps", type=int, default=20)
        p.add_argument("--threads", type=int, default=0, help="0: the CPUs this process may use")
        p.add_argument("--policies", default="default,PASSIVE")
    p = sub.add_parser("gnns")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--rounds", type=int, default=3)
    p = sub.add_parser("dropout")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--steps", type=int, default=10)
    p = sub.add_parser("attention")
    p.add_argument("--rounds", type=int, default=7)
    p.add_argument("--reps", type=int, default=100)
    p.add_argument("--threads", type=int, default=0)
    args = ap.parse_args()
    {"speed": speed, "precision": precision, "busy": busy, "busy-child": busy_child, "gnns": gnns,
     "dropout": dropout, "attention": attention}[args.what](args)


if __name__ == "__main__":
    main()
