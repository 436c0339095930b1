"""The pretrainings of a plan, each its own step before the trainings: one `oar pretrain` per PretrainSpec (the
benchmark, the encoder's fields and the pretraining options), shared by every run that starts from it.

    WORK/pretrain/<hash8>/       the `oar pretrain` run folder (encoder.pt, last.pt, log.jsonl, curves.png)
    WORK/pretrain/<hash8>.json   its record, written when it has finished: options, objects, probe, seconds

A pretraining is finished when its record holds its hash and its encoder.pt is there; a killed one resumes from its
last.pt at the next epoch boundary (`oar pretrain --resume`, the uninterrupted result), and one killed during its
first epoch starts anew. The runs that start from it copy its record into their metrics files (train.pretrain), so
the report and a published work folder know its time without this folder."""
from __future__ import annotations

import time
from pathlib import Path

from oar_data.atomic import make_dirs, write_json
from oar_data.errors import JSONFormatError
from oar_data.jsonio import load_json
from oar_data.layout import ENCODER_FILE, PRETRAIN_DIR, SHARDS_DIR
from pipelines.experiment.estimates import announce, fmt_duration
from pipelines.experiment.runs import PretrainSpec, RunSpec
from pipelines.experiment.work import json_safe

# A record's keys (and what the runs' metrics files keep of it: all but run_dir).
RECORD = {"key": str, "hash": str, "options": dict, "objects": int, "probe_acc": list, "epoch_seconds": float,
          "wall_s": float, "resumed": bool, "threads": int, "run_dir": str}


def pretrain_dir(work: Path, p: PretrainSpec) -> Path:
    return work / PRETRAIN_DIR / p.hash[:8]


def record_path(work: Path, p: PretrainSpec) -> Path:
    return work / PRETRAIN_DIR / f"{p.hash[:8]}.json"


def finished(work: Path, p: PretrainSpec) -> dict | None:
    """The record of ``p`` when it has finished in ``work`` (its hash, and its encoder.pt there), else None."""
    path = record_path(work, p)
    if not path.exists() or not (pretrain_dir(work, p) / ENCODER_FILE).is_file():
        return None
    rec = load_json(path)
    for key, kind in RECORD.items():
        value = rec.get(key) if isinstance(rec, dict) else None
        if not isinstance(value, kind) or (kind is not bool and isinstance(value, bool)):
            raise JSONFormatError(path, key, f"a {kind.__name__} (the record of a pretraining written by `oar "
                                  "experiment`; delete it to pretrain again)")
    return rec if rec["hash"] == p.hash else None


def pretrain(work: Path, p: PretrainSpec, threads: int, progress: bool) -> dict:
    """Run ``p`` (resuming it from its last.pt when there is one) unless it has finished; returns its record.
    wall_s: this sitting's seconds; epoch_seconds: the steps of every epoch, across sittings."""
    from oar_model import ModelConfig
    from pipelines.pretrain import PretrainConfig
    from pipelines.pretrain import run as run_pretrain
    from pipelines.training.run_folder import prepare_run_folder

    done = finished(work, p)
    if done is not None:
        return done
    t0 = time.perf_counter()
    out = pretrain_dir(work, p)
    make_dirs([out.parent, out])  # checked (WORK is held): neither made nor cleared through a link
    resume = prepare_run_folder(out)
    res = run_pretrain(PretrainConfig(shards=str(work / SHARDS_DIR), out=str(out), resume=resume, threads=threads,
                                      progress=progress, **p.options), ModelConfig(**p.model))
    rec = {"key": p.key, "hash": p.hash, "options": p.options, "objects": res["objects"],
           "probe_acc": res["probe_acc"], "epoch_seconds": float(sum(r.get("seconds", 0.0) for r in res["history"])),
           "wall_s": time.perf_counter() - t0, "resumed": resume, "threads": threads,
           "run_dir": str(out.relative_to(work))}
    write_json(record_path(work, p), json_safe(rec))
    return rec


def pretrain_all(work: Path, specs: list[RunSpec], threads: int, progress: bool) -> None:
    """Each pretraining the runs of ``specs`` start from, once, one after another in this process with ``threads``
    torch threads, before any of those runs trains."""
    unique = list({s.pretrain.hash: s.pretrain for s in specs if s.pretrain is not None}.values())
    for k, p in enumerate(unique, 1):
        if finished(work, p) is not None:
            announce(f"skipped pretraining {p.key}: finished ({record_path(work, p).relative_to(work)})")
            continue
        announce(f"pretraining {k} of {len(unique)}: {p.key} ({p.options['epochs']} epochs of `oar pretrain`, "
                 f"mask ratio {p.options['mask_ratio']}, seed {p.options['seed']}), shared by "
                 f"{', '.join(s.key for s in specs if s.pretrain == p)}")
        rec = pretrain(work, p, threads, progress)
        announce(f"finished pretraining {p.key} in {fmt_duration(rec['wall_s'])} ({rec['objects']} train objects)")


def init_for(work: Path, spec: RunSpec) -> str:
    """``oar train --init`` of ``spec``: its pretraining's encoder.pt ("" for a run from random weights). The
    pretraining must have finished (pretrain_all runs it first)."""
    if spec.pretrain is None:
        return ""
    if finished(work, spec.pretrain) is None:
        raise ValueError(f"{record_path(work, spec.pretrain)}: missing or of another pretraining; {spec.key} starts "
                         f"from the finished pretraining {spec.pretrain.key} (oar experiment runs it first)")
    return str(pretrain_dir(work, spec.pretrain) / ENCODER_FILE)


def pretraining_entry(work: Path, spec: RunSpec) -> dict:
    """{"pretrain": the record of the pretraining ``spec`` starts from}, or {} for a run from random weights: what
    the run's metrics file keeps of it."""
    if spec.pretrain is None:
        return {}
    rec = finished(work, spec.pretrain)
    return {"pretrain": {k: rec[k] for k in RECORD if k != "run_dir"}}
