"""The work folder of `oar experiment` (see pipelines/experiment/__init__.py for its layout): its record
(experiment.json), the prepared data, the per-run metrics files and run folders, and whether a run is finished."""
from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

from oar_data.atomic import write_json
from oar_data.errors import FolderError, JSONFormatError
from oar_data.jsonio import load_json
from oar_data.layout import (
    BENCHMARK_DIR,
    BENCHMARK_STAMP,
    MANIFEST,
    METRICS_DIR,
    PREPARED_STAMP,
    PRETRAIN_DIR,
    RECORD_FILE,
    REPORT_DIR,
    RSCAN_DIR,
    RUNS_DIR,
    SHARDS_DIR,
    SSG_DIR,
    metrics_file,
    run_folder_name,
)
from pipelines.experiment.estimates import announce
from pipelines.experiment.plan import ExperimentPlan, Scale, check_row_name
from pipelines.experiment.runs import RunSpec

if TYPE_CHECKING:
    from pipelines.experiment.config import ExperimentConfig

FORMAT = 1
# The work folder's entries, in the order of its layout (their names in oar_data.layout).
FOLDERS = (BENCHMARK_DIR, SHARDS_DIR, PRETRAIN_DIR, RUNS_DIR, METRICS_DIR, REPORT_DIR)


def _read_json(path: Path, what: str) -> dict:
    try:
        value = load_json(path)
    except JSONFormatError as e:
        raise JSONFormatError(path, f"JSON {e.item}", f"{what} ({e.expected})") from None
    if not isinstance(value, dict):
        raise JSONFormatError(path, "top level", f"{what} (an object)")
    return value


def read_record(work: Path) -> dict | None:
    path = work / RECORD_FILE
    if not path.exists():
        return None
    rec = _read_json(path, "the record of an oar experiment work folder")
    for key, kind in (("format", int), ("plan", str), ("scale", str), ("plan_data", dict), ("runs", dict),
                      ("rows", dict), ("benchmark", dict), ("commands", list)):
        if not isinstance(rec.get(key), kind):
            raise JSONFormatError(path, key, f"a {kind.__name__} as `oar experiment` writes it")
    # The report and a restored folder build paths from these names (a record may come from a publication).
    plan_rows = rec["plan_data"].get("rows", {})
    plan_rows = plan_rows if isinstance(plan_rows, dict) else {}
    derived = [t["derive"] for t in plan_rows.values() if isinstance(t, dict) and "derive" in t]
    for name in [*rec["rows"], *plan_rows, *derived]:
        check_row_name(path, name, JSONFormatError)
    return rec


def check_work(work: Path, rec: dict | None, plan: ExperimentPlan, cfg: ExperimentConfig, benchmark: dict) -> None:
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
            raise ValueError(f"{work / RECORD_FILE}: {what} {theirs!r}; expected {mine!r} (a work folder holds "
                             "one plan at one scale on one benchmark, trained at one precision: choose another --work)")


def benchmark_spec(plan: ExperimentPlan, scale: Scale, cfg: ExperimentConfig) -> dict:
    if cfg.rscan is not None:
        return {"kind": "dataset", "rscan": str(Path(cfg.rscan).resolve()), "ssg": str(Path(cfg.ssg).resolve())}
    seed = scale.seed if cfg.benchmark_seed is None else cfg.benchmark_seed
    # rule_labels and generator only where set: the benchmarks of earlier work folders keep their spec (and data).
    return {"kind": "generated", "scans": scale.scans, "seed": seed, "density": scale.density} \
        | ({"rule_labels": True} if scale.rule_labels else {}) \
        | ({"generator": scale.generator} if scale.generator != 1 else {})


def make_command(plan: ExperimentPlan, bench: dict, out: str = f"WORK/{BENCHMARK_DIR}") -> str:
    if bench["kind"] != "generated":
        return f"(the dataset at --rscan {bench['rscan']} --ssg {bench['ssg']})"
    return plan.command.format(out=out, scans=bench["scans"], seed=bench["seed"], density=bench["density"],
                               generator=bench.get("generator", 1)) \
        + ("" if bench.get("rule_labels") else " --no-rule-labels")


def prepare_data(work: Path, plan: ExperimentPlan, bench: dict, cfg: ExperimentConfig, jobs: int) -> dict:
    """Generate the benchmark (unless a dataset is given) and preprocess it, each once; returns the manifest."""
    from oar_data.manifest import read_manifest
    from pipelines.preprocess import PreprocessConfig
    from pipelines.preprocess import run as preprocess

    stamp, shards, benchmark = work / PREPARED_STAMP, work / SHARDS_DIR, work / BENCHMARK_DIR
    want = {"benchmark": bench, "points": plan.points}
    if stamp.exists() and (shards / MANIFEST).exists() and \
            _read_json(stamp, "the data stamp of oar experiment").get("prepared") == want:
        return read_manifest(shards)
    if bench["kind"] == "generated":
        rscan, ssg = benchmark / RSCAN_DIR, benchmark / SSG_DIR
        made = benchmark / BENCHMARK_STAMP
        if not made.exists() or _read_json(made, "the benchmark stamp of oar experiment") != bench:
            from oar_samplegen import SampleConfig
            from pipelines.make_samples import run as make_samples

            announce(f"generating the benchmark: {make_command(plan, bench, str(benchmark))}")
            made.unlink(missing_ok=True)
            make_samples(SampleConfig(out=str(benchmark), scans=bench["scans"], seed=bench["seed"],
                                      density=bench["density"], rule_labels=bench.get("rule_labels", False),
                                      generator=bench.get("generator", 1),
                                      overwrite=True, progress=cfg.progress))
            write_json(made, bench)
    else:
        rscan, ssg = Path(bench["rscan"]), Path(bench["ssg"])
    announce(f"preprocessing into {shards} ({plan.points} points per object)")
    preprocess(PreprocessConfig(rscan=str(rscan), ssg=str(ssg), out=str(shards), points=plan.points,
                                jobs=jobs, progress=cfg.progress))
    write_json(stamp, {"prepared": want})
    return read_manifest(shards)


def split_counts(manifest: dict) -> dict:
    return {split: sum(s["split_counts"].get(split, 0) for s in manifest["shards"])
            for split in ("train", "validation")}


def metrics_path(work: Path, row: str, seed: int) -> Path:
    return work / METRICS_DIR / _component(work / METRICS_DIR, row) / metrics_file(seed)


def run_dir(work: Path, spec: RunSpec) -> Path:
    return work / RUNS_DIR / _component(work / RUNS_DIR, spec.row) / run_folder_name(spec.seed, spec.hash)


def _component(folder: Path, row: str) -> str:
    """``row`` (checked when the plan or record was read) once more where it becomes a path: every path built from
    a row name is built here, so none leaves the work folder whichever process or record it came from."""
    return check_row_name(folder, row, FolderError)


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



def json_safe(value):
    """TOML's nan (a number the paper does not publish) as None, recursively: experiment.json is strict JSON."""
    if isinstance(value, float) and math.isnan(value):
        return None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list):
        return [json_safe(v) for v in value]
    return value

