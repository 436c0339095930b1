"""The plan (experiments/<plan>.toml) as data: one Row per table row (its ModelConfig / TrainConfig switches, how
many seeds, the tables it feeds, its evaluation options), one Scale per benchmark size, the measured [timing] and
the paper's [published] numbers. ``load_plan`` checks every key and names the one that is wrong (PlanError)."""
from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass
from pathlib import Path

from oar_data.errors import MissingFileError, OARError
from oar_data.ids import is_scan_id
from oar_data.registry import SCALES
from oar_samplegen.config import GENERATORS

PLANS = Path(__file__).resolve().parents[2] / "experiments"
# The paper's Tables 1-4, and table 5 (not the paper's): pretraining and label scarcity (report.PRETRAINING_COLUMNS).
TABLES = (1, 2, 3, 4, 5)
# ModelConfig fields a plan row may set (the others come from the shards: vocabulary, points; or are not switches).
MODEL_SWITCHES = ("encoder", "specialize", "oage", "shared_relation_gnn", "lambda_obj", "lambda_rel", "lambda_orth",
                  "lambda_aux", "beta", "bce_reduction", "hidden", "dropout", "dep_head")
# TrainConfig fields a plan row may set (epochs, lr and warm-up belong to the scale; a row with train_fraction F
# trains 1/F times them, see runs.plan_runs).
TRAIN_SWITCHES = ("augment", "batch_size", "weight_decay", "train_fraction")
# PretrainConfig fields a row's `pretrain` table may set (the epochs belong to the scale: pretrain_epochs).
PRETRAIN_SWITCHES = ("mask_ratio", "seed", "objective", "batch_size", "lr", "weight_decay", "warmup_epochs")


class PlanError(OARError):
    """An experiment plan (TOML) that does not follow the plan schema (see experiments/paper.toml)."""


# A row's name becomes a folder of the work folder (metrics/<row>/, runs/<row>/) and a file name of the report
# (results/runs/<row>-seed<k>.json): one path component that can never leave them (oar_data.ids' form, so ``..``,
# ``/``, an absolute path, NUL and the empty name are all refused).
ROW_NAME_FORM = ("a row name that is one safe path component (it names the folders metrics/<row>/ and runs/<row>/ "
                 "of the work folder): letters, digits, '_', '-', '.', starting with a letter or digit, at most 128 "
                 "characters")


def check_row_name(path: str | Path, name, error: type[OARError] = PlanError) -> str:
    """``name`` if it is a safe row name (ROW_NAME_FORM), else ``error`` naming ``path`` (the plan, or a record
    holding one) and the row."""
    if not is_scan_id(name):
        raise error(path, f"row name {name!r}", ROW_NAME_FORM)
    return name


# ----------------------------------------------------------------------------------------------- the plan
@dataclass(frozen=True)
class Row:
    """One table row: ``model`` / ``train`` switches, the tables it feeds, its evaluation options. ``derive``: the
    row whose checkpoints it evaluates instead of training its own: its GeoRule-Hybrid predictions (``georule`` on
    that row), or, with ``frame_average``, its predictions averaged over the four cardinal turns. ``pretrain``: the
    PretrainConfig switches of the `oar pretrain` its encoder starts from (None: random weights)."""

    name: str
    label: str
    tables: tuple[int, ...]
    model: dict
    train: dict
    max_seeds: int | None = None
    dense: bool = False
    georule: bool = False
    derive: str | None = None
    frame_average: bool = False
    pretrain: dict | None = None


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
    equal_steps: bool = False       # the "(aug)" rows (4 views per item) train a quarter of the epochs
    dense_step: int | None = None   # the dense sweep's step at this scale (None: the benchmark's)
    rule_labels: bool = False       # the generated benchmark holds make-samples' directional labels at every 15°
    pretrain_epochs: int = 10       # epochs of the rows' `oar pretrain` (PretrainConfig's default)
    generator: int = 1              # make-samples' generator version (a plan that names none was made with 1)


@dataclass(frozen=True)
class ExperimentPlan:
    name: str
    path: Path
    data: dict            # the parsed TOML, kept in experiment.json so the report needs nothing else
    points: int
    frames: tuple[int, ...]
    dense_step: int
    command: str          # the make-samples command line, with {out} {scans} {seed} {density} {generator}
    timing: dict          # measured seconds: step_s / predict_s per encoder (the ETA and the projections)
    rows: dict            # name -> Row, in plan order
    scales: dict          # name -> Scale
    published: dict       # table -> {row: {...}}


def plan_path(plan: str) -> Path:
    """``plan``: a name in experiments/ ("paper") or a path to a .toml file."""
    p = Path(plan)
    return p if p.suffix == ".toml" else PLANS / f"{plan}.toml"


def _typed(path: Path, table: dict, key: str, kind, where: str, expected: str, default=dataclasses.MISSING):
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
    values = _typed(path, table, key, list, where, "a list of integers >= 0", default)
    if not all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in values) \
            or len(set(values)) != len(values):
        raise PlanError(path, f"{where}.{key} = {values!r:.60}", "a list of distinct integers >= 0")
    return tuple(values)


def _parse_row(path: Path, name: str, t: dict) -> Row:
    from oar_model import ModelConfig
    from pipelines.pretrain import PretrainConfig
    from pipelines.training.config import TrainConfig

    where = f"rows.{name}"
    if not isinstance(t, dict):
        raise PlanError(path, where, "a table")
    model = _typed(path, t, "model", dict, where, "a table of ModelConfig switches", {})
    train = _typed(path, t, "train", dict, where, "a table of TrainConfig switches", {})
    pretrain = _typed(path, t, "pretrain", dict, where, "a table of PretrainConfig switches", None)
    for key, allowed, what in ((model, MODEL_SWITCHES, "model"), (train, TRAIN_SWITCHES, "train"),
                               (pretrain or {}, PRETRAIN_SWITCHES, "pretrain")):
        bad = sorted(set(key) - set(allowed))
        if bad:
            raise PlanError(path, f"{where}.{what}.{bad[0]}", f"one of {list(allowed)}")
    try:
        ModelConfig(**model)
        TrainConfig(shards="-", out="-", **train)
        if pretrain is not None:
            PretrainConfig(shards="-", out="-", **pretrain)
    except (TypeError, ValueError) as e:
        raise PlanError(path, where, f"valid switches ({e})") from None
    if pretrain is not None and (model.get("encoder", "fsoe") != "fsoe" or "derive" in t):
        raise PlanError(path, f"{where}.pretrain", "a row that trains FSOE (`oar pretrain` pretrains the "
                        "yaw-invariant encoder only; a derived row takes its source's)")
    tables = _int_list(path, t, "tables", where)
    if not set(tables) <= set(TABLES):
        raise PlanError(path, f"{where}.tables = {list(tables)}", f"tables among {list(TABLES)}")
    max_seeds = _typed(path, t, "max_seeds", int, where, "an integer >= 1", None)
    if max_seeds is not None and max_seeds < 1:
        raise PlanError(path, f"{where}.max_seeds = {max_seeds}", "an integer >= 1")
    return Row(name=name, label=_typed(path, t, "label", str, where, "a string", name), tables=tables, model=model,
               train=train, max_seeds=max_seeds, dense=_typed(path, t, "dense", bool, where, "true or false", False),
               georule=_typed(path, t, "georule", bool, where, "true or false", False),
               derive=_typed(path, t, "derive", str, where, "the name of another row", None),
               frame_average=_typed(path, t, "frame_average", bool, where, "true or false", False),
               pretrain=pretrain)


def _parse_scale(path: Path, name: str, t: dict, rows: dict) -> Scale:
    where = f"scales.{name}"
    if not isinstance(t, dict):
        raise PlanError(path, where, "a table")
    scans = _typed(path, t, "scans", int, where, "a number of scans >= 1")
    density = _typed(path, t, "density", (int, float), where, "a density in (0, 4]")
    epochs = _typed(path, t, "epochs", int, where, "an integer >= 1")
    lr = _typed(path, t, "lr", (int, float), where, "a learning rate > 0")
    warmup = _typed(path, t, "warmup_epochs", (int, float), where, "a number of epochs >= 0")
    if scans < 1 or not 0 < density <= 4 or epochs < 1 or not lr > 0 or warmup < 0:
        raise PlanError(path, where, "scans >= 1, 0 < density <= 4, epochs >= 1, lr > 0, warmup_epochs >= 0")
    seeds = _int_list(path, t, "seeds", where)
    if not seeds:
        raise PlanError(path, f"{where}.seeds", "at least one seed")
    names = tuple(_typed(path, t, "rows", list, where, "a list of row names", []))
    unknown = [n for n in names if n not in rows]
    if unknown:
        raise PlanError(path, f"{where}.rows: {unknown[0]!r}", f"a row of the plan ({', '.join(rows)})")
    expect = _typed(path, t, "expect", dict, where, "a table {train = N, validation = N}", {})
    equal_steps = _typed(path, t, "equal_steps", bool, where, "true or false", False)
    if equal_steps and epochs % 4:
        raise PlanError(path, f"{where}.epochs = {epochs}", "a multiple of 4 with equal_steps (the (aug) rows train "
                        "a quarter of them)")
    pretrain_epochs = _typed(path, t, "pretrain_epochs", int, where, "an integer >= 1", 10)
    if pretrain_epochs < 1:
        raise PlanError(path, f"{where}.pretrain_epochs = {pretrain_epochs}", "an integer >= 1")
    generator = _typed(path, t, "generator", int, where, f"a generator version, one of {GENERATORS}", 1)
    if generator not in GENERATORS:
        raise PlanError(path, f"{where}.generator = {generator}", f"one of {GENERATORS}")
    dense_step = _typed(path, t, "dense_step", int, where, "a divisor of 360", None)
    if dense_step is not None and (dense_step < 1 or 360 % dense_step):
        raise PlanError(path, f"{where}.dense_step = {dense_step}", "a divisor of 360")
    return Scale(name=name, scans=scans, seed=_typed(path, t, "seed", int, where, "an integer >= 0"),
                 density=float(density), epochs=epochs, warmup_epochs=float(warmup), lr=float(lr), seeds=seeds,
                 rows=names, expect=expect, note=_typed(path, t, "note", str, where, "a string", ""),
                 equal_steps=equal_steps, dense_step=dense_step,
                 rule_labels=_typed(path, t, "rule_labels", bool, where, "true or false", False),
                 pretrain_epochs=pretrain_epochs, generator=generator)


def load_plan(plan: str) -> ExperimentPlan:
    """Read and check a plan; every problem is a PlanError naming the file and the key."""
    path = plan_path(plan)
    if not path.is_file():
        raise MissingFileError(path, "experiment plan", f"a TOML plan (the plans in {PLANS}: "
                               f"{', '.join(sorted(p.stem for p in PLANS.glob('*.toml')))})")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise PlanError(path, "TOML", f"a valid UTF-8 TOML file ({e})") from None
    bench = _typed(path, data, "benchmark", dict, "plan", "a [benchmark] table")
    raw_rows = _typed(path, data, "rows", dict, "plan", "a [rows.<name>] table per table row")
    rows = {}
    for name, t in raw_rows.items():  # the name first: nothing below may see an unsafe one
        rows[check_row_name(path, name)] = _parse_row(path, name, t)
    for row in rows.values():
        src = rows.get(row.derive) if row.derive else None
        if row.derive and (src is None or src.derive or not (src.georule or row.frame_average)):
            raise PlanError(path, f"rows.{row.name}.derive = {row.derive!r}",
                            "a row that trains its own runs (evaluated with georule = true, or this row with "
                            "frame_average = true)")
    raw_scales = _typed(path, data, "scales", dict, "plan", "[scales.tiny], [scales.small], [scales.full]")
    missing = [s for s in SCALES if s not in raw_scales]
    if missing:
        raise PlanError(path, f"scales.{missing[0]}", "a table (every plan has the scales " f"{', '.join(SCALES)})")
    scales = {name: _parse_scale(path, name, t, rows) for name, t in raw_scales.items()}
    frames = _int_list(path, bench, "frames", "benchmark", [0, 90, 180, 270])
    return ExperimentPlan(
        name=_typed(path, data, "name", str, "plan", "a string", path.stem), path=path, data=data,
        points=_typed(path, bench, "points", int, "benchmark", "points per object, an integer >= 1", 128),
        frames=frames, dense_step=_typed(path, bench, "dense_step", int, "benchmark", "a divisor of 360", 30),
        command=_typed(path, bench, "command", str, "benchmark", "the make-samples command line"),
        timing=_typed(path, data, "timing", dict, "plan", "a [timing] table", {}), rows=rows, scales=scales,
        published=_typed(path, data, "published", dict, "plan", "a [published] table", {}))


def row_seeds(row: Row, seeds: tuple[int, ...], recorded=()) -> tuple[int, ...]:
    """The seeds of ``seeds`` a row runs: all of them, or for a row with max_seeds N those among the first N of the
    seeds the work folder already ``recorded`` for it followed by ``seeds``: N in all, however the calls split them."""
    if not row.max_seeds:
        return seeds
    allowed = list(dict.fromkeys([*sorted(recorded), *seeds]))[:row.max_seeds]
    return tuple(s for s in seeds if s in allowed)


def selected_rows(plan: ExperimentPlan, scale: Scale, only: tuple[str, ...]) -> list[Row]:
    """The rows to run: ``only`` if given, else the scale's, else every row; in plan order."""
    names = only or scale.rows or tuple(plan.rows)
    unknown = [n for n in names if n not in plan.rows]
    if unknown:
        raise ValueError(f"experiment: --only {unknown[0]!r}; expected rows of {plan.path}: {', '.join(plan.rows)}")
    return [r for n, r in plan.rows.items() if n in names]

