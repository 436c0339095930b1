"""What one `oar experiment` invocation asks for (ExperimentConfig), and the command line that repeats it."""
from __future__ import annotations

from dataclasses import dataclass
from importlib.util import find_spec

from oar_data.registry import BACKENDS, PRECISIONS, SCALES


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
    CPUs); progress: show the train / evaluate progress bars (the run k of n lines are always printed);
    backend: where runs side by side execute (pipelines.experiment.backend): "local" worker processes, or "dask"
    with scheduler, the address of a Dask scheduler, whose workers see WORK at the same path; with dask, threads
    is each run's (0: its machine's CPUs, shared among the task slots of the Dask workers there)."""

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
    benchmark_seed: int | None = None  # make-samples seed of the generated benchmark instead of the scale's
    backend: str = "local"
    scheduler: str | None = None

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
        if self.benchmark_seed is not None and (self.rscan is not None or isinstance(self.benchmark_seed, bool)
                                                or not isinstance(self.benchmark_seed, int) or self.benchmark_seed < 0):
            raise ValueError(f"experiment: benchmark_seed = {self.benchmark_seed!r}; expected an integer >= 0, for "
                             "a generated benchmark (not with --rscan / --ssg)")
        if (self.rscan is None) != (self.ssg is None):
            raise ValueError("experiment: --rscan and --ssg go together (a dataset), or neither (the scale's "
                             "generated benchmark)")
        if len(set(self.only)) != len(self.only):
            raise ValueError(f"experiment: only = {list(self.only)}; expected distinct row names")
        if self.precision not in PRECISIONS:
            raise ValueError(f"experiment: precision = {self.precision!r}; expected one of {PRECISIONS}")
        if self.backend not in BACKENDS:
            raise ValueError(f"experiment: backend = {self.backend!r}; expected one of {BACKENDS}")
        if (self.scheduler is not None) != (self.backend == "dask"):
            raise ValueError(f"experiment: scheduler = {self.scheduler!r} with backend {self.backend!r}; expected "
                             "--scheduler ADDRESS exactly with --backend dask")
        if self.backend == "dask" and find_spec("distributed") is None:
            raise ValueError("experiment: --backend dask needs dask.distributed: pip install 'oar[cluster]' (or pip "
                             "install 'dask[distributed]')")
        for name, low in (("parallel", 1), ("threads", 0)):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise ValueError(f"experiment: {name} = {value!r}; expected an integer >= {low}")



def command_line(cfg: ExperimentConfig) -> str:
    """The `oar experiment` command that reproduces this invocation (paths as given)."""
    parts = ["oar experiment"]
    if cfg.rscan is not None:
        parts += [f"--rscan {cfg.rscan}", f"--ssg {cfg.ssg}"]
    parts += [f"--work {cfg.work}", f"--plan {cfg.plan}", f"--scale {cfg.scale}"]
    if cfg.benchmark_seed is not None:
        parts.append(f"--benchmark-seed {cfg.benchmark_seed}")
    if cfg.seeds is not None:
        parts.append("--seeds " + ",".join(map(str, cfg.seeds)))
    if cfg.only:
        parts.append("--only " + ",".join(cfg.only))
    if cfg.parallel != 1:
        parts.append(f"--parallel {cfg.parallel}")
    if cfg.precision != "fp32":
        parts.append(f"--precision {cfg.precision}")
    return " ".join(parts)

