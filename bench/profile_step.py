"""Per-module time of one OARModel training step (forward + backward + fused AdamW) at the paper's sizes.

Usage: python bench/profile_step.py [--steps 10] [--warmup 3] [--threads 2] [--encoder fsoe]

Forward time is attributed by ``torch.profiler.record_function`` ranges opened around modules (forward hooks)
and around FSOE's steps (its functions wrapped here; the model code is not changed). Backward time is
attributed through the profiler's sequence numbers: each ``autograd::engine::evaluate_function: XBackward``
event carries the number of the forward op that created it, and goes to the range that op ran in. The
optimizer and the loss get their own ranges. Rows: ms per step (forward, backward, total) and share of the
profiled step; "other" is the profiled step minus every range (Python glue, AccumulateGrad, zero_grad). The
profiler's own overhead inflates small kernels, so the plain step time (median, min) is printed beside it.
"""
from __future__ import annotations

import argparse
import os
import statistics
import time
from collections import defaultdict

import torch
from _common import paper_batch, times
from torch.autograd.profiler import record_function
from torch.profiler import ProfilerActivity, profile

import oar_model.fsoe as fsoe
from oar_data.registry import ENCODERS
from oar_model import ModelConfig, build_model, compute_loss
from pipelines.train import train_step

# (label, attribute of the model) for the module ranges; FSOE's inner steps are labelled in ``wrap_fsoe``.
MODULE_RANGES = [
    ("fsoe: patch MLP", "encoder.point_mlp"), ("fsoe: patch MLP", "encoder.position_mlp"),
    ("fsoe: attention", "encoder.bias_mlp"), ("fsoe: attention", "encoder.blocks"),
    ("fsoe: pool + proj", "encoder"), ("descriptor MLPs (phi)", "phi_node"), ("descriptor MLPs (phi)", "phi_ind"),
    ("descriptor MLPs (phi)", "phi_dep"), ("node GNN", "node_gnn"), ("relation GNN ind", "gnn_ind"),
    ("relation GNN dep", "gnn_dep"), ("heads (obj, merge, cls, aux)", "obj_head"),
    ("heads (obj, merge, cls, aux)", "merge"), ("heads (obj, merge, cls, aux)", "rel_cls"),
    ("heads (obj, merge, cls, aux)", "aux_ind"), ("heads (obj, merge, cls, aux)", "aux_dep"),
]
# FSOE functions looked up through the module's globals at call time, so wrapping them labels every call.
# (Where the encoder pools with ``self.point_mlp(...).max()`` instead of ``mlp_max``, that max-pool over the k
# neighbours runs outside the point_mlp range and is counted in "fsoe: pool + proj".)
FSOE_FUNCTIONS = [("fsoe: normalise", "normalise_objects"), ("fsoe: FPS", "farthest_point_sample"),
                  ("fsoe: k-NN + gather", "group_patches"), ("fsoe: k-NN + gather", "knn_patches"),
                  ("fsoe: patch MLP", "mlp_max"),
                  ("fsoe: frames + invariants", "patch_invariants")]
LABELS = list(dict.fromkeys([label for label, _ in FSOE_FUNCTIONS + MODULE_RANGES]
                            + ["forward glue", "loss", "optimizer"]))


def _attr(obj, dotted: str):
    for name in dotted.split("."):
        obj = getattr(obj, name, None)
    return obj


def add_module_ranges(model: torch.nn.Module) -> None:
    """Open a record_function range (named by its label) for the forward of each module in MODULE_RANGES."""
    for label, dotted in MODULE_RANGES:
        module = _attr(model, dotted)
        if module is None:
            continue
        # a ModuleList is iterated, never called: label its members
        for member in module if isinstance(module, torch.nn.ModuleList) else [module]:
            _hook(member, label)


def _hook(module: torch.nn.Module, label: str) -> None:
    stack: list = []

    def pre(_m, _args):
        stack.append(record_function(label))
        stack[-1].__enter__()

    def post(_m, _args, _out):
        stack.pop().__exit__(None, None, None)

    module.register_forward_pre_hook(pre)
    module.register_forward_hook(post)


def wrap_fsoe() -> None:
    """Label FSOE's steps (those that exist in this version of fsoe.py)."""
    for label, name in FSOE_FUNCTIONS:
        fn = getattr(fsoe, name, None)
        if fn is None:
            continue

        def wrapped(*args, _fn=fn, _label=label, **kwargs):
            with record_function(_label):
                return _fn(*args, **kwargs)

        setattr(fsoe, name, wrapped)


def labelled_step(model, batch, cfg, opt) -> None:
    """pipelines.train.train_step with profiler ranges around the forward, the loss and the optimizer."""
    with record_function("forward glue"):
        out = model(batch)
    with record_function("loss"):
        loss, _ = compute_loss(out, batch, cfg)
    model.zero_grad(set_to_none=True)
    loss.backward()
    with record_function("optimizer"):
        opt.step()


def _label_of(event, labels: set[str]) -> str | None:
    while event is not None:
        if event.name in labels:
            return event.name
        event = event.cpu_parent
    return None


def attribute(events, labels: list[str]) -> tuple[dict, dict]:
    """(forward us, backward us) per label, summed over the profiled steps.

    Forward: each range's wall time minus the ranges nested in it (the "forward glue" range around the whole
    forward keeps what no module range holds). Backward: each top-level evaluate_function event, to the
    innermost range of the forward op with its sequence number.
    """
    label_set = set(labels)
    forward, backward = defaultdict(float), defaultdict(float)
    seq_label = {}
    for ev in events:
        if ev.name.startswith("autograd::engine::evaluate_function") or ev.name in label_set:
            continue
        label = _label_of(ev.cpu_parent, label_set)
        if ev.sequence_nr >= 0 and label is not None and not ev.name.startswith("autograd::"):
            seq_label.setdefault(ev.sequence_nr, label)
    for ev in events:
        if ev.name in label_set:
            nested = sum(c.cpu_time_total for c in ev.cpu_children if c.name in label_set)
            forward[ev.name] += ev.cpu_time_total - nested
        elif ev.name.startswith("autograd::engine::evaluate_function") and ev.cpu_parent is None:
            backward[seq_label.get(ev.sequence_nr, "other")] += ev.cpu_time_total
    return forward, backward


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--encoder", default="fsoe", choices=ENCODERS)
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    cfg = ModelConfig(encoder=args.encoder)
    model, batch = build_model(cfg).train(), paper_batch()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4, weight_decay=1e-4, fused=True)
    print(f"load average before: {os.getloadavg()[0]:.2f}; threads={torch.get_num_threads()}")
    for _ in range(args.warmup):
        labelled_step(model, batch, cfg, opt)
    plain_times = times(lambda: train_step(model, batch, cfg, opt), args.steps, warmup=0)
    plain = (statistics.median(plain_times), min(plain_times))
    wrap_fsoe()
    add_module_ranges(model)
    t0 = time.perf_counter()
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(args.steps):
            labelled_step(model, batch, cfg, opt)
    profiled = (time.perf_counter() - t0) / args.steps * 1e3
    forward, backward = attribute(prof.events(), LABELS)
    n = args.steps
    rows = [(label, forward.get(label, 0.0) / n / 1e3, backward.get(label, 0.0) / n / 1e3) for label in LABELS]
    covered = sum(f + b for _, f, b in rows)
    rows.append(("other (glue, AccumulateGrad, zero_grad)", 0.0, profiled - covered))
    print(f"plain step (fwd+bwd+fused AdamW): median {plain[0] * 1e3:.1f} ms, min {plain[1] * 1e3:.1f} ms; "
          f"profiled step {profiled:.1f} ms; load average after: {os.getloadavg()[0]:.2f}")
    print(f"{'module':<42}{'fwd ms':>9}{'bwd ms':>9}{'total':>9}{'share':>8}")
    for label, f, b in rows:
        print(f"{label:<42}{f:9.2f}{b:9.2f}{f + b:9.2f}{(f + b) / profiled:8.1%}")
    print(f"{'profiled step':<42}{'':>18}{profiled:9.2f}")


if __name__ == "__main__":
    main()
