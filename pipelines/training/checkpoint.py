"""Checkpoint files (their trusted reading and writing, the model they hold, finite weights and outputs) and the
training-curve plot. What a run folder's last.pt holds and how it is resumed: pipelines.training.run_folder.

A checkpoint holds only tensors, numbers, strings, None and plain containers (dict, list, tuple), so ``load`` reads
it with ``torch.load(weights_only=True)``: a file holding any other object is refused without being unpickled,
since unpickling an arbitrary object can run code.
"""
from __future__ import annotations

import dataclasses
import json
import os
import re
import warnings
import zipfile
from pathlib import Path

from oar_data.atomic import atomic_path
from oar_data.layout import MANIFEST
from oar_data.schema import SCHEMA_VERSION

RESAVE = "python -m pipelines.training.checkpoint resave-trusted OLD.pt NEW.pt"
_WRITTEN_BY = "a .pt file written by `oar train`"
# The containers a checkpoint's readers index into: (key, type, what it is).
SHAPES = (("model", dict, "a state dict"), ("model_cfg", dict, "a mapping of ModelConfig fields"),
          ("train_cfg", dict, "a mapping of TrainConfig fields"), ("classes", list, "a list of class names"),
          ("relationships", list, "a list of predicate names"), ("history", list, "a list of epoch records"))
# The most points per object a checkpoint may ask for. n_points changes no weight's shape, so the shape check does
# not bound it, yet every object's points, its encoder's neighbourhoods and their features grow with it: 2,000,000
# would need tens of GB for a few objects. The shards' default is 128; 16384 keeps a 1,000-object scan's points
# under 200 MB.
MAX_N_POINTS = 16_384

# What numpy arrays and scalars pickle as: the only globals in a checkpoint of an older oar (np.random.get_state()).
_NUMPY = re.compile(r"numpy\.(_?core\.multiarray\.(_reconstruct|scalar)|ndarray|dtype|dtypes\.\w+)")


def save(path: Path, payload: dict) -> None:
    """torch.save to ``<path>.tmp``, then rename: a kill never leaves a half-written checkpoint, and a full disk
    raises DiskFullError naming ``path`` with no partial file left."""
    import torch

    with atomic_path(path) as tmp:
        torch.save(payload, tmp)


def _unsafe_globals(path: Path) -> list[str]:
    """The non-allowlisted globals a torch.save archive refers to (read from its pickle opcodes, nothing run)."""
    import torch

    try:
        return list(torch.serialization.get_unsafe_globals_in_checkpoint(path))
    except Exception:  # not a zip archive, or one torch cannot parse: the caller says "unreadable"
        return []


def _refused(path: Path, e: Exception) -> Exception:
    """The CheckpointError for a file torch.load(weights_only=True) refused or could not read; first the
    ResourceError when the machine ran out of something while reading (memory, open files): the file is fine
    then, and calling it "unreadable" would send the user to retrain a good checkpoint."""
    from oar_data.errors import resource_error
    from pipelines.common.errors import CheckpointError

    mapped = resource_error(path, e, "reading")
    if mapped is not None:
        return mapped
    found = _unsafe_globals(path) if zipfile.is_zipfile(path) else []
    if not found:
        m = re.search(r"Unsupported global: GLOBAL (\S+)", str(e))
        found = [m.group(1)] if m else []
    if found and all(_NUMPY.fullmatch(g) for g in found):
        return CheckpointError(path, f"numpy values ({', '.join(found[:4])}), as an older oar stored them",
                               "a checkpoint of tensors, numbers, strings and plain containers only; re-save it, if "
                               f"you trust where it came from, with `{RESAVE}`")
    if found:
        return CheckpointError(path, f"objects that are not tensors, numbers, strings or plain containers "
                               f"({', '.join(found[:4])}); refused without unpickling them, since that could run code",
                               f"{_WRITTEN_BY}, which holds only those")
    first = str(e).strip().splitlines()[0][:160] if str(e).strip() else ""
    if "Weights only load failed" in first:  # a bare pickle or garbage: torch's text is about weights_only, not this
        first = "not a torch.save archive of tensors and plain values; it was not unpickled"
    return CheckpointError(path, f"unreadable ({type(e).__name__}: {first})", _WRITTEN_BY)


def load(path: str | os.PathLike) -> dict:
    """A checkpoint of `oar train` as a dict, read without running any code it may hold (weights_only)."""
    import torch

    from oar_data.errors import MissingFileError, ShardError
    from pipelines.common.errors import CheckpointError

    path = Path(path)
    if not path.is_file():
        raise MissingFileError(path, "checkpoint", _WRITTEN_BY)
    try:
        with warnings.catch_warnings():  # torch warns about a bare pickle's protocol before refusing it
            warnings.simplefilter("ignore", UserWarning)
            ck = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises many kinds for a file that is not a checkpoint
        raise _refused(path, e) from None
    if not isinstance(ck, dict) or not {"model", "model_cfg", "classes", "relationships"} <= set(ck):
        got = sorted(ck)[:6] if isinstance(ck, dict) else type(ck).__name__
        raise CheckpointError(path, f"contents {got}", "a checkpoint of `oar train` (model, model_cfg, vocabularies)")
    if ck.get("schema_version") != SCHEMA_VERSION:
        raise ShardError(path, f"schema version {ck.get('schema_version')}", f"schema version {SCHEMA_VERSION}")
    for key, kind, what in SHAPES:
        if key in ck and not isinstance(ck[key], kind):
            raise CheckpointError(path, f"{key} of type {type(ck[key]).__name__}", f"{what}, as `oar train` saves it")
    for key in ("classes", "relationships"):
        if not all(isinstance(x, str) for x in ck[key]):
            raise CheckpointError(path, f"{key} holding a non-string", "a list of names, as `oar train` saves it")
    return ck


def plain(value):
    """``value`` with numpy arrays as lists and numpy scalars as Python numbers (containers recurse): what a
    checkpoint may hold. Tensors and other values pass through."""
    import numpy as np

    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if type(value) in (list, tuple):
        return type(value)(plain(v) for v in value)
    if isinstance(value, (np.ndarray, np.generic)):
        return value.tolist()
    return value


def resave_trusted(src: str | os.PathLike, dst: str | os.PathLike) -> None:
    """Re-save an older checkpoint (numpy values inside) in the current form. It unpickles ``src`` in full, which
    can run code: only for a file whose origin you trust."""
    import torch

    ck = torch.load(Path(src), map_location="cpu", weights_only=False)
    save(Path(dst), plain(ck))
    load(dst)  # what was written is a checkpoint the safe reader accepts


def check_compatible(ck: dict, ck_path: str | os.PathLike, manifest: dict, shards: str | os.PathLike) -> None:
    """A checkpoint and a shard folder must agree on the full vocabularies, in order, and on the shard schema:
    otherwise class ids and predicate columns silently mean other things. Raises CheckpointError naming both."""
    from pipelines.common.errors import CheckpointError

    for key, what in (("classes", "classes"), ("relationships", "predicates")):
        mine, theirs = list(ck.get(key, [])), list(manifest.get(key, []))
        if mine != theirs:
            diff = next((i for i, (a, b) in enumerate(zip(mine, theirs)) if a != b), min(len(mine), len(theirs)))
            got = f"{key}[{diff}] = {mine[diff]!r}" if diff < len(mine) else f"{len(mine)} {what}"
            want = f"{theirs[diff]!r}" if diff < len(theirs) else f"{len(theirs)} {what}"
            where = Path(shards) / MANIFEST
            raise CheckpointError(ck_path, got, f"{want} as in the shards' manifest ({where}): "
                                  f"the checkpoint was trained on another vocabulary")
    if ck.get("schema_version") != manifest.get("schema_version"):
        raise CheckpointError(ck_path, f"schema version {ck.get('schema_version')}",
                              f"the shards' schema version {manifest.get('schema_version')} ({shards})")
    points = manifest.get("config", {}).get("points")
    if ck.get("model_cfg", {}).get("n_points") != points:
        raise CheckpointError(ck_path, f"{ck.get('model_cfg', {}).get('n_points')} points per object",
                              f"the shards' {points} points per object ({Path(shards) / MANIFEST})")


def load_model(path: str | os.PathLike):
    """(model in eval mode, checkpoint dict) from a checkpoint."""
    ck = load(path)
    return model_from(ck, path), ck


def model_from(ck: dict, source: str | os.PathLike):
    """The model in eval mode from a checkpoint dict already read by ``load`` (``source`` names it in errors)."""
    import torch

    from oar_model import ModelConfig, build_model
    from pipelines.common.errors import CheckpointError

    try:  # a field an older checkpoint lacks takes ModelConfig's default: its earlier value (see run_folder.LATER)
        cfg = ModelConfig.from_dict(ck["model_cfg"], source=str(source))
    except (ValueError, TypeError) as e:
        raise CheckpointError(source, f"model_cfg ({str(e).removeprefix(f'{source}: ')})",
                              "the ModelConfig `oar train` saves") from None
    check_model_fields(cfg, ck, source)
    with torch.device("meta"):  # shapes only, no memory: a model_cfg of absurd sizes is refused before allocating
        check_weights(build_model(dataclasses.replace(cfg, device="meta")).state_dict(), ck["model"], source)
    model = build_model(cfg)
    load_weights(model, ck["model"], source)
    model.eval()
    return model


def check_model_fields(cfg, ck: dict, source: str | os.PathLike) -> None:
    """What the weights' shapes do not fix: n_points at most MAX_N_POINTS, and the vocabularies as long as the model's
    outputs (a classes list shorter than its class scores would be an IndexError when naming a prediction)."""
    from pipelines.common.errors import CheckpointError

    if cfg.n_points > MAX_N_POINTS:
        raise CheckpointError(source, f"model_cfg.n_points = {cfg.n_points}",
                              f"at most {MAX_N_POINTS} points per object (the memory of every object grows with it)")
    for key, n, what in (("classes", cfg.n_classes, "model_cfg.n_classes"),
                         ("relationships", cfg.n_predicates + 1, "model_cfg.n_predicates + 1 (none first)")):
        if len(ck[key]) != n:
            raise CheckpointError(source, f"{len(ck[key])} {key}", f"{n}, the model's outputs ({what})")


def load_weights(model, state: dict, source: str | os.PathLike, shown: int = 3) -> None:
    """``model.load_state_dict(state)``, refusing first, in one short CheckpointError naming ``source`` and the
    first ``shown`` keys of each kind, a state dict that does not fit (torch would list every key)."""
    mine = model.state_dict()
    check_weights(mine, state, source, shown)
    check_weight_values(state, mine, source)
    model.load_state_dict(state)


def check_weights(mine: dict, state: dict, source: str | os.PathLike, shown: int = 3) -> None:
    """``state`` has the keys and shapes of the model's state dict ``mine``; else CheckpointError (see
    ``load_weights``)."""
    from pipelines.common.errors import CheckpointError

    if not isinstance(state, dict):
        raise CheckpointError(source, f"model weights of type {type(state).__name__}", "a state dict")
    missing = [k for k in mine if k not in state]
    unexpected = [k for k in state if k not in mine]
    shape = lambda v: tuple(getattr(v, "shape", ()))  # noqa: E731
    reshaped = [f"{k}: {shape(state[k])} in the checkpoint, {shape(v)} in the model" for k, v in mine.items()
                if k in state and shape(state[k]) != shape(v)]
    parts = [f"{len(keys)} {what} ({', '.join(keys[:shown])}{', ...' if len(keys) > shown else ''})"
             for keys, what in ((missing, "missing"), (unexpected, "unexpected"), (reshaped, "of another shape"))
             if keys]
    if parts:
        raise CheckpointError(source, "model weights: " + "; ".join(parts),
                              "the weights of the model its model_cfg describes")


def check_weight_values(state: dict, mine: dict, source: str | os.PathLike) -> None:
    """Every tensor of ``state`` has the dtype of the model's own (float32 weights: an int64 or complex one would be
    cast silently, losing what it held) and finite values; else CheckpointError naming ``source`` and the tensor."""
    import torch

    from pipelines.common.errors import CheckpointError

    for key, want in mine.items():
        got = state[key]
        if not isinstance(got, torch.Tensor) or got.dtype != want.dtype:
            kind = got.dtype if isinstance(got, torch.Tensor) else type(got).__name__
            raise CheckpointError(source, f"model weights: {key} of dtype {kind}",
                                  f"{want.dtype}, as `oar train` saves it (a cast would change or drop values)")
        if got.is_floating_point() and not bool(torch.isfinite(got).all()):
            bad = int((~torch.isfinite(got)).sum())
            raise CheckpointError(source, f"model weights: {key} holds {bad} NaN or infinite value(s)",
                                  "finite weights (a run that diverged saves such weights: use an earlier "
                                  "checkpoint, or retrain with a lower --lr)")


def check_finite_weights(state: dict, source: str | os.PathLike, when: str, expected: str) -> None:
    """Every floating tensor of ``state`` (a model's state dict) is finite; else NonFiniteError naming ``source``, the
    first tensor that is not and ``when`` (a run that diverged: ``expected`` says what to do)."""
    import torch

    from oar_data.errors import NonFiniteError

    for name, value in state.items():
        if value.is_floating_point() and not bool(torch.isfinite(value).all()):
            raise NonFiniteError(source, f"weights {name} {when}", expected)


def check_finite_outputs(item: dict, source: str | os.PathLike, where: str) -> None:
    """The model's probabilities for one sub-graph (``where`` names it) are finite; else NonFiniteError naming the
    checkpoint ``source``: NaN must stop the command, never become a result."""
    import numpy as np

    from oar_data.errors import NonFiniteError
    from oar_eval.items import GIVEN

    for key in ("obj_probs", "rel_probs", GIVEN):
        if key not in item:  # predcls_rel_probs: only a model with a class-pair prior (oar_eval.items)
            continue
        values = np.asarray(item[key])
        if not np.isfinite(values).all():
            raise NonFiniteError(source, f"{key} of {where}: {int((~np.isfinite(values)).sum())} NaN or infinite",
                                 "finite probabilities from the model (its weights or this sub-graph's inputs are "
                                 "not finite); nothing was written")


def plot_curves(log_path: Path, png_path: Path, parts: tuple[str, ...] = ("obj", "bce"),
                metrics: tuple[str, ...] = ("sgcls_mR@50", "predcls_R@50", "object_R@1"),
                title: str = "validation (reference frame)") -> None:
    """Training loss (and its ``parts``) per step and the validation ``metrics`` per epoch, from the JSONL log."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [json.loads(line) for line in log_path.read_text().splitlines() if line.strip()]
    steps = [r for r in rows if r.get("kind") == "step"]
    vals = [r for r in rows if r.get("kind") == "val"]
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    a.plot([r["step"] for r in steps], [r["loss"] for r in steps], lw=0.8, label="loss")
    for part in parts:
        a.plot([r["step"] for r in steps], [r[part] for r in steps], lw=0.6, alpha=0.7, label=part)
    a.set_xlabel("step")
    a.set_yscale("log")
    a.legend()
    a.set_title("training loss")
    for key in metrics:
        b.plot([r["epoch"] for r in vals], [r[key] for r in vals], marker="o", label=key)
    b.set_xlabel("epoch")
    b.set_ylabel("%")
    b.legend()
    b.set_title(title)
    fig.tight_layout()
    try:
        with atomic_path(png_path) as tmp:
            fig.savefig(tmp, dpi=110, format="png")  # the name ends in .tmp: say the format
    finally:
        plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """``python -m pipelines.training.checkpoint resave-trusted OLD.pt NEW.pt``: see ``resave_trusted``."""
    import sys

    args = sys.argv[1:] if argv is None else argv
    if len(args) != 3 or args[0] != "resave-trusted":
        print(f"usage: {RESAVE}\n  re-saves a checkpoint of an older oar; it unpickles OLD.pt in full, which can "
              "run code: only for a file whose origin you trust", file=sys.stderr)
        return 2
    resave_trusted(args[1], args[2])
    print(f"{args[2]}: written; `oar` reads it without unpickling objects")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
