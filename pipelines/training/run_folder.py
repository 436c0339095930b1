"""The run folder of `oar train` and `oar pretrain`: what it holds, what resuming it checks, how a run is identified,
and the one migration of the configs a run recorded.

A folder that holds a run is never overwritten; ``--resume`` continues only the same run (model, shards and training
options as saved in last.pt), so that the resumed result is the uninterrupted one (``check_run_folder``). last.pt is
``training_payload``, restored by ``restore``.

Recorded configs (a checkpoint's ``model_cfg`` and ``train_cfg``, an experiment's run hash) grew fields over time.
``MIGRATIONS`` lists them once, each with the value every run recorded before it had: ``migrated`` reads an old
record as today's, ``recorded`` writes a field only where it differs from that value, so that the identities and
hashes of the runs from before each field (published ones among them) stay what they were.
"""
from __future__ import annotations

import json
from pathlib import Path

from oar_data.atomic import temp_name, write_text
from oar_data.layout import BEST, CURVES, LAST, LOG, MANIFEST
from oar_data.registry import AUTO_PRECISION
from pipelines.training.checkpoint import check_compatible, load, load_weights

# What a run folder holds (its names in oar_data.layout). `oar train` refuses a folder with any of RUN_FILES unless
# --resume continues it.
CHECKPOINTS = (LAST, BEST)
RUN_FILES = (*CHECKPOINTS, LOG)
# What a run killed before its first last.pt can leave (the log's temporary name included): nothing to resume.
RUN_PARTIALS = (BEST, LOG, temp_name(Path(LOG)).name, CURVES)
# Options that do not change what a run computes: a resumed run may set them anew, and they are no part of a run's
# identity. Every other TrainConfig field (epochs included: the cosine schedule spans all epochs) must be the
# checkpoint's. init is a path: what a run started from is the file's digest, recorded as the checkpoint's "init".
FREE_ON_RESUME = ("shards", "out", "resume", "threads", "device", "progress", "init")

# The recorded configs' versions, oldest first: (version, the record, {field added: the value every run recorded
# before had}). A new field goes at the end with its old behaviour, never with its current default: TrainConfig's
# precision defaults to auto, yet a run from before the field computed in fp32. "checkpoint": keys of the checkpoint
# itself (an old one lacks shards_digest: its shards are compared by config hash only).
MIGRATIONS = (
    (1, "train", {"precision": "fp32"}),                      # --precision bf16
    (2, "model", {"dep_head": "plain"}),                      # --dep-head lifted
    (3, "train", {"init": "", "train_fraction": 1.0}),        # --init encoder.pt, --train-fraction
    (4, "checkpoint", {"shards_digest": None}),               # the shards' data digest
    (5, "train", {"lr_scaling": "none", "warmup_steps": 0}),  # --lr-scaling, --warmup-steps
    (6, "train", {"artefacts": False}),                       # --artefacts
    (7, "model", {"pair_prior": False}),                      # --pair-prior
)
VERSION = MIGRATIONS[-1][0]
LATER = {record: {k: v for _, r, fields in MIGRATIONS if r == record for k, v in fields.items()}
         for record in ("train", "model", "checkpoint")}


def migrated(record: str, values: dict) -> dict:
    """``values``, a recorded config of kind ``record`` ("train", "model", "checkpoint") of any version, with every
    field it lacks at the value it then had: the record as today's oar reads it."""
    return LATER[record] | values


def recorded(record: str, values: dict) -> dict:
    """``values`` without the later fields that hold the value runs had before them: what is written and hashed."""
    later = LATER[record]
    return {k: v for k, v in values.items() if not (k in later and v == later[k])}


def identity_configs(model_cfg: dict, train_cfg: dict) -> tuple[dict, dict]:
    """The model and training options that make a run what it is: as recorded, without the model's device and the
    options FREE_ON_RESUME (what an experiment's run hash and evaluate's seed groups are built from)."""
    model = {k: v for k, v in recorded("model", model_cfg).items() if k != "device"}
    return model, {k: v for k, v in recorded("train", train_cfg).items() if k not in FREE_ON_RESUME}


def identity_key(ck: dict, source="checkpoint") -> str:
    """What must be equal for two checkpoints to be seeds of one configuration: the model, every training option but
    those FREE_ON_RESUME and the seed (what the seeds vary over), the shards (config hash, data digest when recorded)
    and the encoder init by its file's sha256 (absent for scratch runs: their keys stay)."""
    model, train = identity_configs(ck["model_cfg"], ck.get("train_cfg", {}))
    train.pop("seed", None)
    digest = init_digest(ck, source)  # ``source`` names the file in its error
    init = {"init": digest} if digest else {}
    key = {"model": model, "train": train, "shards": ck.get("shards_config_hash"), **init}
    if migrated("checkpoint", ck)["shards_digest"] is not None:
        key["data"] = ck["shards_digest"]
    return json.dumps(key, sort_keys=True)


def training_payload(model, opt, sched, epoch: int, best: float, history: list, train_cfg: dict, model_cfg,
                     manifest: dict) -> dict:
    """last.pt (and best.pt): weights, optimiser and schedule state, progress, both configs, the shards' vocabularies,
    schema version, config hash and content digest (what ``check_compatible`` and ``check_run_folder`` compare).
    Only tensors, numbers, strings and plain containers, so that ``checkpoint.load`` can use ``weights_only=True``."""
    import numpy as np
    import torch

    from oar_data.manifest import data_digest

    name, keys, pos, has_gauss, cached = np.random.get_state()  # as plain values: a checkpoint holds no numpy
    return {"model": model.state_dict(), "optimizer": opt.state_dict(), "scheduler": sched.state_dict(),
            "torch_rng": torch.get_rng_state(), "numpy_rng": (name, keys.tolist(), int(pos), int(has_gauss),
                                                              float(cached)),
            "epoch": epoch, "best": best, "history": history, "train_cfg": train_cfg,
            "model_cfg": recorded("model", model_cfg.to_dict()), "classes": manifest["classes"],
            "relationships": manifest["relationships"], "schema_version": manifest["schema_version"],
            "shards_config_hash": manifest["config_hash"], "shards_digest": data_digest(manifest)}


def restore(ck: dict, model, opt, sched, source: Path) -> tuple[int, float, list]:
    """Load last.pt's weights, optimiser and schedule state (``ck``, read from ``source``) into a fresh run; returns
    the epoch to start at, the best score and the history. Every field is checked before it is used
    (``check_progress``, ``check_optimizer``, ``check_scheduler``): a hand-edited last.pt is a CheckpointError
    naming the field, never a KeyError or TypeError from torch, nor a run resumed from a meaningless epoch."""
    epoch, best, history = check_progress(ck, source)
    check_optimizer(ck.get("optimizer"), opt, source)
    check_scheduler(ck.get("scheduler"), sched, source)
    load_weights(model, ck["model"], source)
    for key, target in (("optimizer", opt), ("scheduler", sched)):
        try:
            target.load_state_dict(ck[key])
        except (KeyError, TypeError, ValueError, IndexError, RuntimeError, AttributeError) as e:  # deeper damage
            raise _field_error(source, f"{key} state ({type(e).__name__}: {str(e)[:80]})", key) from None
    return epoch + 1, best, history


def _field_error(source, item: str, what: str):
    from pipelines.common.errors import CheckpointError

    return CheckpointError(source, item, f"the {what} `oar train` saves in last.pt (restore the file, or start anew "
                           "with another --out)")


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)  # true is an int to Python, never an epoch to oar


def _is_number(v) -> bool:
    import math

    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def check_progress(ck: dict, source) -> tuple[int, float, list]:
    """last.pt's epoch (an integer, 0 <= epoch < the run's epochs: the last epoch finished), best (a finite number)
    and history (a list of records), checked; else CheckpointError naming the field."""
    epoch, best, history = ck.get("epoch"), ck.get("best"), ck.get("history")
    epochs = ck.get("train_cfg", {}).get("epochs")
    if not _is_int(epoch) or epoch < 0 or (_is_int(epochs) and epoch >= epochs):
        span = f"0 to {epochs - 1}" if _is_int(epochs) and epochs > 0 else ">= 0"
        raise _field_error(source, f"epoch = {epoch!r}", f"integer epoch ({span}, the last epoch finished) that")
    if not _is_number(best):
        raise _field_error(source, f"best = {best!r}", "finite best score that")
    if not isinstance(history, list) or not all(isinstance(r, dict) for r in history):
        raise _field_error(source, f"history of type {type(history).__name__}", "list of epoch records that")
    return epoch, best, history


def check_optimizer(state, opt, source) -> None:
    """The saved optimiser state fits ``opt`` (the fresh one of this run): its groups with the same keys and
    parameters, and each parameter's state tensors of that parameter's shape (torch would load a wrong shape and
    fail at the first step, or not at all)."""
    import torch

    mine = opt.state_dict()
    if not isinstance(state, dict) or not isinstance(state.get("state"), dict) \
            or not isinstance(state.get("param_groups"), list):
        raise _field_error(source, f"optimizer of type {type(state).__name__}"
                           + (f" with keys {sorted(map(str, state))[:4]}" if isinstance(state, dict) else ""),
                           "optimiser state (state, param_groups)")
    if len(state["param_groups"]) != len(mine["param_groups"]):
        raise _field_error(source, f"optimizer: {len(state['param_groups'])} parameter groups",
                           f"{len(mine['param_groups'])} parameter group(s) of the optimiser")
    shapes = {}
    for k, (saved, fresh) in enumerate(zip(state["param_groups"], mine["param_groups"])):
        # Keys are not compared: a torch release may add one (a last.pt of an older torch still resumes).
        if not isinstance(saved, dict) or saved.get("params") != fresh["params"]:
            raise _field_error(source, f"optimizer param_groups[{k}]", "parameter group (its parameters)")
        for key, value in saved.items():
            if key != "params" and isinstance(fresh.get(key), float) and not _is_number(value):
                raise _field_error(source, f"optimizer param_groups[{k}].{key} = {value!r}", "finite number")
        params = opt.param_groups[k]["params"]
        shapes.update({i: tuple(p.shape) for i, p in zip(fresh["params"], params)})
    for i, per in state["state"].items():
        if i not in shapes or not isinstance(per, dict):
            raise _field_error(source, f"optimizer state of parameter {i!r}", "state of the model's parameters")
        for key, value in per.items():
            if isinstance(value, torch.Tensor) and value.ndim and tuple(value.shape) != shapes[i]:
                raise _field_error(source, f"optimizer state {i}.{key} of shape {tuple(value.shape)}",
                                   f"shape {shapes[i]} (its parameter's) of the optimiser state")


def check_scheduler(state, sched, source) -> None:
    """The saved schedule state has the public keys of ``sched``'s (a fresh one of this run; the private ``_`` ones
    differ between torch releases and keep the fresh values when absent), and its step count and learning rates
    are numbers (an empty dict would be a KeyError inside torch)."""
    mine = sched.state_dict()
    needed = sorted(k for k in mine if not k.startswith("_"))
    if not isinstance(state, dict) or not set(needed) <= set(state):
        got = sorted(map(str, state))[:6] if isinstance(state, dict) else type(state).__name__
        raise _field_error(source, f"scheduler {got}", f"schedule state (keys {', '.join(needed)})")
    for key, value in state.items():
        want = mine.get(key)
        if _is_int(want) and not _is_int(value) or isinstance(want, bool) and not isinstance(value, bool):
            raise _field_error(source, f"scheduler {key} = {value!r}", f"schedule state ({key} {type(want).__name__})")
        if isinstance(want, list) and key != "lr_lambdas" and (not isinstance(value, list) or len(value) != len(want)
                                                              or not all(_is_number(v) for v in value)):
            raise _field_error(source, f"scheduler {key} = {str(value)[:60]}",
                               f"schedule state ({key}: {len(want)} finite number(s))")


def _differences(saved: dict, now: dict, names) -> list[str]:
    """"name: <saved> in the checkpoint, <now> now" for each of ``names`` whose values differ."""
    missing = "(absent)"
    return [f"{n}: {saved.get(n, missing)!r} in the checkpoint, {now.get(n, missing)!r} now" for n in names
            if saved.get(n, missing) != now.get(n, missing)]


def check_run_folder(cfg, model_cfg, manifest: dict, init: dict | None = None) -> dict | None:
    """Refuse to overwrite a run, or to resume what is not the same run; returns last.pt to resume, or None.

    ``cfg``: the stage's config (TrainConfig or PretrainConfig: its out, shards, resume and options). A folder with
    no checkpoint (a run stopped before its first epoch ended: log.jsonl at most) starts anew, with or without
    ``resume``. Otherwise, without ``resume``, it is refused; with it, last.pt must exist and agree with this call
    on the vocabularies and schema (check_compatible), on every model_cfg field, on the shards' config hash and data
    digest (their content), on every field of ``cfg`` but FREE_ON_RESUME (a precision of auto takes the run's) and
    on the encoder init (``init``, see pipelines.training.encoder_init.init_record: both none, or the same file digest).
    Records of any version are read through ``migrated``. Reads only.
    """
    from dataclasses import asdict

    from oar_data.errors import MissingFileError
    from oar_data.manifest import data_digest
    from pipelines.common.errors import CheckpointError

    out = Path(cfg.out)
    last = out / LAST
    saved = [n for n in CHECKPOINTS if (out / n).exists()]
    if cfg.resume and not last.is_file() and (saved or not (out / LOG).exists()):
        raise MissingFileError(last, "checkpoint to resume", "last.pt of an interrupted run, written at the end of "
                               "each epoch (without it there is nothing to resume: start anew with another --out)")
    if not saved:
        return None  # a run stopped before its first checkpoint: nothing to keep, it starts again from epoch 0
    if not cfg.resume:
        raise ValueError(f"{out}: holds a run ({', '.join(n for n in RUN_FILES if (out / n).exists())}); expected a "
                         "new or empty folder: pass --resume to continue that run, or choose another --out")
    ck = load(last)
    check_compatible(ck, last, manifest, cfg.shards)
    now, then = model_cfg.to_dict(), migrated("model", ck["model_cfg"])
    diff = _differences(then, now, sorted(set(now) | set(then)))
    if diff:
        # --pair-prior became oar train's default after runs without it were made: say how to resume those.
        hint = "; a run from before --pair-prior resumes with --no-pair-prior" if then["pair_prior"] != now[
            "pair_prior"] else ""
        raise CheckpointError(last, "model_cfg differs: " + "; ".join(diff),
                              f"the model switches and sizes of the run being resumed (or another --out){hint}")
    if ck.get("shards_config_hash") != manifest["config_hash"]:
        raise CheckpointError(last, f"shards config hash {ck.get('shards_config_hash')!r} in the checkpoint",
                              f"{manifest['config_hash']!r} of {Path(cfg.shards) / MANIFEST}: the run was "
                              "trained on other shards (resume on those, or start anew with another --out)")
    digest = migrated("checkpoint", ck)["shards_digest"]
    if digest is not None and digest != data_digest(manifest):
        raise CheckpointError(last, f"shards data digest {digest!r} in the checkpoint",
                              f"{data_digest(manifest)!r} of {Path(cfg.shards) / MANIFEST} (`oar inspect` "
                              "shows it): the run was trained on shards of other data, made with the same options "
                              "(resume on those, or start anew with another --out)")
    now, then = asdict(cfg), migrated("train", ck.get("train_cfg", {}))
    chosen = [n for n in now if n not in FREE_ON_RESUME and not (n == "precision" and now[n] == AUTO_PRECISION)]
    diff = _differences(then, now, chosen)
    if diff:
        raise CheckpointError(last, "training options differ: " + "; ".join(diff),
                              "the options of the run being resumed, so that it ends as the uninterrupted run would "
                              "(epochs too: the cosine schedule spans all of them; train longer in another --out)")
    saved_init, now_init = init_digest(ck, last), (init or {}).get("sha256")
    if saved_init != now_init:
        name = lambda d: f"encoder.pt with sha256 {d}" if d else "no --init (random weights)"  # noqa: E731
        raise CheckpointError(last, f"encoder init: {name(saved_init)} in the checkpoint, {name(now_init)} now",
                              "the --init of the run being resumed (pretrained and scratch runs are different runs)")
    return ck


def init_digest(ck: dict, source) -> str | None:
    """The sha256 of the encoder a checkpoint started from (its ``init`` record), None for a scratch run; a record
    that is not None or {"sha256": text, ...} is a CheckpointError naming ``source``."""
    record = ck.get("init")
    if not record:
        return None
    if not isinstance(record, dict) or not isinstance(record.get("sha256"), str):
        raise _field_error(source, f"init = {str(record)[:60]}", "encoder init record ({\"sha256\": ...} or none)")
    return record["sha256"]


def run_precision(cfg, device, resumed: dict | None, dist=None) -> str:
    """The precision a run computes in, as it records it (never auto): ``cfg.precision``, or for auto the precision
    of the run being resumed (last.pt ``resumed``: a run continues as it began) or this machine's choice
    (pipelines.training.precision). Under torchrun (``dist``) every rank takes rank 0's, whatever its own CPU."""
    from pipelines.training.precision import check_precision, fast_bf16, resolve_precision

    if cfg.precision != AUTO_PRECISION:
        return cfg.precision
    ran = None if resumed is None else migrated("train", resumed.get("train_cfg", {}))["precision"]
    chosen = [resolve_precision(cfg.precision, device, ran)]
    if dist:
        dist.broadcast_object_list(chosen, src=0)
    if ran == "bf16" and not fast_bf16(device):
        raise ValueError(f"{cfg.out}: the run being resumed trained in bf16, and {device} has no bf16 arithmetic in "
                         "hardware; expected a machine with AVX512-BF16 or AMX to resume it on (or start anew with "
                         "another --out)")
    check_precision(chosen[0], device)
    return chosen[0]


def keep_log_before(log_path: Path, epoch: int) -> None:
    """Rewrite log.jsonl (atomically) with only the records of epochs before ``epoch`` (all gone when 0): a resumed
    run redoes ``epoch``, so its old lines go."""
    kept = []
    if epoch > 0 and log_path.exists():
        for k, line in enumerate(log_path.read_text(encoding="utf-8", errors="replace").splitlines()):
            if line and log_epoch(log_path, k, line) < epoch:
                kept.append(line)
    write_text(log_path, "".join(line + "\n" for line in kept))


def log_epoch(log_path: Path, k: int, line: str) -> int:
    """The epoch of line ``k`` of log.jsonl; JSONFormatError naming the file and line when it is not a record."""
    from oar_data.errors import JSONFormatError

    try:
        rec = json.loads(line)
        epoch = rec["epoch"]
    except (ValueError, RecursionError, KeyError, TypeError):
        rec, epoch = None, None
    if not isinstance(epoch, int) or isinstance(epoch, bool):
        raise JSONFormatError(log_path, f"line {k + 1} ({line[:60]!r})", "a JSON record with an integer epoch, as "
                              "`oar train` writes it (restore the log, or start anew with another --out)")
    return epoch


def prepare_run_folder(out: Path) -> bool:
    """Whether the run in ``out`` resumes: True when last.pt is there. Without it the folder holds at most what a
    run killed during its first epoch leaves (RUN_PARTIALS), which is removed: there is nothing to resume, and
    train refuses a folder that holds a run. Other files are left alone."""
    if (out / LAST).is_file():
        return True
    for name in RUN_PARTIALS:
        (out / name).unlink(missing_ok=True)
    return False
