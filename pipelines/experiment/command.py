"""`oar experiment`: prepare the data once, run every unfinished run of the selected rows, then report."""
from __future__ import annotations

import json
from pathlib import Path

from oar_data.atomic import check_target, write_text
from oar_data.layout import RECORD_FILE, REPORT_DIR
from pipelines.experiment.config import ExperimentConfig, command_line
from pipelines.experiment.estimates import Progress, announce, fmt_duration, predicted_seconds, projected
from pipelines.experiment.plan import load_plan, row_seeds, selected_rows
from pipelines.experiment.report import report
from pipelines.experiment.runs import manifest_vocabulary, plan_runs, shards_fingerprint
from pipelines.experiment.schedule import run_all
from pipelines.experiment.work import (
    FOLDERS,
    FORMAT,
    benchmark_spec,
    check_work,
    is_finished,
    json_safe,
    make_command,
    metrics_path,
    prepare_data,
    read_record,
    split_counts,
)


def run(cfg: ExperimentConfig) -> dict:
    """Prepare the data once, run every unfinished run of the selected rows, then write WORK/report; WORK is held
    throughout (one `oar experiment` per work folder, no write through a link in it).

    Returns {"runs": [keys], "ran": [keys], "skipped": [keys], "report": report()'s result}."""
    from oar_data.folders import owned_folder

    if Path(cfg.work).exists() and not Path(cfg.work).is_dir():
        raise ValueError(f"{cfg.work}: not a folder; expected a work folder for `oar experiment`")
    with owned_folder(cfg.work, "oar experiment"):
        return run_held(cfg)


def run_held(cfg: ExperimentConfig) -> dict:
    """``run`` with WORK held."""
    from pipelines.common.threads import usable_cpus

    plan = load_plan(cfg.plan)
    scale = plan.scales[cfg.scale]
    rows = selected_rows(plan, scale, cfg.only)
    seeds = cfg.seeds or scale.seeds
    work = Path(cfg.work)
    bench = benchmark_spec(plan, scale, cfg)
    rec = read_record(work)
    check_work(work, rec, plan, cfg, bench)
    # A link under WORK (held) is refused now, not at the first write into it after the data are prepared.
    for sub in FOLDERS:
        check_target(work / sub)
    if cfg.precision != "fp32":  # refused here, not in every run
        from pipelines.common.device import resolve_device
        from pipelines.training.precision import check_precision

        check_precision(cfg.precision, resolve_device("auto"))
    ahead = projected(cfg)
    announce(f"plan {plan.name}, scale {scale.name}: {ahead['runs']} runs, projected {fmt_duration(ahead['seconds'])} "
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
    if cfg.precision != "fp32":  # absent means fp32
        rec["precision"] = cfg.precision
    chosen = {}
    for row in rows:
        kept = rec["rows"].get(row.name, [])
        chosen[row.name] = row_seeds(row, seeds, kept)
        merged = sorted(set(kept) | set(chosen[row.name]))
        rec["rows"][row.name] = merged[:row.max_seeds] if row.max_seeds else merged
    rec["rows"] = {n: v for n, v in rec["rows"].items() if n in plan.rows}
    vocab, data = manifest_vocabulary(manifest), shards_fingerprint(manifest)
    # Every recorded run's hash under the plan as it is now, so that the report shows only runs of this plan.
    recorded = plan_runs(plan, scale, [(plan.rows[n], tuple(v)) for n, v in rec["rows"].items()], vocab, points, data,
                         cfg.precision)
    specs = plan_runs(plan, scale, [(r, chosen[r.name]) for r in rows], vocab, points, data, cfg.precision)
    rec |= {"plan_data": json_safe(plan.data), "plan_file": plan.path.name, "runs": {s.key: s.hash for s in recorded},
            "shards": {"fingerprint": data, "subgraphs": counts, "points": points},
            "make_samples": make_command(plan, bench)}
    if command_line(cfg) not in rec["commands"]:
        rec["commands"].append(command_line(cfg))
    write_text(work / RECORD_FILE, json.dumps(rec, indent=1, allow_nan=False))
    done = [s for s in specs if is_finished(work, s)]
    todo = [s for s in specs if s not in done]
    predicted = sum(predicted_seconds(plan, s, counts["train"], counts["validation"], threads) for s in todo)
    announce(f"{len(specs)} runs ({counts['train']} train / {counts['validation']} validation sub-graphs, "
             f"{scale.epochs} epochs): {len(done)} finished (skipped), {len(todo)} to run, about "
             f"{fmt_duration(predicted / cfg.parallel)} ({cfg.parallel} at a time, {threads} thread(s) each)")
    for s in done:
        announce(f"skipped {s.key}: finished ({metrics_path(work, s.row, s.seed).relative_to(work)})")
    run_all(work, todo, cfg, plan, counts, Progress(len(specs), len(done), cfg.parallel), threads)
    result = report(str(work), str(work / REPORT_DIR))
    return {"runs": [s.key for s in specs], "ran": [s.key for s in todo], "skipped": [s.key for s in done],
            "report": result}

