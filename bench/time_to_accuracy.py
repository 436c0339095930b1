"""Time to accuracy: how soon each `oar train` setting reaches the reference setting's final validation quality.

    python bench/time_to_accuracy.py --work WORK [--shards SHARDS] [--settings ref,bf16,...] [--seeds 0,1,2]
    python bench/time_to_accuracy.py --work WORK --quick --shards TINY     (a check of the script, not a figure)

Without --shards it makes the small benchmark in WORK/benchmark and WORK/shards with the commands the experiment
plan's small scale uses (`oar make-samples ... --no-rule-labels`, then `oar preprocess`). Every (setting, seed) is
one `oar train` command in a fresh process (`torchrun --nproc_per_node 2` for the two-process setting), with the
common options of COMMON and then the setting's own (a later option wins). Each finished run leaves
WORK/runs/SETTING/seedK/result.json (its validation curve) and is skipped by a rerun; an interrupted one resumes
with `oar train --resume`.

Per validation epoch a result holds the optimiser steps and the training time so far: the sum of log.jsonl's epoch
"seconds" (the training loop of rank 0; validation and checkpoints are the same work for every setting and are not
counted, so a figure is the time training takes). The targets are the reference setting's final SGCls mR@50 and
PredCls R@50, mean over its seeds; a setting's time to a target is when the mean of its seeds' curves first
reaches it, and how many seeds reach it on their own (at an epoch's end: the resolution is one epoch).
WORK/report.json, WORK/report.md (the table printed at the end) and WORK/quality_vs_time.png (the mean curve per
setting) are rewritten from the results on every call.
On generated data; the figures say nothing of the real dataset's accuracy.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from _common import EPOCH_SUBGRAPHS

from oar_data.layout import MANIFEST, RSCAN_DIR, SSG_DIR

ROOT = Path(__file__).resolve().parents[1]
METRICS = ("sgcls_mR@50", "predcls_R@50")
# The small scale of experiments/paper.toml (4 epochs, lr 1e-3, a 0.5-epoch warm-up), one torch thread (what `oar
# train` picks on a 2-core machine); every setting starts from these.
# --no-artefacts: the published figures were measured before --artefacts became the default
COMMON = ("--epochs", "4", "--lr", "1e-3", "--warmup-epochs", "0.5", "--threads", "1", "--no-artefacts")
QUICK_COMMON = ("--epochs", "2", "--lr", "1e-3", "--warmup-epochs", "0.5", "--threads", "1", "--no-artefacts")
BENCHMARK = ("--scans", "320", "--seed", "2", "--density", "0.05", "--no-rule-labels")
RESULT = "result.json"


@dataclass(frozen=True)
class Setting:
    args: tuple[str, ...] = ()
    procs: int = 1  # > 1: torchrun --standalone --nproc_per_node PROCS (gloo), each process with --threads 1
    note: str = ""


def _batch(n: int, rule: str, *more: str) -> Setting:
    return Setting(("--batch-size", str(n), "--lr-scaling", rule, *more), note=f"batch {n}, lr scaled {rule}")


SETTINGS = {
    "ref": Setting(note="fp32, batch 8, 1 thread: the reference"),
    "bf16": Setting(("--precision", "bf16"), note="bf16 autocast forward"),
    "threads2": Setting(("--threads", "2"), note="one process, 2 threads"),
    "ddp2": Setting(("--batch-size", "4"), procs=2, note="two 1-thread processes, 4 sub-graphs each (global 8)"),
    # bench/ddp.py: DDP's steps in bf16 take 0.90x bf16's alone; whether real epochs follow is this setting's question
    "ddp2-bf16": Setting(("--batch-size", "4", "--precision", "bf16"), procs=2, note="ddp2 in bf16"),
    **{f"b{n}-{rule}": _batch(n, rule) for n in (16, 32, 64) for rule in ("linear", "sqrt")},
    # the reference's warm-up in steps (0.5 epoch of ~127 batches of 8) kept at batch 32, instead of 0.5 epoch
    "b32-linear-warm63": _batch(32, "linear", "--warmup-epochs", "0", "--warmup-steps", "63"),
    "b32-sqrt-bf16": _batch(32, "sqrt", "--precision", "bf16"),
    "bf16-threads2": Setting(("--precision", "bf16", "--threads", "2"), note="bf16 and 2 threads"),
    "b16-linear-bf16": _batch(16, "linear", "--precision", "bf16"),
    # shorter schedules: the cosine decay ends sooner, so a run may reach the targets in fewer epochs
    "bf16-3ep": Setting(("--precision", "bf16", "--epochs", "3"), note="bf16, 3 epochs"),
    "bf16-3ep-lr2e-3": Setting(("--precision", "bf16", "--epochs", "3", "--lr", "2e-3"),
                               note="bf16, 3 epochs, lr 2e-3"),
    "bf16-2ep-lr2e-3": Setting(("--precision", "bf16", "--epochs", "2", "--lr", "2e-3"),
                               note="bf16, 2 epochs, lr 2e-3"),
}
DEFAULT = ("ref", "bf16", "threads2", "ddp2", "b16-linear", "b16-sqrt", "b32-linear", "b32-sqrt", "b64-linear",
           "b64-sqrt", "b32-linear-warm63")
QUICK = ("ref", "b16-linear")


def say(text: str) -> None:
    print(text, flush=True)


# ------------------------------------------------------------------------------------------------ the data
def make_benchmark(work: Path) -> Path:
    """WORK/shards of the small benchmark, made once: WORK/benchmark.json marks both steps done. Without it both
    are made anew (an interrupted preprocessing may hold another benchmark's shards)."""
    import shutil

    from oar_data.atomic import write_text

    bench, shards, stamp = work / "benchmark", work / "shards", work / "benchmark.json"
    if stamp.is_file() and json.loads(stamp.read_text()) == list(BENCHMARK) and (shards / MANIFEST).is_file():
        return shards
    oar = [sys.executable, str(ROOT / "cli.py")]
    say(f"generating the benchmark: oar make-samples {bench} {' '.join(BENCHMARK)}")
    _check_call([*oar, "make-samples", str(bench), *BENCHMARK, "--overwrite"])
    if shards.exists():
        shutil.rmtree(shards)
    say(f"preprocessing into {shards}")
    _check_call([*oar, "preprocess", "--rscan", str(bench / RSCAN_DIR), "--ssg", str(bench / SSG_DIR),
                 "--out", str(shards)])
    write_text(stamp, json.dumps(list(BENCHMARK)))
    return shards


def _check_call(cmd: list[str]) -> None:
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, env=_env())
    if res.returncode != 0:
        sys.exit(f"{' '.join(cmd[:4])} ...: exit {res.returncode}\n{res.stderr[-3000:]}")


def _env() -> dict:
    # TQDM_DISABLE: no progress bars in the captured output; PYTHONPATH: torchrun runs cli.py as a script
    return dict(os.environ, TQDM_DISABLE="1", PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT),
                                                                                       os.environ.get("PYTHONPATH")])))


def shards_identity(shards: Path) -> dict:
    """The shards' config hash and content digest (a kept result must be of the same data), and their train size."""
    from oar_data.manifest import data_digest, read_manifest
    from oar_data.stream import ShardSet

    m = read_manifest(shards)
    return {"config_hash": m["config_hash"], "digest": data_digest(m), "train": len(ShardSet(shards, "train"))}


# ------------------------------------------------------------------------------------------------ one run
def train_options(setting: Setting, common: tuple[str, ...], seed: int, pin: bool = True) -> list[str]:
    """The `oar train` options of one (setting, seed) but --shards and --out. A setting that names no precision is
    pinned to fp32 (``pin``), the reference's, since `oar train`'s default (auto) differs between machines."""
    pinned = ("--precision", "fp32") if pin and "--precision" not in setting.args else ()
    return ["--seed", str(seed), *common, *pinned, *setting.args]


def train_command(setting: Setting, common: tuple[str, ...], shards: Path, out: Path, seed: int) -> list[str]:
    """The `oar train` command line of one (setting, seed)."""
    args = ["train", "--shards", str(shards), "--out", str(out), *train_options(setting, common, seed)]
    if setting.procs == 1:
        return [sys.executable, str(ROOT / "cli.py"), *args]
    return [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={setting.procs}",
            str(ROOT / "cli.py"), *args]


def curve(log_path: Path) -> list[dict]:
    """Per validation epoch of log.jsonl: epoch (1-based), optimiser steps and training seconds so far, METRICS."""
    steps, seconds, out = 0, 0.0, []
    for line in log_path.read_text().splitlines():
        rec = json.loads(line)
        if rec["kind"] == "step":
            steps = rec["step"]
        elif rec["kind"] in ("epoch", "val"):
            seconds += rec["seconds"]
            if rec["kind"] == "val":
                out.append({"epoch": rec["epoch"] + 1, "steps": steps, "train_s": seconds,
                            **{m: rec[m] for m in METRICS}})
    return out


def run_one(name: str, setting: Setting, common: tuple[str, ...], shards: Path, ident: dict, folder: Path,
            seed: int) -> tuple[dict, bool]:
    """The result of one (setting, seed), and whether it was trained now: kept from folder/result.json when that is
    this run's, else trained (resumed where an earlier call left a checkpoint)."""
    from oar_data.atomic import dumps, write_text
    from oar_data.layout import LOG
    from pipelines.training.run_folder import prepare_run_folder

    want = {"setting": name, "procs": setting.procs, "options": train_options(setting, common, seed), "seed": seed,
            "shards": ident}
    result_path, out = folder / RESULT, folder / "run"
    if result_path.is_file():
        kept = json.loads(result_path.read_text())
        if kept.get("options") == train_options(setting, common, seed, pin=False):
            kept["options"] = want["options"]  # kept from before the pin, when the default was fp32: the same run
        differ = [f"{k} {kept.get(k)!r} (now {v!r})" for k, v in want.items() if kept.get(k) != v]
        if differ:
            sys.exit(f"{result_path}: a result of another command or other shards: {'; '.join(differ)}; expected "
                     "this call's (move the folder away, or use another --work)")
        return kept, False
    out.mkdir(parents=True, exist_ok=True)
    resume = prepare_run_folder(out)
    cmd = train_command(setting, common, shards, out, seed) + (["--resume"] if resume else [])
    say(f"  {name} seed {seed}: {'resuming' if resume else 'training'}")
    t0 = time.perf_counter()
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, env=_env())
    process_s = time.perf_counter() - t0
    if res.returncode != 0 and "the run diverged" not in res.stderr:
        sys.exit(f"{name} seed {seed}: `oar train` exit {res.returncode}\n{res.stderr[-3000:]}")
    result = want | {"status": "done" if res.returncode == 0 else "diverged", "process_s": process_s,
                     "resumed": resume, "curve": curve(out / LOG) if (out / LOG).is_file() else []}
    write_text(result_path, dumps(result, result_path, indent=1) + "\n")
    return result, True


# ------------------------------------------------------------------------------------------------ the report
def _mean_std(values: list[float]) -> dict | None:
    if not values:
        return None
    return {"mean": statistics.mean(values), "std": statistics.stdev(values) if len(values) > 1 else None,
            "n": len(values)}


def first_reaching(points: list[dict], metric: str, target: float) -> dict | None:
    """The first point of a curve whose ``metric`` is >= ``target``, as {epoch, steps, train_s}, or None."""
    for p in points:
        if p[metric] >= target:
            return {"epoch": p["epoch"], "steps": p["steps"], "train_s": p["train_s"]}
    return None


def mean_curve(runs: list[dict]) -> list[dict]:
    """The finished runs' curves averaged epoch by epoch (steps, training seconds, METRICS), as long as the
    shortest; [] without a finished run."""
    curves = [r["curve"] for r in runs if r["status"] == "done" and r["curve"]]
    n = min((len(c) for c in curves), default=0)
    return [{"epoch": curves[0][i]["epoch"], **{k: statistics.mean(c[i][k] for c in curves)
                                                for k in ("steps", "train_s", *METRICS)}} for i in range(n)]


def report(results: dict[str, list[dict]], reference: str, n_train: int) -> dict:
    """Targets from ``reference``'s finished seeds; per setting the final values, the time to each target, the
    process time of a run (fresh runs: start-up, validation and checkpoints included) and the projected minutes of
    a 100-epoch run of EPOCH_SUBGRAPHS train sub-graphs (``n_train``: the shards').

    The time to a target is given twice: where the mean curve over the seeds first reaches it (defined for the
    reference: its mean reaches its own final mean at the latest at its end; ``share_of_reference`` compares
    these), and per seed (a seed of the reference below the mean may never reach it)."""
    finals = {name: [r["curve"][-1] for r in runs if r["status"] == "done" and r["curve"]]
              for name, runs in results.items()}
    if not finals.get(reference):
        sys.exit(f"reference setting {reference!r}: no finished run to take the targets from")
    targets = {m: statistics.mean(f[m] for f in finals[reference]) for m in METRICS}
    out = {"reference": reference, "targets": targets, "settings": {}}
    for name, runs in results.items():
        row = {"seeds": [r["seed"] for r in runs], "diverged": [r["seed"] for r in runs if r["status"] != "done"],
               "final": {m: _mean_std([f[m] for f in finals[name]]) for m in METRICS},
               "epoch_train_s": _mean_std([r["curve"][-1]["train_s"] / r["curve"][-1]["epoch"]
                                           for r in runs if r["curve"]]),
               "process_s": _mean_std([r["process_s"] for r in runs if r["status"] == "done" and not r["resumed"]]),
               "to_target": {}}
        epoch = row["epoch_train_s"]
        row["full_scale_min"] = epoch["mean"] * EPOCH_SUBGRAPHS / n_train * 100 / 60 if epoch else None
        for m in METRICS:
            per_seed = [{"seed": r["seed"], **(first_reaching(r["curve"], m, targets[m]) or {})} for r in runs]
            reached = [p for p in per_seed if "steps" in p]
            row["to_target"][m] = {"mean_curve": first_reaching(mean_curve(runs), m, targets[m]),
                                   "reached": len(reached), "of": len(runs), "per_seed": per_seed,
                                   "train_s": _mean_std([p["train_s"] for p in reached]),
                                   "steps": _mean_std([p["steps"] for p in reached])}
        out["settings"][name] = row
    ref = out["settings"][reference]["to_target"]
    for row in out["settings"].values():
        for m in METRICS:
            got = row["to_target"][m]
            # against the reference's time to its own final mean: the "<= 50 %" goal
            got["share_of_reference"] = got["mean_curve"]["train_s"] / ref[m]["mean_curve"]["train_s"] \
                if got["mean_curve"] and ref[m]["mean_curve"] else None
    return out


def _fmt(s: dict | None, digits: int = 1) -> str:
    if s is None:
        return "–"
    return f"{s['mean']:.{digits}f}" + (f" ± {s['std']:.{digits}f}" if s["std"] is not None else "")


def markdown(rep: dict) -> str:
    t = rep["targets"]
    lines = [f"targets (final mean of {rep['reference']}): SGCls mR@50 {t['sgcls_mR@50']:.2f}, "
             f"PredCls R@50 {t['predcls_R@50']:.2f}; time = training seconds (validation excluded), where the mean "
             "curve of the seeds first reaches a target, and how many seeds reach it; run s: a "
             f"whole `oar train` process; 100 ep min: 100 epochs of {EPOCH_SUBGRAPHS} sub-graphs projected", "",
             "| setting | epoch s | run s | 100 ep min | final SGCls mR@50 | final PredCls R@50 "
             "| to SGCls target: s / steps (share; seeds) | to PredCls target: s / steps (share; seeds) |",
             "|---|---|---|---|---|---|---|---|"]
    for name, row in rep["settings"].items():
        full = f"{row['full_scale_min']:.0f}" if row["full_scale_min"] is not None else "–"
        cells = [name, _fmt(row["epoch_train_s"]), _fmt(row["process_s"], 0), full,
                 _fmt(row["final"]["sgcls_mR@50"], 2),
                 _fmt(row["final"]["predcls_R@50"], 2)]
        for m in METRICS:
            g = row["to_target"][m]
            at = g["mean_curve"]
            when = f"{at['train_s']:.1f} / {at['steps']:.0f} ({g['share_of_reference']:.0%}; " if at else "– ("
            cells.append(f"{when}{g['reached']}/{g['of']})")
        lines.append("| " + " | ".join(cells) + " |")
        if row["diverged"]:
            lines.append(f"|   diverged: seeds {row['diverged']} | | | | | | | |")
    return "\n".join(lines) + "\n"


def plot(results: dict[str, list[dict]], rep: dict, png: Path) -> None:
    """Validation quality against training seconds: per setting the mean over its seeds at each epoch."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from oar_data.atomic import atomic_path

    fig, axes = plt.subplots(1, len(METRICS), figsize=(12, 4.5))
    for ax, m in zip(axes, METRICS):
        for name, runs in results.items():
            points = mean_curve(runs)
            if points:
                ax.plot([p["train_s"] for p in points], [p[m] for p in points], marker="o", label=name)
        ax.axhline(rep["targets"][m], color="grey", ls="--", lw=0.8, label=f"target ({rep['reference']})")
        ax.set_xlabel("training seconds")
        ax.set_ylabel(f"validation {m} (%)")
    axes[0].legend(fontsize=7)
    fig.suptitle("time to accuracy (generated data)")
    fig.tight_layout()
    try:
        with atomic_path(png) as tmp:
            fig.savefig(tmp, dpi=100, format="png")
    finally:
        plt.close(fig)


def progress_line(done: int, total: int, name: str, r: dict, spent: list[float]) -> str:
    """One finished (setting, seed): its last validation, and the time left at the mean of the runs of this call."""
    last = r["curve"][-1] if r["curve"] else None
    text = f"[{done}/{total}] {name} seed {r['seed']}: {r['status']}"
    if last:
        text += (f", {last['steps']} steps, {last['train_s']:.1f} s training, SGCls mR@50 {last['sgcls_mR@50']:.2f}, "
                 f"PredCls R@50 {last['predcls_R@50']:.2f}")
    if spent and done < total:
        text += f"; about {statistics.mean(spent) * (total - done) / 60:.0f} min left"
    return text


# ------------------------------------------------------------------------------------------------ main
def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--work", required=True, type=Path, help="Work folder: runs, results, report (resumable).")
    ap.add_argument("--shards", type=Path, help="Shard folder (default: the small benchmark, made in WORK).")
    ap.add_argument("--settings", help=f"Comma-separated names of {sorted(SETTINGS)} (default: {','.join(DEFAULT)}).")
    ap.add_argument("--seeds", default=None, help="Comma-separated seeds (default 0,1,2; --quick: 0).")
    ap.add_argument("--reference", default="ref", help="The setting whose final mean values are the targets.")
    ap.add_argument("--quick", action="store_true",
                    help=f"Settings {','.join(QUICK)}, seed 0, {' '.join(QUICK_COMMON)}: checks the script.")
    args = ap.parse_args(argv)
    names = args.settings.split(",") if args.settings else list(QUICK if args.quick else DEFAULT)
    unknown = [n for n in names if n not in SETTINGS]
    if unknown or args.reference not in names:
        sys.exit(f"--settings {','.join(names)}: unknown {unknown}; expected names of {sorted(SETTINGS)} that "
                 f"include the reference {args.reference!r}")
    seeds = [int(s) for s in (args.seeds or ("0" if args.quick else "0,1,2")).split(",")]
    common = QUICK_COMMON if args.quick else COMMON
    from oar_data.folders import owned_folder

    with owned_folder(args.work, "bench/time_to_accuracy.py"):
        shards = args.shards or make_benchmark(args.work)
        ident = shards_identity(shards)
        results: dict[str, list[dict]] = {}
        total, done, spent = len(names) * len(seeds), 0, []
        for name in names:
            for seed in seeds:
                folder = args.work / "runs" / name / f"seed{seed}"
                r, trained = run_one(name, SETTINGS[name], common, shards, ident, folder, seed)
                results.setdefault(name, []).append(r)
                done += 1
                if trained:
                    spent.append(r["process_s"])
                say(progress_line(done, total, name, r, spent))
        rep = report(results, args.reference, ident["train"])
        from oar_data.atomic import dumps, write_text

        write_text(args.work / "report.json", dumps(rep, args.work / "report.json", indent=1) + "\n")
        text = markdown(rep)
        write_text(args.work / "report.md", text)
        plot(results, rep, args.work / "quality_vs_time.png")
    say(text + f"report.json, report.md and quality_vs_time.png in {args.work}")
    return rep


if __name__ == "__main__":
    main()
