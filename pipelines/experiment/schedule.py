"""Running the runs: one run trained (resumed from its last.pt when there is one) and evaluated into its metrics
file, and the runs of a plan one after another or side by side on the workers of a backend (backend.py)."""
from __future__ import annotations

import json
import time
from pathlib import Path

from oar_data.atomic import check_file_targets, check_target, held, make_dirs, write_text
from oar_data.layout import BEST, SHARDS_DIR
from pipelines.experiment.config import ExperimentConfig
from pipelines.experiment.estimates import Progress, announce, fmt_duration, predicted_seconds
from pipelines.experiment.plan import ExperimentPlan
from pipelines.experiment.pretraining import init_for, pretrain_all, pretraining_entry
from pipelines.experiment.runs import RunSpec
from pipelines.experiment.work import FORMAT, metrics_path, read_metrics, run_dir

CONVERGED_WITHIN = 0.3  # SGCls mR@50 points: the medium scale's convergence rule


def last_quarter_gain(curve: list) -> float | None:
    """How many points the best of the last quarter of a validation curve's epochs lies above its best before
    them (None for a curve of under 4 validated epochs): what the convergence rule reads."""
    values = [v for v in curve if v is not None]
    if len(values) < 4:
        return None
    cut = len(values) - len(values) // 4
    return max(values[cut:]) - max(values[:cut])


def converged(curve: list, within: float = CONVERGED_WITHIN) -> bool | None:
    """Whether validation SGCls mR@50 stopped improving: its last quarter's gain (``last_quarter_gain``) is under
    ``within`` points (None for a curve of under 4 epochs)."""
    gain = last_quarter_gain(curve)
    return None if gain is None else gain < within


def _training(work: Path, spec: RunSpec, threads: int, progress: bool) -> tuple[Path, dict]:
    """Train (resuming from last.pt when there is one): (run folder, the metrics record's "train" entry). spec.train
    leaves out the later fields at the values runs had before them (their hashes stay), so those come back first:
    an fp32 run is told fp32, not TrainConfig's machine-dependent default (auto)."""
    from oar_model import ModelConfig
    from pipelines.train import run as train
    from pipelines.training.checkpoint import load
    from pipelines.training.config import TrainConfig
    from pipelines.training.run_folder import migrated, prepare_run_folder

    t0 = time.perf_counter()
    out = run_dir(work, spec)
    resume = prepare_run_folder(out)
    options = migrated("train", spec.train) | {"init": init_for(work, spec)}
    train_cfg = TrainConfig(shards=str(work / SHARDS_DIR), out=str(out), resume=resume, threads=threads,
                            progress=progress, **options)
    trained = train(train_cfg, ModelConfig(**spec.model))
    curve = [r.get("sgcls_mR@50") for r in trained["history"]]
    return out, {"epochs": spec.train["epochs"], "steps": trained["steps"],
                 "best_epoch": load(out / BEST).get("best_epoch"), "best_sgcls_mR@50": trained["best_sgcls_mR@50"],
                 "val_sgcls_mR@50": curve, "converged": converged(curve),
                 "epoch_seconds": sum(r.get("seconds", 0.0) for r in trained["history"]),
                 "resumed": resume, "wall_s": time.perf_counter() - t0, "machine": machine(threads),
                 **pretraining_entry(work, spec)}


def machine(threads: int) -> dict:
    """What a training's float rounding depends on besides its config (it is bit-identical only where these
    match): torch's version, the CPU kernels torch dispatches to, and the intra-op thread count."""
    import torch

    return {"torch": torch.__version__, "cpu_capability": torch.backends.cpu.get_cpu_capability(),
            "threads": threads}


def _trained_source(work: Path, spec: RunSpec, threads: int, progress: bool) -> tuple[Path, dict, bool]:
    """An evaluation-only run's source: its run folder, the "train" entry of its metrics file (it has run), and
    whether the checkpoint is not the one those metrics were measured on.

    A folder restored from a publication holds the metrics but no checkpoint: the source is trained again. On the
    machine and code that made it, that is the same checkpoint; elsewhere float rounding (the CPU's kernels, a
    thread count) may lead training elsewhere. Then the "train" entry is the new training's, with the recorded
    best score beside it, and the caller measures the new checkpoint as trained too (``source_result``), so that
    the row compares one checkpoint with and without its evaluation option."""
    from pipelines.training.checkpoint import load

    row, digest_ = spec.source
    path = metrics_path(work, row, spec.seed)
    if not path.exists() or read_metrics(path)["config_hash"] != digest_:
        raise ValueError(f"{path}: missing or of another run; {spec.key} evaluates the finished run {row}/seed"
                         f"{spec.seed} (run the experiment with that row)")
    source = trained_spec(spec)
    out = run_dir(work, source)
    recorded = read_metrics(path).get("train", {})
    best = out / BEST
    if best.is_file() and load(best).get("best") == recorded.get("best_sgcls_mR@50"):
        return out, recorded | {"evaluates": source.key}, False
    if not best.is_file():
        announce(f"{spec.key}: training {source.key} again for its checkpoint (not in this work folder)")
    out, again = _training(work, source, threads, progress)  # or the end of an earlier such training
    if again["best_sgcls_mR@50"] == recorded.get("best_sgcls_mR@50"):
        return out, recorded | {"evaluates": source.key}, False
    was = recorded.get("machine")
    why = "another machine or code" if was is None else f"recorded on {was}, trained again on {again['machine']}"
    announce(f"{spec.key}: {source.key} trained again reached best validation SGCls mR@50 "
             f"{again['best_sgcls_mR@50']:.2f}, not the {recorded.get('best_sgcls_mR@50')} that {path.name} records "
             f"({why}); its checkpoint is measured as trained too")
    return out, again | {"evaluates": source.key, "recorded_best_sgcls_mR@50": recorded.get("best_sgcls_mR@50")}, True


def trained_spec(spec: RunSpec) -> RunSpec:
    """The run that trains the checkpoint ``spec`` evaluates: ``spec`` itself, or an evaluation-only run's source."""
    if not spec.source:
        return spec
    row, digest_ = spec.source
    return RunSpec(row, spec.seed, spec.model, spec.train, {}, {}, digest_, pretrain=spec.pretrain)


def execute(work: str, spec: RunSpec, threads: int, progress: bool) -> dict:
    """Train (resuming from last.pt when there is one; an evaluation-only run takes its source's checkpoint) and
    evaluate one run, then write its metrics file. Returns {"key", "seconds"}. Runs in this process, or on a
    backend's worker (backend.py).

    WORK is held throughout (oar_data.atomic.held), in a worker process too: the experiment that started the worker
    holds its lock, and the worker writes on its behalf, so it refuses a link under WORK exactly as the experiment
    does. The folders and the file the run writes are checked before it trains (a link there would otherwise be
    found only when the metrics are written, or never where train deletes a killed run's partial files)."""
    with held(work):
        check_target(run_dir(Path(work), trained_spec(spec)))
        check_file_targets([metrics_path(Path(work), spec.row, spec.seed)])
        return _execute(work, spec, threads, progress)


def _execute(work: str, spec: RunSpec, threads: int, progress: bool) -> dict:
    """``execute`` with WORK held and checked."""
    from pipelines.evaluate import FRAME_AVERAGE_SUFFIX, GEORULE_SUFFIX, EvaluateConfig
    from pipelines.evaluate import run as evaluate

    t0 = time.perf_counter()
    work_p = Path(work)
    shards = str(work_p / SHARDS_DIR)
    retrained = False
    if spec.source:
        out, trained, retrained = _trained_source(work_p, spec, threads, progress)
    else:
        out, trained = _training(work_p, spec, threads, progress)
    t1 = time.perf_counter()
    ev = spec.evaluate
    ckpt = str(out / BEST)
    fa = ev.get("frame_average", False)

    def measured(frame_average: bool) -> dict:
        return evaluate(EvaluateConfig(checkpoints=(ckpt,), shards=shards, split=ev["split"],
                                       frames=tuple(ev["frames"]), dense=ev["dense"], dense_step=ev["dense_step"],
                                       georule=ev["georule"], out=None, threads=threads, progress=progress,
                                       frame_average=frame_average))

    res = measured(fa)
    as_trained = measured(False)["checkpoints"][ckpt] if retrained else None
    ckpt += FRAME_AVERAGE_SUFFIX if fa else ""
    entry = res["checkpoints"][ckpt]
    rule = res["checkpoints"].get(ckpt + GEORULE_SUFFIX)
    switches = {k: spec.model[k] for k in ("encoder", "specialize", "oage", "shared_relation_gnn", "lambda_orth",
                                           "lambda_aux")}
    record = {"format": FORMAT, "row": spec.row, "seed": spec.seed, "config_hash": spec.hash, "config": spec.config,
              "split": res["split"], "n_subgraphs": res["n_subgraphs"], "frames": res["frames"],
              "dense_angles": res["dense_angles"], "model": entry["model"] | switches,
              "result": {k: entry[k] for k in ("frames", "delta", "dense") if k in entry},
              "georule": None if rule is None else {k: rule[k] for k in ("frames", "delta")},
              **({} if as_trained is None else
                 {"source_result": {k: as_trained[k] for k in ("frames", "delta", "dense") if k in as_trained}}),
              "train": trained,
              "evaluate": {"wall_s": time.perf_counter() - t1}, "run_dir": str(out.relative_to(work_p))}
    path = metrics_path(work_p, spec.row, spec.seed)
    make_dirs([path.parent.parent, path.parent])  # checked: no folder made through a link
    write_text(path, json.dumps(record, indent=1, allow_nan=False))
    return {"key": spec.key, "seconds": time.perf_counter() - t0}


def run_all(work: Path, todo: list[RunSpec], cfg: ExperimentConfig, plan: ExperimentPlan, counts: dict,
            progress: Progress, threads: int) -> None:
    """The runs of ``todo``: one after another in this process, or ``cfg.parallel`` at once on the workers of
    ``cfg.backend`` (longest first). A failing run stops the experiment after the runs already started have
    ended."""
    predicted = {s.key: predicted_seconds(plan, s, counts["train"], counts["validation"], threads) for s in todo}
    left = sum(predicted.values())
    todo = sorted(todo, key=lambda s: -predicted[s.key]) if cfg.parallel > 1 else todo

    def started(k: int, spec: RunSpec) -> None:
        announce(f"run {k} of {progress.total}: {spec.key} ({spec.train['epochs']} epochs, "
                 f"{spec.train.get('augment', 'none')} augmentation); about {fmt_duration(progress.left(left))} left")

    def ended(spec: RunSpec, seconds: float) -> None:
        nonlocal left
        left -= predicted[spec.key]
        progress.finished(predicted[spec.key], seconds)
        announce(f"finished {spec.key} in {fmt_duration(seconds)} ({progress.done} of {progress.total} done); "
                 f"about {fmt_duration(progress.left(left))} left")

    pretrain_all(work, todo, threads * cfg.parallel, cfg.progress)  # what the trainings start from, first
    # An evaluation-only run reads its source's checkpoint: all trainings first.
    parts = [[s for s in todo if not s.source], [s for s in todo if s.source]]
    if cfg.parallel == 1 and cfg.backend == "local":
        for spec in parts[0] + parts[1]:
            started(progress.done + 1, spec)
            ended(spec, execute(str(work), spec, threads, cfg.progress)["seconds"])
        return
    from pipelines.experiment.backend import workers

    with workers(cfg.backend, cfg.scheduler, cfg.parallel, work, threads if cfg.backend == "local" else cfg.threads,
                 execute) as submit:
        for part in parts:
            _run_part(part, cfg.parallel, submit, started, ended, progress)


def _run_part(todo: list[RunSpec], parallel: int, submit, started, ended, progress: Progress) -> None:
    """The runs of ``todo`` in order, at most ``parallel`` at once (``submit``: backend.workers'); after a failure
    no run starts, and the error is raised once the started runs have ended."""
    from concurrent.futures import FIRST_COMPLETED, wait

    queue = list(todo)
    failure = None
    running = {}
    k = progress.done
    while queue or running:
        while queue and len(running) < parallel and failure is None:
            spec = queue.pop(0)
            k += 1
            started(k, spec)
            running[submit(spec)] = spec
        if not running:
            break
        done, _ = wait(running, return_when=FIRST_COMPLETED)
        for fut in done:
            spec = running.pop(fut)
            try:
                ended(spec, fut.result()["seconds"])
            except Exception as e:  # noqa: BLE001  reported once the started runs have ended
                announce(f"{spec.key} failed: {e}")
                failure = failure or e
        if failure is not None:
            queue.clear()
    if failure is not None:
        raise failure
