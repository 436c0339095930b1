"""`oar experiment`: the paper's Tables 1-4 from one resumable command, driven by a plan (experiments/<plan>.toml).

The plan is data: one entry per table row (its ModelConfig / TrainConfig switches, how many seeds, the tables it
feeds, its evaluation options), the benchmark per scale (`oar make-samples` scans / seed / density, epochs, lr,
seeds) and the paper's published numbers for the same rows. ``run`` prepares the data once (generate the
benchmark unless --rscan/--ssg name a dataset, preprocess), then trains and evaluates each run (row × seed)
that is not finished, and ends with ``report``.

The work folder (WORK):
    experiment.json              plan, scale, benchmark, shards fingerprint, and every run's config hash
    benchmark/                   the generated benchmark (3RScan/, 3DSSG_subset/, benchmark.json when complete)
    shards/                      `oar preprocess` output
    runs/<row>/seed<k>-<hash8>/  the training run (last.pt, best.pt, log.jsonl, curves.png)
    metrics/<row>/seed<k>.json   the run's small metrics file: what the report reads
    report/                      results.md and results/ (summary.json, tables.txt, one PNG per table, runs/)

Resumability: a run is finished when its metrics file exists and holds the run's config hash (a digest of the
shards' contents, every model and training option, and the evaluation options), so a second invocation skips it
and a changed plan reruns exactly the runs it changes. A killed run resumes from its last.pt (train's --resume,
which repeats the uninterrupted run exactly); a run folder without last.pt (killed during its first epoch) is
started anew. The metrics files are small and self-contained, so the work may span several sittings and machines
(copy WORK/experiment.json and WORK/metrics/ to report elsewhere).
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import sys
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

from oar_data.atomic import write_text
from oar_data.errors import JSONFormatError, MissingFileError, OARError
from oar_data.ids import check_scan_id
from oar_data.registry import PRECISIONS

PLANS = Path(__file__).resolve().parent.parent / "experiments"
SCALES = ("tiny", "small", "full")
FORMAT = 1
TABLES = (1, 2, 3, 4)
FRAMES = ("0", "90", "180", "270")
# ModelConfig fields a plan row may set (the others come from the shards: vocabulary, points; or are not switches).
MODEL_SWITCHES = ("encoder", "specialize", "oage", "shared_relation_gnn", "lambda_obj", "lambda_rel", "lambda_orth",
                  "lambda_aux", "beta", "bce_reduction", "hidden", "dropout")
# TrainConfig fields a plan row may set (epochs, lr and warm-up belong to the scale).
TRAIN_SWITCHES = ("augment", "batch_size", "weight_decay")
# TrainConfig fields that do not change what a run computes: left out of its config hash.
TRAIN_NOT_HASHED = ("shards", "out", "resume", "threads", "device", "progress")
RUN_PARTIALS = ("best.pt", "log.jsonl", "curves.png")  # what a run killed before its first last.pt leaves


class PlanError(OARError):
    """An experiment plan (TOML) that does not follow the plan schema (see experiments/paper.toml)."""


# ----------------------------------------------------------------------------------------------- the plan
@dataclass(frozen=True)
class Row:
    """One table row: ``model`` / ``train`` switches, the tables it feeds, its evaluation options. ``derive``: the
    row whose checkpoints it evaluates instead of training its own (GeoRule-Hybrid on the baseline)."""

    name: str
    label: str
    tables: tuple[int, ...]
    model: dict
    train: dict
    max_seeds: int | None = None
    dense: bool = False
    georule: bool = False
    derive: str | None = None


@dataclass(frozen=True)
class Scale:
    """The benchmark (make-samples scans / seed / density), the schedule and the seeds of one scale; ``rows``: the
    rows run by default (all when empty); ``expect``: sub-graphs per split the benchmark is known to have."""

    name: str
    scans: int
    seed: int
    density: float
    epochs: int
    warmup_epochs: float
    lr: float
    seeds: tuple[int, ...]
    rows: tuple[str, ...]
    expect: dict
    note: str = ""


@dataclass(frozen=True)
class Plan:
    name: str
    path: Path
    data: dict            # the parsed TOML, kept in experiment.json so the report needs nothing else
    points: int
    frames: tuple[int, ...]
    dense_step: int
    command: str          # the make-samples command line, with {out} {scans} {seed} {density}
    timing: dict          # measured seconds: step_s / predict_s per encoder (the ETA and the projections)
    rows: dict            # name -> Row, in plan order
    scales: dict          # name -> Scale
    published: dict       # table -> {row: {...}}


READING = "results-reading.md"  # in the report folder: a hand-written reading that results.md ends with

def plan_path(plan: str) -> Path:
    """``plan``: a name in experiments/ ("paper") or a path to a .toml file."""
    p = Path(plan)
    return p if p.suffix == ".toml" else PLANS / f"{plan}.toml"


def _get(path: Path, table: dict, key: str, kind, where: str, expected: str, default=dataclasses.MISSING):
    """table[key] checked to be ``kind`` (true / false are not numbers); a missing key gives ``default``, or a
    PlanError naming ``where.key`` when there is none."""
    if key not in table:
        if default is dataclasses.MISSING:
            raise PlanError(path, f"{where}.{key}", f"{expected} (the key is missing)")
        return default
    value = table[key]
    kinds = kind if isinstance(kind, tuple) else (kind,)
    if not isinstance(value, kinds) or (isinstance(value, bool) and bool not in kinds):
        raise PlanError(path, f"{where}.{key} = {value!r:.60}", expected)
    return value


def _int_list(path: Path, table: dict, key: str, where: str, default=dataclasses.MISSING) -> tuple[int, ...]:
    values = _get(path, table, key, list, where, "a list of integers >= 0", default)
    if not all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in values) \
            or len(set(values)) != len(values):
        raise PlanError(path, f"{where}.{key} = {values!r:.60}", "a list of distinct integers >= 0")
    return tuple(values)


def _parse_row(path: Path, name: str, t: dict) -> Row:
    from oar_model import ModelConfig
    from pipelines.train import TrainConfig

    where = f"rows.{name}"
    if not isinstance(t, dict):
        raise PlanError(path, where, "a table")
    model = _get(path, t, "model", dict, where, "a table of ModelConfig switches", {})
    train = _get(path, t, "train", dict, where, "a table of TrainConfig switches", {})
    for key, allowed, what in ((model, MODEL_SWITCHES, "model"), (train, TRAIN_SWITCHES, "train")):
        bad = sorted(set(key) - set(allowed))
        if bad:
            raise PlanError(path, f"{where}.{what}.{bad[0]}", f"one of {list(allowed)}")
    try:
        ModelConfig(**model)
        TrainConfig(shards="-", out="-", **train)
    except (TypeError, ValueError) as e:
        raise PlanError(path, where, f"valid switches ({e})") from None
    tables = _int_list(path, t, "tables", where)
    if not set(tables) <= set(TABLES):
        raise PlanError(path, f"{where}.tables = {list(tables)}", f"tables among {list(TABLES)}")
    max_seeds = _get(path, t, "max_seeds", int, where, "an integer >= 1", None)
    if max_seeds is not None and max_seeds < 1:
        raise PlanError(path, f"{where}.max_seeds = {max_seeds}", "an integer >= 1")
    return Row(name=name, label=_get(path, t, "label", str, where, "a string", name), tables=tables, model=model,
               train=train, max_seeds=max_seeds, dense=_get(path, t, "dense", bool, where, "true or false", False),
               georule=_get(path, t, "georule", bool, where, "true or false", False),
               derive=_get(path, t, "derive", str, where, "the name of another row", None))


def _parse_scale(path: Path, name: str, t: dict, rows: dict) -> Scale:
    where = f"scales.{name}"
    if not isinstance(t, dict):
        raise PlanError(path, where, "a table")
    scans = _get(path, t, "scans", int, where, "a number of scans >= 1")
    density = _get(path, t, "density", (int, float), where, "a density in (0, 4]")
    epochs = _get(path, t, "epochs", int, where, "an integer >= 1")
    lr = _get(path, t, "lr", (int, float), where, "a learning rate > 0")
    warmup = _get(path, t, "warmup_epochs", (int, float), where, "a number of epochs >= 0")
    if scans < 1 or not 0 < density <= 4 or epochs < 1 or not lr > 0 or warmup < 0:
        raise PlanError(path, where, "scans >= 1, 0 < density <= 4, epochs >= 1, lr > 0, warmup_epochs >= 0")
    seeds = _int_list(path, t, "seeds", where)
    if not seeds:
        raise PlanError(path, f"{where}.seeds", "at least one seed")
    names = tuple(_get(path, t, "rows", list, where, "a list of row names", []))
    unknown = [n for n in names if n not in rows]
    if unknown:
        raise PlanError(path, f"{where}.rows: {unknown[0]!r}", f"a row of the plan ({', '.join(rows)})")
    expect = _get(path, t, "expect", dict, where, "a table {train = N, validation = N}", {})
    return Scale(name=name, scans=scans, seed=_get(path, t, "seed", int, where, "an integer >= 0"),
                 density=float(density), epochs=epochs, warmup_epochs=float(warmup), lr=float(lr), seeds=seeds,
                 rows=names, expect=expect, note=_get(path, t, "note", str, where, "a string", ""))


def load_plan(plan: str) -> Plan:
    """Read and check a plan; every problem is a PlanError naming the file and the key."""
    path = plan_path(plan)
    if not path.is_file():
        raise MissingFileError(path, "experiment plan", f"a TOML plan (the plans in {PLANS}: "
                               f"{', '.join(sorted(p.stem for p in PLANS.glob('*.toml')))})")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise PlanError(path, "TOML", f"a valid UTF-8 TOML file ({e})") from None
    bench = _get(path, data, "benchmark", dict, "plan", "a [benchmark] table")
    raw_rows = _get(path, data, "rows", dict, "plan", "a [rows.<name>] table per table row")
    rows = {name: _parse_row(path, name, t) for name, t in raw_rows.items()}
    for row in rows.values():
        src = rows.get(row.derive) if row.derive else None
        if row.derive and (src is None or src.derive or not src.georule):
            raise PlanError(path, f"rows.{row.name}.derive = {row.derive!r}",
                            "a row that trains its own runs and is evaluated with georule = true")
    raw_scales = _get(path, data, "scales", dict, "plan", "[scales.tiny], [scales.small], [scales.full]")
    missing = [s for s in SCALES if s not in raw_scales]
    if missing:
        raise PlanError(path, f"scales.{missing[0]}", "a table (every plan has the scales " f"{', '.join(SCALES)})")
    scales = {name: _parse_scale(path, name, t, rows) for name, t in raw_scales.items()}
    frames = _int_list(path, bench, "frames", "benchmark", [0, 90, 180, 270])
    return Plan(name=_get(path, data, "name", str, "plan", "a string", path.stem), path=path, data=data,
                points=_get(path, bench, "points", int, "benchmark", "points per object, an integer >= 1", 128),
                frames=frames, dense_step=_get(path, bench, "dense_step", int, "benchmark", "a divisor of 360", 30),
                command=_get(path, bench, "command", str, "benchmark", "the make-samples command line"),
                timing=_get(path, data, "timing", dict, "plan", "a [timing] table", {}), rows=rows, scales=scales,
                published=_get(path, data, "published", dict, "plan", "a [published] table", {}))


# ----------------------------------------------------------------------------------------------- configuration
def _parse_int_list(text: str, what: str) -> tuple[int, ...]:
    try:
        return tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise ValueError(f"{what}: {text!r}; expected comma-separated integers") from None


@dataclass(frozen=True)
class ExperimentConfig:
    """work: the work folder; rscan / ssg: a dataset to use instead of generating the scale's benchmark (both or
    neither); plan: a name in experiments/ or a .toml path; scale: tiny | small | full; seeds: replaces the scale's
    seed list (a row with max_seeds takes the first ones); only: row names to run instead of the scale's rows;
    parallel: trainings run side by side, each with threads // parallel torch threads (threads 0: the usable
    CPUs); progress: show the train / evaluate progress bars (the run k of n lines are always printed)."""

    work: str
    rscan: str | None = None
    ssg: str | None = None
    plan: str = "paper"
    scale: str = "small"
    seeds: tuple[int, ...] | None = None
    only: tuple[str, ...] = ()
    parallel: int = 1
    threads: int = 0
    progress: bool = True
    precision: str = "fp32"  # every training's --precision (a work folder holds one)

    def __post_init__(self) -> None:
        if isinstance(self.seeds, str):
            object.__setattr__(self, "seeds", _parse_int_list(self.seeds, "seeds"))
        if isinstance(self.only, str):
            object.__setattr__(self, "only", tuple(v.strip() for v in self.only.split(",") if v.strip()))
        object.__setattr__(self, "only", tuple(self.only))
        if self.seeds is not None:
            object.__setattr__(self, "seeds", tuple(self.seeds))
            if not self.seeds or len(set(self.seeds)) != len(self.seeds) or \
                    any(not isinstance(s, int) or isinstance(s, bool) or s < 0 for s in self.seeds):
                raise ValueError(f"experiment: seeds = {list(self.seeds)}; expected distinct integers >= 0")
        if self.scale not in SCALES:
            raise ValueError(f"experiment: scale = {self.scale!r}; expected one of {SCALES}")
        if (self.rscan is None) != (self.ssg is None):
            raise ValueError("experiment: --rscan and --ssg go together (a dataset), or neither (the scale's "
                             "generated benchmark)")
        if len(set(self.only)) != len(self.only):
            raise ValueError(f"experiment: only = {list(self.only)}; expected distinct row names")
        if self.precision not in PRECISIONS:
            raise ValueError(f"experiment: precision = {self.precision!r}; expected one of {PRECISIONS}")
        for name, low in (("parallel", 1), ("threads", 0)):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise ValueError(f"experiment: {name} = {value!r}; expected an integer >= {low}")


@dataclass(frozen=True)
class RunSpec:
    """One training + evaluation: a row's switches at one seed. ``config`` is what ``hash`` digests."""

    row: str
    seed: int
    model: dict
    train: dict
    evaluate: dict
    config: dict
    hash: str

    @property
    def key(self) -> str:
        return f"{self.row}/seed{self.seed}"

    @property
    def views(self) -> int:
        """Sub-graph views per item and epoch: 4 for the "(aug)" rows (cardinal4), else 1."""
        return 4 if self.train.get("augment") == "cardinal4" else 1


def digest(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()[:16]


def shards_fingerprint(manifest: dict) -> str:
    """The shards' contents: their config hash and every shard's checksum (the same on any machine)."""
    return digest({"config_hash": manifest["config_hash"], "shards": [s.get("checksum") for s in manifest["shards"]]})


def row_seeds(row: Row, seeds: tuple[int, ...]) -> tuple[int, ...]:
    return seeds[:row.max_seeds] if row.max_seeds else seeds


def selected_rows(plan: Plan, scale: Scale, only: tuple[str, ...]) -> list[Row]:
    """The rows to run: ``only`` if given, else the scale's, else every row; in plan order."""
    names = only or scale.rows or tuple(plan.rows)
    unknown = [n for n in names if n not in plan.rows]
    if unknown:
        raise ValueError(f"experiment: --only {unknown[0]!r}; expected rows of {plan.path}: {', '.join(plan.rows)}")
    return [r for n, r in plan.rows.items() if n in names]


def manifest_vocabulary(manifest: dict):
    from oar_data.types import Vocabulary

    return Vocabulary(classes=tuple(manifest["classes"]), relationships=tuple(manifest["relationships"]))


def plan_runs(plan: Plan, scale: Scale, selection: list[tuple[Row, tuple[int, ...]]], vocab, points: int,
              data: str, precision: str = "fp32") -> list[RunSpec]:
    """The runs of (row, seeds) pairs, in that order; a derived row adds its source's runs (deduplicated).

    vocab: the shards' Vocabulary; points: per object; data: shards_fingerprint (all three go into the hash);
    precision: the trainings' (in the hash unless fp32, so fp32 hashes are those from before the option)."""
    from dataclasses import asdict

    from oar_model import ModelConfig
    from pipelines.train import TrainConfig, without_later_defaults

    specs: dict[str, RunSpec] = {}
    for row, seeds in selection:
        source = plan.rows[row.derive] if row.derive else row
        for seed in seeds:
            model = ModelConfig.from_vocabulary(vocab, n_points=points, **source.model)
            train = TrainConfig(shards="-", out="-", epochs=scale.epochs, seed=seed, lr=scale.lr,
                                warmup_epochs=scale.warmup_epochs, precision=precision, **source.train)
            evaluate = {"split": "validation", "frames": list(plan.frames), "dense": source.dense,
                        "dense_step": plan.dense_step, "georule": source.georule}
            model_d = {k: v for k, v in model.to_dict().items() if k != "device"}
            train_d = {k: v for k, v in without_later_defaults(asdict(train)).items() if k not in TRAIN_NOT_HASHED}
            config = {"data": data, "model": model_d, "train": train_d, "evaluate": evaluate}
            spec = RunSpec(source.name, seed, model_d, train_d, evaluate, config, digest(config))
            specs.setdefault(spec.key, spec)
    return list(specs.values())


# ----------------------------------------------------------------------------------------------- time estimates
def encoder_of(spec_model: dict) -> str:
    return spec_model.get("encoder", "fsoe")


def model_kind(model: dict) -> str:
    """The [timing] key of a model: its encoder, "_unspecialised" with one relation pathway."""
    return encoder_of(model) + ("" if model.get("specialize", True) else "_unspecialised")


def speed(plan: Plan, threads: int) -> float:
    """How much faster than one thread a run goes with ``threads`` (timing.speedup_2_threads for 2 or more)."""
    return plan.timing.get("speedup_2_threads", 1.0) if threads >= 2 else 1.0


def predicted_seconds(plan: Plan, spec: RunSpec, n_train: int, n_val: int, threads: int = 2) -> float:
    """A run's seconds from the plan's measured times, alone on the machine with ``threads`` torch threads:
    per epoch its training steps, one validation pass and timing.epoch_s (checkpoints, curves); then the evaluation
    passes (the frames, and the dense angles of a row with the sweep) and timing.run_s (model, shards, imports).
    timing.cpu_step_s[model_kind]: CPU seconds of one training step (batch of 8) with one thread;
    timing.cpu_predict_s[encoder]: CPU seconds to predict and score one sub-graph in one frame."""
    t = plan.timing
    fast = speed(plan, threads)
    step = t.get("cpu_step_s", {}).get(model_kind(spec.model), 0.25) / fast
    predict = t.get("cpu_predict_s", {}).get(encoder_of(spec.model), 0.015) / fast
    batches = math.ceil(n_train * spec.views / spec.train.get("batch_size", 8))
    angles = len(set(spec.evaluate["frames"]) | (set(range(0, 360, spec.evaluate["dense_step"]))
                                                 if spec.evaluate["dense"] else set()))
    epoch = batches * step + n_val * predict + t.get("epoch_s", 0.0)
    return spec.train["epochs"] * epoch + angles * n_val * predict + t.get("run_s", 0.0)


def prepare_seconds(plan: Plan, scale: Scale) -> float:
    """Generating and preprocessing the scale's benchmark: timing.prepare_s_per_scan per scan (measured at the
    small scale's density; real-size scans take longer)."""
    return scale.scans * plan.timing.get("prepare_s_per_scan", 0.0)


def fmt_duration(seconds: float) -> str:
    """"45 s", "12.5 min", "3.2 h"."""
    seconds = max(0.0, seconds)
    if seconds >= 7200:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 60:.1f} min" if seconds >= 90 else f"{seconds:.0f} s"


class Progress:
    """"run k of n" lines with the time left: the predicted seconds of the runs left (predicted_seconds, with
    each run's share of the threads), scaled by how long the finished runs of this invocation took against their
    prediction, divided by the number of runs side by side."""

    def __init__(self, total: int, done: int, parallel: int):
        self.total, self.done, self.parallel = total, done, parallel
        self.predicted_done = self.actual_done = 0.0

    def left(self, predicted_left: float) -> float:
        ratio = self.actual_done / self.predicted_done if self.predicted_done > 0 else 1.0
        return predicted_left * ratio / self.parallel

    def finished(self, predicted: float, seconds: float) -> None:
        self.done += 1
        self.predicted_done += predicted
        self.actual_done += seconds


def say(text: str) -> None:
    print(f"experiment: {text}", flush=True)


# ----------------------------------------------------------------------------------------------- the work folder
def _read_json(path: Path, what: str) -> dict:
    try:
        value = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise JSONFormatError(path, "JSON", f"{what} ({e})") from None
    if not isinstance(value, dict):
        raise JSONFormatError(path, "top level", f"{what} (an object)")
    return value


def read_record(work: Path) -> dict | None:
    path = work / "experiment.json"
    if not path.exists():
        return None
    rec = _read_json(path, "the record of an oar experiment work folder")
    for key, kind in (("format", int), ("plan", str), ("scale", str), ("plan_data", dict), ("runs", dict),
                      ("rows", dict), ("benchmark", dict), ("commands", list)):
        if not isinstance(rec.get(key), kind):
            raise JSONFormatError(path, key, f"a {kind.__name__} as `oar experiment` writes it")
    return rec


def check_work(work: Path, rec: dict | None, plan: Plan, cfg: ExperimentConfig, benchmark: dict) -> None:
    """A work folder holds one plan at one scale on one benchmark (a generated one, or a dataset wherever its
    folders are now: the shards' fingerprint in each run's hash tells if its contents changed): refuse another
    (nothing is written)."""
    if rec is None:
        if work.exists() and not work.is_dir():
            raise ValueError(f"{work}: not a folder; expected a work folder for `oar experiment`")
        return
    same = lambda b: {k: v for k, v in b.items() if k not in ("rscan", "ssg")}  # noqa: E731  paths move
    for what, mine, theirs in (("plan", plan.name, rec["plan"]), ("scale", cfg.scale, rec["scale"]),
                               ("benchmark", same(benchmark), same(rec["benchmark"])),
                               ("precision", cfg.precision, rec.get("precision", "fp32"))):
        if mine != theirs:
            raise ValueError(f"{work / 'experiment.json'}: {what} {theirs!r}; expected {mine!r} (a work folder holds "
                             "one plan at one scale on one benchmark, trained at one precision: choose another --work)")


def benchmark_spec(plan: Plan, scale: Scale, cfg: ExperimentConfig) -> dict:
    if cfg.rscan is not None:
        return {"kind": "dataset", "rscan": str(Path(cfg.rscan).resolve()), "ssg": str(Path(cfg.ssg).resolve())}
    return {"kind": "generated", "scans": scale.scans, "seed": scale.seed, "density": scale.density}


def make_command(plan: Plan, bench: dict, out: str = "WORK/benchmark") -> str:
    if bench["kind"] != "generated":
        return f"(the dataset at --rscan {bench['rscan']} --ssg {bench['ssg']})"
    return plan.command.format(out=out, scans=bench["scans"], seed=bench["seed"], density=bench["density"])


def prepare_data(work: Path, plan: Plan, bench: dict, cfg: ExperimentConfig, jobs: int) -> dict:
    """Generate the benchmark (unless a dataset is given) and preprocess it, each once; returns the manifest."""
    from oar_data.manifest import read_manifest
    from pipelines.preprocess import PreprocessConfig
    from pipelines.preprocess import run as preprocess

    stamp = work / "prepared.json"
    want = {"benchmark": bench, "points": plan.points}
    if stamp.exists() and (work / "shards" / "manifest.json").exists() and \
            _read_json(stamp, "the data stamp of oar experiment").get("prepared") == want:
        return read_manifest(work / "shards")
    if bench["kind"] == "generated":
        rscan, ssg = work / "benchmark" / "3RScan", work / "benchmark" / "3DSSG_subset"
        made = work / "benchmark" / "benchmark.json"
        if not made.exists() or _read_json(made, "the benchmark stamp of oar experiment") != bench:
            from oar_data.samplegen import SampleConfig
            from pipelines.make_samples import run as make_samples

            say(f"generating the benchmark: {make_command(plan, bench, str(work / 'benchmark'))}")
            made.unlink(missing_ok=True)
            make_samples(SampleConfig(out=str(work / "benchmark"), scans=bench["scans"], seed=bench["seed"],
                                      density=bench["density"], overwrite=True, progress=cfg.progress))
            write_text(made, json.dumps(bench))
    else:
        rscan, ssg = Path(bench["rscan"]), Path(bench["ssg"])
    say(f"preprocessing into {work / 'shards'} ({plan.points} points per object)")
    preprocess(PreprocessConfig(rscan=str(rscan), ssg=str(ssg), out=str(work / "shards"), points=plan.points,
                                jobs=jobs, progress=cfg.progress))
    write_text(stamp, json.dumps({"prepared": want}))
    return read_manifest(work / "shards")


def split_counts(manifest: dict) -> dict:
    return {split: sum(s["split_counts"].get(split, 0) for s in manifest["shards"])
            for split in ("train", "validation")}


def metrics_path(work: Path, row: str, seed: int) -> Path:
    return work / "metrics" / row / f"seed{seed}.json"


def run_dir(work: Path, spec: RunSpec) -> Path:
    return work / "runs" / spec.row / f"seed{spec.seed}-{spec.hash[:8]}"


def read_metrics(path: Path) -> dict:
    """A per-run metrics file, checked for the keys the report reads (JSONFormatError naming the file and key)."""
    m = _read_json(path, "a per-run metrics file written by `oar experiment` (delete it to redo the run)")
    for key, kind in (("format", int), ("row", str), ("seed", int), ("config_hash", str), ("result", dict),
                      ("model", dict), ("n_subgraphs", int)):
        if not isinstance(m.get(key), kind):
            raise JSONFormatError(path, key, f"a {kind.__name__} (a metrics file written by `oar experiment`; delete "
                                  "it to redo the run)")
    if not isinstance(m["result"].get("frames"), dict):
        raise JSONFormatError(path, "result.frames", "the evaluated frames")
    return m


def is_finished(work: Path, spec: RunSpec) -> bool:
    path = metrics_path(work, spec.row, spec.seed)
    return path.exists() and read_metrics(path)["config_hash"] == spec.hash


# ----------------------------------------------------------------------------------------------- one run
def best_epoch(history: list) -> int | None:
    """The epoch best.pt was kept at: the first with the highest validation SGCls mR@50 (train's rule)."""
    best, epoch = -1.0, None
    for rec in history:
        score = rec.get("sgcls_mR@50")
        if score is not None and score > best:
            best, epoch = score, rec["epoch"]
    return epoch


def prepare_run_folder(out: Path) -> bool:
    """Whether the run in ``out`` resumes: True when last.pt is there. Without it the folder holds at most what a
    run killed during its first epoch leaves (RUN_PARTIALS), which is removed: there is nothing to resume, and
    train refuses a folder that holds a run. Other files are left alone."""
    if (out / "last.pt").is_file():
        return True
    for name in RUN_PARTIALS:
        (out / name).unlink(missing_ok=True)
    return False


def execute(work: str, spec: RunSpec, threads: int, progress: bool) -> dict:
    """Train (resuming from last.pt when there is one) and evaluate one run, then write its metrics file.
    Returns {"key", "seconds"}. Runs in this process, or in a worker process with --parallel."""
    from oar_model import ModelConfig
    from pipelines.evaluate import GEORULE_SUFFIX, EvaluateConfig
    from pipelines.evaluate import run as evaluate
    from pipelines.train import TrainConfig
    from pipelines.train import run as train

    t0 = time.perf_counter()
    work_p = Path(work)
    out = run_dir(work_p, spec)
    resume = prepare_run_folder(out)
    shards = str(work_p / "shards")
    train_cfg = TrainConfig(shards=shards, out=str(out), resume=resume, threads=threads, progress=progress,
                            **spec.train)
    trained = train(train_cfg, ModelConfig(**spec.model))
    t1 = time.perf_counter()
    ev = spec.evaluate
    ckpt = str(out / "best.pt")
    res = evaluate(EvaluateConfig(checkpoints=(ckpt,), shards=shards, split=ev["split"], frames=tuple(ev["frames"]),
                                  dense=ev["dense"], dense_step=ev["dense_step"], georule=ev["georule"], out=None,
                                  threads=threads, progress=progress))
    entry = res["checkpoints"][ckpt]
    rule = res["checkpoints"].get(ckpt + GEORULE_SUFFIX)
    switches = {k: spec.model[k] for k in ("encoder", "specialize", "oage", "shared_relation_gnn", "lambda_orth",
                                           "lambda_aux")}
    record = {"format": FORMAT, "row": spec.row, "seed": spec.seed, "config_hash": spec.hash, "config": spec.config,
              "split": res["split"], "n_subgraphs": res["n_subgraphs"], "frames": res["frames"],
              "dense_angles": res["dense_angles"], "model": entry["model"] | switches,
              "result": {k: entry[k] for k in ("frames", "delta", "dense") if k in entry},
              "georule": None if rule is None else {k: rule[k] for k in ("frames", "delta")},
              "train": {"epochs": spec.train["epochs"], "best_epoch": best_epoch(trained["history"]),
                        "best_sgcls_mR@50": trained["best_sgcls_mR@50"],
                        "epoch_seconds": sum(r.get("seconds", 0.0) for r in trained["history"]),
                        "resumed": resume, "wall_s": t1 - t0},
              "evaluate": {"wall_s": time.perf_counter() - t1}, "run_dir": str(out.relative_to(work_p))}
    path = metrics_path(work_p, spec.row, spec.seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text(path, json.dumps(record, indent=1, allow_nan=False))
    return {"key": spec.key, "seconds": time.perf_counter() - t0}


def _execute_in_worker(work: str, spec: RunSpec, threads: int) -> dict:
    from pipelines.memory import keep_freed_memory
    from pipelines.threads import passive_wait_env

    passive_wait_env()
    keep_freed_memory()
    return execute(work, spec, threads, False)


def run_all(work: Path, todo: list[RunSpec], cfg: ExperimentConfig, plan: Plan, counts: dict, progress: Progress,
            threads: int) -> None:
    """The runs of ``todo``: one after another in this process, or ``cfg.parallel`` at once in worker processes
    (longest first). A failing run stops the experiment after the runs already started have ended."""
    predicted = {s.key: predicted_seconds(plan, s, counts["train"], counts["validation"], threads) for s in todo}
    left = sum(predicted.values())

    def started(k: int, spec: RunSpec) -> None:
        say(f"run {k} of {progress.total}: {spec.key} ({spec.train['epochs']} epochs, "
            f"{spec.train.get('augment', 'none')} augmentation); about {fmt_duration(progress.left(left))} left")

    def ended(spec: RunSpec, seconds: float) -> None:
        nonlocal left
        left -= predicted[spec.key]
        progress.finished(predicted[spec.key], seconds)
        say(f"finished {spec.key} in {fmt_duration(seconds)} ({progress.done} of {progress.total} done); "
            f"about {fmt_duration(progress.left(left))} left")

    if cfg.parallel == 1:
        for spec in todo:
            started(progress.done + 1, spec)
            ended(spec, execute(str(work), spec, threads, cfg.progress)["seconds"])
        return
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    queue = sorted(todo, key=lambda s: -predicted[s.key])
    failure = None
    with ProcessPoolExecutor(max_workers=cfg.parallel, mp_context=multiprocessing.get_context("spawn")) as pool:
        running = {}
        k = progress.done
        while queue or running:
            while queue and len(running) < cfg.parallel and failure is None:
                spec = queue.pop(0)
                k += 1
                started(k, spec)
                running[pool.submit(_execute_in_worker, str(work), spec, threads)] = spec
            if not running:
                break
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for fut in done:
                spec = running.pop(fut)
                try:
                    ended(spec, fut.result()["seconds"])
                except Exception as e:  # noqa: BLE001  reported once the started runs have ended
                    say(f"{spec.key} failed: {e}")
                    failure = failure or e
            if failure is not None:
                queue.clear()
    if failure is not None:
        raise failure


# ----------------------------------------------------------------------------------------------- the command
PATH_NAMES = {"--work": "WORK", "--rscan": "RSCAN", "--ssg": "SSG"}


def portable(command: str) -> str:
    """A recorded command as published: absolute paths after --work / --rscan / --ssg become WORK / RSCAN / SSG
    (they name one machine's folders; relative ones are kept)."""
    words = command.split(" ")
    for i, word in enumerate(words[:-1]):
        if word in PATH_NAMES and os.path.isabs(words[i + 1]):
            words[i + 1] = PATH_NAMES[word]
    return " ".join(words)


def command_line(cfg: ExperimentConfig) -> str:
    """The `oar experiment` command that reproduces this invocation (paths as given)."""
    parts = ["oar experiment"]
    if cfg.rscan is not None:
        parts += [f"--rscan {cfg.rscan}", f"--ssg {cfg.ssg}"]
    parts += [f"--work {cfg.work}", f"--plan {cfg.plan}", f"--scale {cfg.scale}"]
    if cfg.seeds is not None:
        parts.append("--seeds " + ",".join(map(str, cfg.seeds)))
    if cfg.only:
        parts.append("--only " + ",".join(cfg.only))
    if cfg.parallel != 1:
        parts.append(f"--parallel {cfg.parallel}")
    if cfg.precision != "fp32":
        parts.append(f"--precision {cfg.precision}")
    return " ".join(parts)


def run(cfg: ExperimentConfig) -> dict:
    """Prepare the data once, run every unfinished run of the selected rows, then write WORK/report.

    Returns {"runs": [keys], "ran": [keys], "skipped": [keys], "report": report()'s result}."""
    from pipelines.threads import usable_cpus

    plan = load_plan(cfg.plan)
    scale = plan.scales[cfg.scale]
    rows = selected_rows(plan, scale, cfg.only)
    seeds = cfg.seeds or scale.seeds
    work = Path(cfg.work)
    bench = benchmark_spec(plan, scale, cfg)
    rec = read_record(work)
    check_work(work, rec, plan, cfg, bench)
    if cfg.precision != "fp32":  # refused here, not in every run
        from pipelines.device import resolve_device
        from pipelines.precision import check_precision

        check_precision(cfg.precision, resolve_device("auto"))
    ahead = projected(cfg)
    say(f"plan {plan.name}, scale {scale.name}: {ahead['runs']} runs, projected {fmt_duration(ahead['seconds'])} "
        f"({cfg.parallel} at a time) on about {ahead['subgraphs']['train']} train / "
        f"{ahead['subgraphs']['validation']} validation sub-graphs, by the plan's measured times"
        f"{f'; {scale.note}' if scale.note else ''}")
    work.mkdir(parents=True, exist_ok=True)
    total_threads = cfg.threads or usable_cpus()
    threads = max(1, total_threads // cfg.parallel)
    manifest = prepare_data(work, plan, bench, cfg, jobs=max(1, min(total_threads, 2)))
    counts, points = split_counts(manifest), manifest["config"]["points"]
    rec = rec or {"format": FORMAT, "plan": plan.name, "scale": cfg.scale, "benchmark": bench, "runs": {},
                  "rows": {}, "commands": []}
    if cfg.precision != "fp32":  # absent: fp32, as in work folders from before the option
        rec["precision"] = cfg.precision
    for row in rows:
        rec["rows"][row.name] = sorted(set(rec["rows"].get(row.name, [])) | set(row_seeds(row, seeds)))
    rec["rows"] = {n: v for n, v in rec["rows"].items() if n in plan.rows}
    vocab, data = manifest_vocabulary(manifest), shards_fingerprint(manifest)
    # Every recorded run's hash under the plan as it is now, so that the report shows only runs of this plan.
    recorded = plan_runs(plan, scale, [(plan.rows[n], tuple(v)) for n, v in rec["rows"].items()], vocab, points, data,
                         cfg.precision)
    specs = plan_runs(plan, scale, [(r, row_seeds(r, seeds)) for r in rows], vocab, points, data, cfg.precision)
    rec |= {"plan_data": json_safe(plan.data), "plan_file": plan.path.name, "runs": {s.key: s.hash for s in recorded},
            "shards": {"fingerprint": data, "subgraphs": counts, "points": points},
            "make_samples": make_command(plan, bench)}
    if command_line(cfg) not in rec["commands"]:
        rec["commands"].append(command_line(cfg))
    write_text(work / "experiment.json", json.dumps(rec, indent=1, allow_nan=False))
    done = [s for s in specs if is_finished(work, s)]
    todo = [s for s in specs if s not in done]
    predicted = sum(predicted_seconds(plan, s, counts["train"], counts["validation"], threads) for s in todo)
    say(f"{len(specs)} runs ({counts['train']} train / {counts['validation']} validation sub-graphs, "
        f"{scale.epochs} epochs): {len(done)} finished (skipped), {len(todo)} to run, about "
        f"{fmt_duration(predicted / cfg.parallel)} ({cfg.parallel} at a time, {threads} thread(s) each)")
    for s in done:
        say(f"skipped {s.key}: finished ({metrics_path(work, s.row, s.seed).relative_to(work)})")
    run_all(work, todo, cfg, plan, counts, Progress(len(specs), len(done), cfg.parallel), threads)
    result = report(str(work), str(work / "report"))
    return {"runs": [s.key for s in specs], "ran": [s.key for s in todo], "skipped": [s.key for s in done],
            "report": result}


def json_safe(value):
    """TOML's nan (a number the paper does not publish) as None, recursively: experiment.json is strict JSON."""
    if isinstance(value, float) and math.isnan(value):
        return None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list):
        return [json_safe(v) for v in value]
    return value


def projected(cfg: ExperimentConfig) -> dict:
    """The plan's time for cfg's scale, rows, seeds and --parallel without running anything: from the scale's
    expected sub-graph counts and the plan's measured times (what `--scale full` prints before it starts).
    {"runs", "subgraphs", "prepare_s", "runs_s": the runs' seconds, "seconds": the total}."""
    from oar_data.vocab import bundled_vocabulary
    from pipelines.threads import usable_cpus

    plan = load_plan(cfg.plan)
    scale = plan.scales[cfg.scale]
    rows = selected_rows(plan, scale, cfg.only)
    seeds = cfg.seeds or scale.seeds
    counts = {"train": int(scale.expect.get("train", 0)), "validation": int(scale.expect.get("validation", 0))}
    specs = plan_runs(plan, scale, [(r, row_seeds(r, seeds)) for r in rows], bundled_vocabulary(), plan.points, "-")
    threads = max(1, (cfg.threads or usable_cpus()) // cfg.parallel)
    runs_s = sum(predicted_seconds(plan, s, counts["train"], counts["validation"], threads) for s in specs)
    prepare = prepare_seconds(plan, scale) if cfg.rscan is None else 0.0
    return {"runs": len(specs), "subgraphs": counts, "prepare_s": prepare, "runs_s": runs_s,
            "seconds": prepare + runs_s / cfg.parallel}


# ----------------------------------------------------------------------------------------------- the report
def collect(work: Path, rec: dict) -> tuple[dict, list[str]]:
    """{row: [metrics of its finished runs, by seed]} for the rows of the record; and the runs not finished.

    A derived row's entries are its source runs' GeoRule entries."""
    rows = rec["plan_data"].get("rows", {})
    finished, missing = {}, []
    for row, seeds in rec["rows"].items():
        source = rows.get(row, {}).get("derive") or row
        got = []
        for seed in seeds:
            key = f"{source}/seed{seed}"
            path = metrics_path(work, source, seed)
            m = read_metrics(path) if key in rec["runs"] and path.exists() else None
            if m is not None and m["config_hash"] == rec["runs"][key]:
                if source != row:
                    if m.get("georule") is None:
                        raise JSONFormatError(path, "georule", f"GeoRule-Hybrid metrics (row {row} derives from it)")
                    m = m | {"result": m["georule"], "row": row}
                got.append(m)
            else:
                missing.append(f"{row}/seed{seed}")
        if got:
            finished[row] = got
    return finished, missing


def group_of(row: str, label: str, runs: list[dict]) -> dict:
    """evaluate's seed-group shape (members, seeds, model, n, mean, std) for one row's runs."""
    from pipelines.evaluate import aggregate

    return {"members": [m.get("run_dir", m["row"]) for m in runs], "seeds": [m["seed"] for m in runs],
            "model": runs[0]["model"], "georule": False, "n": len(runs), "label": label,
            **aggregate([m["result"] for m in runs])}


def result_for(groups: dict, runs: dict, names: list[str]) -> dict:
    """An evaluate-shaped result of the named rows (what the evaluate_report tables and plots take)."""
    first = next(iter(runs.values()))[0]
    return {"split": first.get("split", "validation"), "n_subgraphs": first["n_subgraphs"], "shards": "shards",
            "frames": [int(f) for f in first["result"]["frames"]], "dense_angles": first.get("dense_angles", []),
            "groups": {n: groups[n] for n in names if n in groups}}


def summary(scale: str, groups: dict) -> dict:
    """docs/results/summary.json: per row its seeds and, per frame, PredCls R@50 mean and std, Observer-Dependent
    and -Independent mR@50 and SGCls mR@50 (percent, means over seeds; std null for one seed)."""
    out = {}
    for name, g in groups.items():
        frames = {}
        for t, m in g["mean"]["frames"].items():
            s = g["std"]["frames"][t]
            frames[t] = {"predcls_R@50": m["predcls"]["R@50"], "predcls_R@50_std": s["predcls"]["R@50"],
                         "dep_mR@50": m["dep_mR@50"], "ind_mR@50": m["ind_mR@50"], "sgcls_mR@50": m["sgcls"]["mR@50"]}
        out[name] = {"seeds": g["seeds"], "frames": frames}
    return {"scale": scale, "rows": out}


def _nan_to_none(values: list) -> list:
    return [None if v is None or (isinstance(v, float) and math.isnan(v)) else v for v in values]


def _cell(mean, std=None, digits: int = 1) -> str:
    if mean is None:
        return "–"
    return f"{mean:.{digits}f}" + (f" ± {std:.{digits}f}" if std is not None else "")


def _signed(v) -> str:
    return "–" if v is None else f"{v:+.1f}".replace("-", "−")


def _md(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows])


TABLE1 = (("object", "R@1"), ("object", "R@5"), ("predicate", "R@1"), ("predicate", "R@3"), ("triplet", "R@50"),
          ("triplet", "R@100"))
TABLE1_HEAD = ["Object R@1", "Object R@5", "Predicate R@1", "Predicate R@3", "Triplet R@50", "Triplet R@100"]
TABLE2 = tuple((fam, f"{kind}@{k}") for fam in ("sgcls", "predcls") for kind in ("R", "mR") for k in (20, 50, 100))
TABLE3_KEYS = ("R@50", "dep_mR@50", "ind_mR@50")
TABLE3_NAMES = ("Overall R@50", "Observer-Dependent mR@50", "Observer-Independent mR@50")


def table_values(g: dict, table: int, part: str, ref: str = "0") -> list:
    """One row of a table as numbers (mean or std), in the column order of the table's published values."""
    from pipelines.evaluate_report import table4_values

    frames = g[part]["frames"]
    if table == 1:
        return [frames[ref][fam].get(k) for fam, k in TABLE1]
    if table == 2:
        return [frames[ref][fam].get(k) for fam, k in TABLE2]
    if table == 3:
        return [(frames[t]["predcls"]["R@50"] if key == "R@50" else frames[t][key]) if t in frames else None
                for key in TABLE3_KEYS for t in FRAMES]
    return table4_values({"frames": [int(ref)]}, g, part)


def published_row(plan_data: dict, table: int, row: str) -> dict | None:
    """{"name", "values"} the paper publishes for ``row`` in ``table`` (NaN -> None), or None."""
    entry = plan_data.get("published", {}).get(f"table{table}", {}).get(row)
    if not isinstance(entry, dict):
        return None
    return {"name": entry.get("name", row), "values": _nan_to_none(list(entry.get("values", [])))}


def markdown_table(table: int, groups: dict, plan_data: dict) -> str:
    """Our rows (mean ± std over seeds) with the paper's published numbers for the same rows beneath them."""
    from pipelines.evaluate_report import TABLE4_COLUMNS, switches

    source = plan_data.get("published", {}).get("source", "the paper")
    if table == 1:
        head = TABLE1_HEAD
    elif table == 2:
        head = [f"{fam} {kind}@20/50/100" for fam in ("SGCls", "PredCls") for kind in ("R", "mR")]
    elif table == 3:
        head = [f"{name} {t}°" + ("" if t == "0" else " (Δ)") for name in ("R@50", "dep mR@50", "ind mR@50")
                for t in FRAMES]
    else:
        head = ["FSOE", "Spec.", "OAGE", *TABLE4_COLUMNS]
    digits = [2, 2, 2, 2, 2, 2] if table == 1 else [2, 2, 1, 1, 1, 1, 1, 1, 2] if table == 4 else None

    def cells(mean: list, std: list | None) -> list[str]:
        std = std or [None] * len(mean)
        if table == 2:
            return ["/".join(_cell(mean[i + j], std[i + j]) for j in range(3)) for i in range(0, 12, 3)]
        if table == 3:
            out = []
            for i in range(0, 12, 4):
                base = mean[i]
                for j in range(4):
                    v = mean[i + j]
                    delta = "" if j == 0 else f" ({_signed(None if v is None or base is None else v - base)})"
                    out.append(_cell(v, std[i + j]) + delta)
            return out
        return [_cell(m, s, d) for m, s, d in zip(mean, std, digits)]

    rows = []
    for name, g in groups.items():
        pre = switches(g["model"]) if table == 4 else []
        rows.append([f"`{name}` ({g['n']} seed{'s' if g['n'] > 1 else ''})", *pre,
                     *cells(table_values(g, table, "mean"), table_values(g, table, "std") if g["n"] > 1 else None)])
        pub = published_row(plan_data, table, name)
        if pub is not None:
            values = (pub["values"] + [None] * len(head))[:len(head) - len(pre)] if table != 2 else pub["values"]
            rows.append([f"↳ {source}: {pub['name']}", *[""] * len(pre), *cells(values, None)])
    return _md(["row", *head], rows)


def plot_for(table: int, groups: dict, plan_data: dict, path: Path) -> None:
    """The table's picture: Table 3 per frame (evaluate_report.plot_frames), the others as grouped bars
    (evaluate_report.plot_table); the paper's numbers for the same rows as markers."""
    from pipelines.evaluate_report import TABLE4_COLUMNS, plot_frames, plot_table

    def ref(name: str) -> list | None:
        pub = published_row(plan_data, table, name)
        return None if pub is None else pub["values"]

    if table == 3:
        series = {n: {k: list(zip(table_values(g, 3, "mean")[i * 4:i * 4 + 4],
                                  table_values(g, 3, "std")[i * 4:i * 4 + 4])) for i, k in enumerate(TABLE3_KEYS)}
                  for n, g in groups.items()}
        reference = {n: {k: ref(n)[i * 4:i * 4 + 4] for i, k in enumerate(TABLE3_KEYS)} for n in groups if ref(n)}
        plot_frames(path, list(FRAMES), [(k, f"PredCls {n}") for k, n in zip(TABLE3_KEYS, TABLE3_NAMES)], series,
                    reference)
        return
    columns = {1: TABLE1_HEAD, 2: [f"{'SGCls' if fam == 'sgcls' else 'PredCls'} {k}" for fam, k in TABLE2],
               4: list(TABLE4_COLUMNS)}[table]
    series = {n: list(zip(table_values(g, table, "mean"), table_values(g, table, "std"))) for n, g in groups.items()}
    plot_table(path, f"Table {table}", columns, series, {n: ref(n) for n in groups if ref(n)})


TABLE_TITLES = {1: "Table 1: standard 3DSGG (reference frame)",
                2: "Table 2: SGCls and PredCls with graph constraint (reference frame)",
                3: "Table 3: PredCls under cardinal observer-frame reorientation",
                4: "Table 4: ablation of components"}


def report(work: str, out: str) -> dict:
    """Tables 1-4 (text and markdown beside the paper's numbers), one PNG per table, the dense sweep plot,
    summary.json and copies of the per-run metrics files, from WORK/experiment.json and WORK/metrics alone.

    Writes OUT/results.md and OUT/results/{summary.json, tables.txt, table1..4.png, dense.png, runs/*.json}; the
    text of OUT/results-reading.md (the reading of the numbers, written by hand), if there, ends results.md.
    Returns {"rows", "missing", "files"}."""
    from pipelines.evaluate_report import plot_dense, table1, table2, table3, table4, table_dense

    work_p, out_p = Path(work), Path(out)
    rec = read_record(work_p)
    if rec is None:
        raise MissingFileError(work_p / "experiment.json", "experiment record",
                               "a work folder of `oar experiment` (it writes experiment.json first)")
    runs, missing = collect(work_p, rec)
    if not runs:
        raise ValueError(f"{work_p / 'metrics'}: no finished run of {', '.join(rec['rows'])}; expected at least one "
                         "(run `oar experiment` first)")
    plan_rows = rec["plan_data"].get("rows", {})
    order = [n for n in plan_rows if n in runs]
    groups = {n: group_of(n, plan_rows[n].get("label", n), runs[n]) for n in order}
    res_dir = out_p / "results"
    res_dir.mkdir(parents=True, exist_ok=True)
    files = []
    texts = []
    md = [f"# Results: the paper's Tables 1-4 with `oar experiment` ({rec['scale']} scale)", "",
          "Reproduce with:", "", "```bash", *map(portable, rec["commands"]), "```", "",
          f"Benchmark: `{rec.get('make_samples', '')}`, then `oar preprocess` ({rec['shards']['points']} points per "
          f"object): {rec['shards']['subgraphs']['train']} train / {rec['shards']['subgraphs']['validation']} "
          "validation sub-graphs. Every number is on the validation split, in percent, mean ± sample std over the "
          "seeds. Published numbers are from the paper (OAR, ICCV 2025) on real 3DSSG, beside the row that stands "
          "in for the paper's row; they are a reference for the shape of the results, not a target.", ""]
    if rec.get("precision", "fp32") != "fp32":
        md += [f"Every training ran its forward in {rec['precision']} (`--precision {rec['precision']}`); "
               "evaluation in fp32.", ""]
    render = {1: table1, 2: table2, 3: table3, 4: table4}
    for table in TABLES:
        names = [n for n in order if table in plan_rows[n].get("tables", [])]
        if not names:
            continue
        result = result_for(groups, runs, names)
        texts.append(render[table](result))
        png = res_dir / f"table{table}.png"
        plot_for(table, result["groups"], rec["plan_data"], png)
        files.append(png)
        md += [f"## {TABLE_TITLES[table]}", "", markdown_table(table, result["groups"], rec["plan_data"]), "",
               f"![{TABLE_TITLES[table]}](results/{png.name})", ""]
    dense = [n for n in order if plan_rows[n].get("dense") and runs[n][0]["result"].get("dense")]
    if dense:
        result = result_for(groups, runs, dense)
        texts.append(table_dense(result))
        plot_dense(result, res_dir / "dense.png")
        files.append(res_dir / "dense.png")
        md += ["## Dense sweep: observer-independent PredCls every 30°", "",
               "![dense sweep](results/dense.png)", ""]
    md += ["## Rows", ""] + [f"- `{n}`: {plan_rows[n].get('label', n)}; seeds {groups[n]['seeds']}" for n in order]
    if missing:
        md += ["", f"Not finished yet (not in the tables): {', '.join(missing)}."]
    reading = out_p / READING
    if reading.is_file():  # written by hand, kept across reports: what the numbers say
        md += ["", reading.read_text(encoding="utf-8").strip()]
    write_text(res_dir / "tables.txt", "\n\n".join(texts) + "\n")
    write_text(res_dir / "summary.json", json.dumps(summary(rec["scale"], groups), indent=1, allow_nan=False))
    (res_dir / "runs").mkdir(exist_ok=True)
    for name in order:
        for m in runs[name]:
            src = metrics_path(work_p, plan_rows[name].get("derive") or name, m["seed"])
            dst = res_dir / "runs" / f"{src.parent.name}-{src.stem}.json"
            write_text(dst, src.read_text(encoding="utf-8"))
    write_text(res_dir / "experiment.json", json.dumps(published_record(rec), indent=1, allow_nan=False))
    write_text(out_p / "results.md", "\n".join(md) + "\n")
    files += [res_dir / "tables.txt", res_dir / "summary.json", res_dir / "experiment.json", out_p / "results.md"]
    return {"rows": order, "missing": missing, "files": [str(f) for f in files]}


def published_record(rec: dict) -> dict:
    """WORK/experiment.json as published: commands and dataset folders without this machine's paths."""
    bench = dict(rec["benchmark"])
    for key, name in (("rscan", "RSCAN"), ("ssg", "SSG")):
        if key in bench:
            bench[key] = name
    return rec | {"commands": [portable(c) for c in rec["commands"]], "benchmark": bench}


def restore(published: str, work: str) -> list[str]:
    """Start WORK from a published report (OUT/results: experiment.json and runs/ROW-seedN.json), so that
    `oar experiment --work WORK` on any machine regenerates the benchmark, skips the published runs (their hashes
    still match when the shards come out the same) and runs only what is missing. Returns the restored run keys."""
    src, dst = Path(published), Path(work)
    if read_record(dst) is not None:
        raise ValueError(f"{dst / 'experiment.json'}: already there; expected a new work folder to restore into")
    rec = read_record(src)
    if rec is None:
        raise MissingFileError(src / "experiment.json", "published experiment record",
                               "OUT/results/experiment.json, written by `oar experiment --report WORK --out OUT`")
    keys = []
    for f in sorted((src / "runs").glob("*-seed*.json")):
        row, seed = f.stem.rsplit("-", 1)
        check_scan_id(f, "row", row)  # a name, never a path
        if not seed[4:].isdigit():
            raise ValueError(f"{f}: file name {f.name!r}; expected ROW-seedN.json")
        (dst / "metrics" / row).mkdir(parents=True, exist_ok=True)
        write_text(dst / "metrics" / row / f"{seed}.json", f.read_text(encoding="utf-8"))
        keys.append(f"{row}/{seed}")
    dst.mkdir(parents=True, exist_ok=True)
    write_text(dst / "experiment.json", json.dumps(rec, indent=1, allow_nan=False))
    return keys


def main(argv: list[str] | None = None) -> int:
    """`python -m pipelines.experiment --project SCALE [--plan P] [--parallel N]`: print a scale's projected time.
    `python -m pipelines.experiment --restore docs/results --work WORK`: continue a published run elsewhere."""
    import argparse

    ap = argparse.ArgumentParser(description=main.__doc__)
    ap.add_argument("--project", choices=SCALES)
    ap.add_argument("--plan", default="paper")
    ap.add_argument("--parallel", type=int, default=1)
    ap.add_argument("--restore", metavar="RESULTS", help="start --work from a published OUT/results folder")
    ap.add_argument("--work", help="the work folder --restore writes")
    a = ap.parse_args(argv)
    if a.restore:
        if not a.work:
            ap.error("--restore needs --work")
        keys = restore(a.restore, a.work)
        print(f"restored {len(keys)} finished runs into {a.work}; continue with oar experiment --work {a.work} ...")
        return 0
    if not a.project:
        ap.error("expected --project SCALE or --restore RESULTS --work WORK")
    p = projected(ExperimentConfig(work="-", plan=a.plan, scale=a.project, parallel=a.parallel))
    print(f"{a.project}: {p['runs']} runs on {p['subgraphs']['train']} train / {p['subgraphs']['validation']} "
          f"validation sub-graphs: about {fmt_duration(p['seconds'])} ({fmt_duration(p['prepare_s'])} to prepare "
          f"the data, {fmt_duration(p['runs_s'])} of runs, {a.parallel} at a time)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
