"""`oar demo`: the main job end to end on the shipped samples: preprocess -> train -> evaluate 4 frames -> export,
then a whole validation scan seen by an observer turned four ways (`oar predict`), as one page (`oar view`)."""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from oar_data.layout import RSCAN_DIR, RSCAN_JSON, SSG_DIR, scans_file

REPO = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class DemoConfig:
    out: str = "demo-out"
    samples: str = str(REPO / "samples")
    epochs: int = 80
    lr: float = 1e-3               # the paper's 1e-4 is for 100 epochs on ~4,000 sub-graphs; the demo is short
    # 80 epochs x 5 steps: enough for the 40 training sub-graphs to be learnt (12 epochs left directional mR@50 at 0)
    jobs: int = 2
    seed: int = 0
    progress: bool = True


def _step(name: str, t0: float) -> None:
    print(f"[demo] {name} done ({time.perf_counter() - t0:.0f} s so far)", flush=True)


# The observer views: `oar predict` on the first validation scan, every object, from non-cardinal yaws a quarter
# turn apart (the first one's picture is the demo's "observer view").
OBSERVER_YAWS = (30.0, 120.0, 210.0, 300.0)


def observer_view(ckpt: Path, samples: Path, out: Path, progress: bool) -> dict:
    """`oar predict --yaw 30,120,210,300 --pictures` on the first validation sample scan (docs/observer.md)."""
    from oar_data.ssg import read_split_list
    from pipelines.predict_scan import PredictConfig
    from pipelines.predict_scan import run as predict

    scan = read_split_list(samples / SSG_DIR / scans_file("validation"))[0]
    return predict(PredictConfig(checkpoint=str(ckpt), scan=str(samples / RSCAN_DIR / scan), out=str(out),
                                 yaw=OBSERVER_YAWS, pictures=True, progress=progress))


def run(cfg: DemoConfig) -> dict:
    from oar_data.errors import MissingFileError
    from oar_data.layout import (
        BEST,
        CURVES,
        DEMO_EVAL,
        DEMO_GRAPHS,
        DEMO_OBSERVER,
        DEMO_RUN,
        DEMO_SHARDS,
        DEMO_VIEW,
        LOG,
        METRICS_JSON,
        TABLES_TXT,
    )
    from pipelines import evaluate, export_graphs, preprocess, train
    from pipelines.training.run_folder import prepare_run_folder

    samples, out = Path(cfg.samples), Path(cfg.out)
    if not (samples / RSCAN_DIR / RSCAN_JSON).is_file():
        raise MissingFileError(samples / RSCAN_DIR / RSCAN_JSON, "samples",
                               "the sample scans shipped in the repository's samples/ (or pass --samples DIR)")
    t0 = time.perf_counter()
    shards = out / DEMO_SHARDS
    preprocess.run(preprocess.PreprocessConfig(rscan=str(samples / RSCAN_DIR), ssg=str(samples / SSG_DIR),
                                               out=str(shards), jobs=cfg.jobs, seed=cfg.seed, progress=cfg.progress))
    _step("preprocess", t0)
    run_dir = out / DEMO_RUN
    # A second demo into the same folder continues (or, when finished, reuses) the first one's training; a run
    # killed before its first epoch ended is started over.
    resume = prepare_run_folder(run_dir)
    train.run(train.TrainConfig(shards=str(shards), out=str(run_dir), epochs=cfg.epochs, seed=cfg.seed, resume=resume,
                                lr=cfg.lr, warmup_epochs=1, progress=cfg.progress), {})  # its config: the manifest's
    _step("train", t0)
    ckpt = run_dir / BEST
    from pipelines.reports.evaluate_report import render_tables

    res = evaluate.run(evaluate.EvaluateConfig(checkpoints=(str(ckpt),), shards=str(shards), out=str(out / DEMO_EVAL),
                                               progress=cfg.progress))
    print(render_tables(res))
    _step("evaluate", t0)
    export_graphs.run(export_graphs.ExportConfig(checkpoint=str(ckpt), shards=str(shards), out=str(out / DEMO_GRAPHS),
                                                 pictures=True, progress=cfg.progress))
    _step("export", t0)
    view = observer_view(ckpt, samples, out / DEMO_OBSERVER, cfg.progress)
    yaws = ", ".join(f"{f['yaw']:g}°" for f in view["frames"])
    _step(f"predict (one whole validation scan, {view['n_objects']} objects, seen at yaws {yaws})", t0)
    from pipelines.view import ViewConfig
    from pipelines.view import run as write_view

    page = write_view(ViewConfig(input=str(out / DEMO_OBSERVER), out=str(out / DEMO_VIEW)))["html"]
    _step("view", t0)
    where = {"shards": shards, "inspect": f"oar inspect {shards}", "checkpoint": ckpt,
             "training log": run_dir / LOG, "training curves": run_dir / CURVES,
             "metrics": out / DEMO_EVAL / METRICS_JSON, "tables": out / DEMO_EVAL / TABLES_TXT,
             "graphs": out / DEMO_GRAPHS, "observer view": view["picture"], "observer graph": view["json"],
             "view page": page}
    print(f"[demo] finished in {time.perf_counter() - t0:.0f} s. Results:")
    for k, v in where.items():
        print(f"  {k:<16} {v}")
    print(f"[demo] open {page} in a browser: the scan in 3D, its graph, and an observer to turn")
    return {k: str(v) for k, v in where.items()}
