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
    pretrain/<hash8>/            an `oar pretrain` that runs start from, and pretrain/<hash8>.json when finished
    runs/<row>/seed<k>-<hash8>/  the training run (last.pt, best.pt, log.jsonl, curves.png)
    metrics/<row>/seed<k>.json   the run's small metrics file: what the report reads
    report/                      results.md and results/ (summary.json, tables.txt, one PNG per table, runs/)

Resumability: a run is finished when its metrics file exists and holds the run's config hash (a digest of the
shards' contents, every model and training option, the options of a pretraining it starts from, and the evaluation
options), so a second invocation skips it and a changed plan reruns exactly the runs it changes. A killed run
resumes from its last.pt (train's --resume, which repeats the uninterrupted run exactly); a run folder without
last.pt (killed during its first epoch) is started anew. The metrics files are small and self-contained, so the work
may span several sittings and machines (copy WORK/experiment.json and WORK/metrics/ to report elsewhere, or publish
the report and `--restore` it).

The modules, each one idea: ``plan`` (the TOML plan), ``config`` (one invocation's options), ``runs`` (a run and
its config hash), ``estimates`` (time, before and while running), ``work`` (the work folder), ``pretraining`` (the
`oar pretrain` runs start from, before them), ``schedule`` (training and evaluating the runs), ``backend`` (where
runs side by side execute: here, or on a Dask cluster, docs/experiments.md), ``report`` (the tables), ``publish``
(a report without machine paths, and restoring one), ``command`` (``run``: all of it in order).
"""
from pipelines.experiment.command import run
from pipelines.experiment.config import ExperimentConfig
from pipelines.experiment.estimates import projected
from pipelines.experiment.publish import restore
from pipelines.experiment.report import report

__all__ = ["ExperimentConfig", "projected", "report", "restore", "run"]
