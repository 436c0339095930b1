"""Where two training processes' time goes on this machine: `oar train` under torchrun (two 1-thread ranks, gloo)
took as long per epoch as one process, though each rank computes half of each step. One run, one table:

    python bench/ddp.py [--steps 30] [--rounds 2] [--batch 8] [--shards SHARDS]

Each setting runs in fresh processes with 1 torch thread each, on batches of the paper's shape
(``_common.paper_batch``: equal sub-graphs, so no rank waits for a larger batch), timing
``pipelines.train.train_step`` with fused AdamW as `oar train` takes it:

    alone-full    one process, the whole batch (--batch sub-graphs): today's default
    alone-half    one process, half the batch: what one rank computes
    pair-half     two independent processes at once, half the batch each, no communication: what the machine
                  gives two processes (their steps overlap; a barrier starts them together)
    ddp-half      two DDP ranks, half the batch each: the torchrun setting (gradients all-reduced in backward)
    ddp-nosync    the same under DDP's no_sync(): the DDP wrapper without its all-reduce
    ddp-fp16comm  ddp-half with torch's fp16_compress_hook: half the bytes all-reduced (bf16: CUDA only)
    allreduce     two ranks all-reducing one flat fp32 tensor of the model's parameter count, nothing else
    alone-full-bf16, ddp-half-bf16, ddp-bf16-fp16comm
                  the same under `--precision bf16` (autocast), where the CPU has bf16 arithmetic

With --shards, it first prints how unequal the two ranks' real batches are (`oar train`'s stream, epoch 0): the
mean over steps of the larger rank's objects + edges/8, a rough cost, against the mean of the two; and the
seconds the stream takes for that epoch, without the model, in one process and on each rank of two.

Reading it: pair-half / alone-half is what sharing the machine costs; ddp-half - ddp-nosync is the communication
DDP does not hide behind backward; ddp-half against alone-full is the lever itself. Figures: docs/performance.md.
"""
from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import time
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path

from _common import PAPER_BATCH, paper_batch


@dataclass(frozen=True)
class Setting:
    procs: int = 1
    share: int = 1             # each process computes batch / share sub-graphs
    ddp: bool = False          # wrapped in DistributedDataParallel
    no_sync: bool = False      # ... and stepped under its no_sync() (no all-reduce)
    hook: str = ""             # a DDP communication hook of torch's default_hooks (fp16_compress_hook)
    precision: str = "fp32"    # `oar train --precision`
    collective: bool = False   # no model: one all_reduce of the parameters' size per step


SETTINGS = {
    "alone-full": Setting(),
    "alone-half": Setting(share=2),
    "pair-half": Setting(2, 2),
    "ddp-half": Setting(2, 2, ddp=True),
    "ddp-nosync": Setting(2, 2, ddp=True, no_sync=True),
    "ddp-fp16comm": Setting(2, 2, ddp=True, hook="fp16_compress_hook"),
    "allreduce": Setting(2, 2, collective=True),
    "alone-full-bf16": Setting(precision="bf16"),
    "ddp-half-bf16": Setting(2, 2, ddp=True, precision="bf16"),
    "ddp-bf16-fp16comm": Setting(2, 2, ddp=True, hook="fp16_compress_hook", precision="bf16"),
}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def child(args) -> None:
    """One rank: its median step in seconds, as one JSON line on stdout."""
    import torch
    import torch.distributed as dist

    from oar_model import ModelConfig, build_model
    from pipelines.train import train_step

    torch.set_num_threads(1)
    s, rank = SETTINGS[args.setting], args.rank
    if s.procs > 1:
        dist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{args.port}", rank=rank, world_size=s.procs)
    torch.manual_seed(0)
    cfg = ModelConfig()
    model = build_model(cfg).train()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4, weight_decay=1e-4, fused=True)
    batch = paper_batch(n_graphs=args.batch // s.share, seed=rank)
    if s.collective:  # the bare collective, of the size DDP reduces every step
        flat = torch.randn(sum(p.numel() for p in model.parameters()))

        def step():
            dist.all_reduce(flat)
    else:
        net = torch.nn.parallel.DistributedDataParallel(model) if s.ddp else model
        if s.hook:
            from torch.distributed.algorithms.ddp_comm_hooks import default_hooks
            net.register_comm_hook(None, getattr(default_hooks, s.hook))

        def step():
            with net.no_sync() if s.no_sync else nullcontext():
                train_step(net, batch, cfg, opt, s.precision)
    for _ in range(3):
        step()
    if s.procs > 1:
        dist.barrier()  # both ranks time the same stretch of wall time
    ts = []
    for _ in range(args.steps):
        t = time.perf_counter()
        step()
        ts.append(time.perf_counter() - t)
    if s.procs > 1:
        dist.barrier()
        dist.destroy_process_group()
    print(json.dumps({"rank": rank, "median": statistics.median(ts)}))


def imbalance(shards: str, batch: int) -> str:
    """The two ranks' batches of the train split as `oar train` streams them (seed 0, epoch 0): how much the
    larger one costs over the mean, by objects + edges / 8 (a rough weight: most work is per object); and what
    the stream itself costs, an epoch of batches read and collated without the model, one process against a rank
    of two (each rank reads every shard: the epoch's entries are dealt to the ranks in turn)."""
    from oar_data.stream import StreamConfig, SubgraphStream

    def epoch(rank: int, world: int) -> tuple[list[float], float]:
        stream = SubgraphStream(StreamConfig(shards, "train", batch // world, 0, True, 0, rank, world))
        stream.set_epoch(0)
        t = time.perf_counter()
        batches = list(stream)
        seconds = time.perf_counter() - t
        return [len(b["obj_batch"]) + b["edge_index"].shape[1] / 8 for b in batches], seconds

    epoch(0, 1)  # warm: the first read of a shard also verifies its checksum
    (c0, s0), (c1, s1), (_, alone) = epoch(0, 2), epoch(1, 2), epoch(0, 1)
    pairs = list(zip(c0, c1))
    worst = statistics.fmean(max(a, b) for a, b in pairs)
    mean = statistics.fmean((a + b) / 2 for a, b in pairs)
    return (f"{shards}: {len(pairs)} steps per rank; the larger rank's batch costs {worst / mean:.3f}x their mean; "
            f"the stream's epoch: {alone:.2f} s in one process, {s0:.2f} / {s1:.2f} s on ranks 0 / 1 "
            f"({alone / len(pairs) * 1e3:.1f} / {max(s0, s1) / len(pairs) * 1e3:.1f} ms per step)")


def run_setting(name: str, args) -> float:
    """The setting's step: the slower rank's median (a step ends when both ranks have ended it)."""
    procs = SETTINGS[name].procs
    port = _free_port()
    env = dict(os.environ, OMP_NUM_THREADS="1", OMP_WAIT_POLICY="PASSIVE")
    cmd = [sys.executable, __file__, "child", "--setting", name, "--steps", str(args.steps), "--batch",
           str(args.batch), "--port", str(port)]
    kids = [subprocess.Popen([*cmd, "--rank", str(r)], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True) for r in range(procs)]
    outs = []
    for kid in kids:
        out, err = kid.communicate()
        if kid.returncode != 0:
            raise RuntimeError(f"{name}: a rank exited {kid.returncode}\n{err[-2000:]}")
        outs.append(json.loads(out.strip().splitlines()[-1]))
    return max(o["median"] for o in outs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], formatter_class=argparse.RawTextHelpFormatter)
    sub = ap.add_subparsers(dest="what")
    c = sub.add_parser("child")
    c.add_argument("--setting", required=True, choices=SETTINGS)
    c.add_argument("--rank", type=int, required=True)
    c.add_argument("--port", type=int, required=True)
    for p in (ap, c):
        p.add_argument("--steps", type=int, default=30)
        p.add_argument("--batch", type=int, default=PAPER_BATCH, help="sub-graphs per step in all (each rank: half)")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--settings", default=",".join(SETTINGS))
    ap.add_argument("--shards", help="a shard folder: also measure how unequal the ranks' real batches are")
    args = ap.parse_args()
    if args.what == "child":
        return child(args)
    if args.batch % 2:
        sys.exit(f"--batch {args.batch}: expected an even number (each of two ranks takes half)")
    names = args.settings.split(",")
    unknown = sorted(set(names) - set(SETTINGS))
    if unknown:
        sys.exit(f"--settings: unknown {', '.join(unknown)}; expected some of {', '.join(SETTINGS)}")
    if args.shards:
        print(imbalance(args.shards, args.batch))
    ms = {n: [] for n in names}
    print(f"{Path(__file__).name}: batch {args.batch} (halves of {args.batch // 2}), {args.steps} timed steps, "
          f"{args.rounds} alternating rounds, 1 thread per process; load average {os.getloadavg()[0]:.2f}")
    for r in range(args.rounds):  # alternating, so every setting sees the same drift of the machine
        for n in names:
            ms[n].append(run_setting(n, args) * 1e3)
        print(f"round {r + 1}: " + ", ".join(f"{n} {ms[n][-1]:.1f} ms" for n in names), flush=True)
    med = {n: statistics.median(v) for n, v in ms.items()}
    print(f"{'setting':>17} {'ms/step':>8} {'sub-graphs/s':>13}")
    for n in names:
        s = SETTINGS[n]
        rate = "" if s.collective else f"{s.procs * args.batch // s.share / med[n] * 1e3:13.1f}"
        print(f"{n:>17} {med[n]:8.1f} {rate}")
    if {"alone-half", "pair-half"} <= med.keys():
        print(f"sharing the machine: pair-half / alone-half = {med['pair-half'] / med['alone-half']:.2f}x")
    if {"ddp-half", "ddp-nosync"} <= med.keys():
        print(f"communication not hidden: ddp-half - ddp-nosync = {med['ddp-half'] - med['ddp-nosync']:.1f} ms")
    for n in names:
        if n.startswith("ddp") and "alone-full" in med:
            print(f"the lever: {n} / alone-full = {med[n] / med['alone-full']:.2f}x per step")


if __name__ == "__main__":
    main()
