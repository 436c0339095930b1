"""`oar experiment`'s backends: runs side by side in local worker processes (joblib's loky) or on a Dask cluster
(a LocalCluster of two worker processes on localhost, started here), the same work folder either way; the checks
that refuse a cluster whose workers do not see the work folder; errors and ends of workers."""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

import pipelines.experiment as ex
import pipelines.experiment.backend as backend
import pipelines.experiment.config as config
from cli import main
from oar_data.errors import FolderError, OARError
from oar_data.vocab import bundled_vocabulary
from pipelines.experiment.plan import load_plan
from pipelines.experiment.runs import plan_runs
from pipelines.experiment.schedule import execute

ROOT = Path(__file__).resolve().parents[2]
TIMES = ("wall_s", "epoch_seconds")  # how long, not what: the only entries that differ between two machines


def cluster():
    distributed = pytest.importorskip("distributed", reason="dask.distributed is not installed (pip install "
                                      "'oar[cluster]'): the Dask backend is not tested")
    return distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                    dashboard_address=None)


def without_times(value):
    if isinstance(value, dict):
        return {k: without_times(v) for k, v in value.items() if k not in TIMES}
    return value


def work_record(work: Path) -> dict:
    """What a work folder holds: every file's path, and each metrics file without its timings."""
    files = sorted(str(p.relative_to(work)) for p in work.rglob("*") if p.is_file()
                   and p.parts[len(work.parts)] in ("metrics", "runs"))
    metrics = {f: without_times(json.loads((work / f).read_text())) for f in files if f.startswith("metrics/")}
    rec = json.loads((work / "experiment.json").read_text())
    return {"files": files, "metrics": metrics, "record": {k: v for k, v in rec.items() if k != "commands"}}


def a_spec(row="baseline"):
    plan = load_plan("paper")
    return plan_runs(plan, plan.scales["tiny"], [(plan.rows[row], (0,))], bundled_vocabulary(), 128, "data")[0]


# ------------------------------------------------------------------------------------------------- end to end
@pytest.mark.slow  # two tiny experiments of four runs each, and a cluster
def test_a_dask_cluster_writes_the_work_folder_the_local_backend_writes(tmp_path, capsys):
    """Two rows at two seeds, a frame-average row among them (its runs evaluate the other row's checkpoints, so
    they run after them): the local backend's worker processes and a Dask cluster's workers write the same runs
    and the same metrics."""
    options = dict(scale="tiny", threads=1, progress=False, only=("baseline", "baseline_fa"), seeds=(0, 1),
                   parallel=2)
    local = ex.run(ex.ExperimentConfig(work=str(tmp_path / "local"), **options))
    for name in ("benchmark", "shards", "prepared.json"):  # the same data, prepared once
        copy = shutil.copytree if (tmp_path / "local" / name).is_dir() else shutil.copy
        copy(tmp_path / "local" / name, tmp_path / "dask" / name)
    capsys.readouterr()
    with cluster() as c:
        dask = ex.run(ex.ExperimentConfig(work=str(tmp_path / "dask"), backend="dask", scheduler=c.scheduler_address,
                                          **options))
    out = capsys.readouterr().out
    assert dask["ran"] == local["ran"] and len(local["ran"]) == 4
    assert work_record(tmp_path / "dask") == work_record(tmp_path / "local")
    assert f"2 worker(s) with 2 task slot(s) see {tmp_path / 'dask'}" in out
    started = [line.split(": ")[2].split()[0] for line in out.splitlines() if line.startswith("experiment: run ")]
    assert set(started[2:]) == {"baseline_fa/seed0", "baseline_fa/seed1"}  # after the trainings they evaluate


# ------------------------------------------------------------------------------------------------ the checks
def test_a_cluster_whose_workers_do_not_see_the_work_folder_is_refused_by_name(tmp_path):
    work = tmp_path / "work"
    work.mkdir()
    (work / "experiment.json").write_text('{"plan": "paper"}')
    seen = backend._record_digest(work)
    with cluster() as c, __import__("distributed").Client(c.scheduler_address) as client:
        backend._check_workers(client, c.scheduler_address, work, seen, 2)  # they see it
        with pytest.raises(FolderError, match=r"not readable on host .* on Dask worker tcp://127\.0\.0\.1:\d+: "
                                              r"expected the same work folder at the same path on every worker"):
            backend._check_workers(client, c.scheduler_address, tmp_path / "elsewhere", seen, 2)
        (work / "experiment.json").write_text('{"plan": "another"}')
        with pytest.raises(FolderError, match=r"another experiment's record"):
            backend._check_workers(client, c.scheduler_address, work, seen, 2)


def test_the_dask_backend_needs_dask_and_a_scheduler(tmp_path, monkeypatch):
    with pytest.raises(ValueError, match=r"--scheduler ADDRESS exactly with --backend dask"):
        ex.ExperimentConfig(work=str(tmp_path), scheduler="tcp://127.0.0.1:8786")
    with pytest.raises(ValueError, match=r"--scheduler ADDRESS exactly with --backend dask"):
        ex.ExperimentConfig(work=str(tmp_path), backend="dask")
    with pytest.raises(ValueError, match=r"backend = 'ray'; expected one of \('local', 'dask'\)"):
        ex.ExperimentConfig(work=str(tmp_path), backend="ray")
    monkeypatch.setattr(config, "find_spec", lambda name: None)  # as where the extra is not installed
    with pytest.raises(ValueError, match=r"--backend dask needs dask.distributed: pip install 'oar\[cluster\]'"):
        ex.ExperimentConfig(work=str(tmp_path), backend="dask", scheduler="tcp://127.0.0.1:8786")
    res = CliRunner().invoke(main, ["experiment", "--work", str(tmp_path / "w"), "--backend", "dask",
                                    "--scheduler", "tcp://127.0.0.1:8786"])
    assert res.exit_code != 0 and "pip install 'oar[cluster]'" in res.output, res.output
    assert not (tmp_path / "w").exists()


def test_a_scheduler_that_does_not_answer_is_named(tmp_path, monkeypatch):
    pytest.importorskip("distributed", reason="dask.distributed is not installed: the Dask backend is not tested")
    monkeypatch.setattr(backend, "CONNECT_S", 1.0)
    with pytest.raises(ValueError, match=r"--scheduler tcp://127\.0\.0\.1:9: no Dask scheduler answered in 1 s"):
        with backend.workers("dask", "tcp://127.0.0.1:9", 1, tmp_path, 1, execute):
            pass


# -------------------------------------------------------------------------------------- errors and lifetimes
@pytest.mark.parametrize("kind", ["local", "dask"])
def test_an_error_in_a_run_reaches_the_experiment_as_itself(tmp_path, kind):
    """A run in a work folder without shards fails in its worker with the OARError naming the shards."""
    (tmp_path / "experiment.json").write_text("{}")
    if kind == "local":
        with backend.workers("local", None, 1, tmp_path, 1, execute) as submit:
            error = submit(a_spec()).exception()
    else:
        with cluster() as c, backend.workers("dask", c.scheduler_address, 1, tmp_path, 1, execute) as submit:
            error = submit(a_spec()).exception()
    assert isinstance(error, OARError) and str(tmp_path / "shards") in error.path, repr(error)


def test_a_local_worker_ends_when_its_experiment_is_killed(tmp_path):
    """A worker process of `--parallel` does not outlive the command that started it."""
    script = tmp_path / "parent.py"
    script.write_text(
        "import os, time\n"
        "from joblib.externals.loky import ProcessPoolExecutor\n"
        "from pipelines.experiment.backend import _start_local_worker\n"
        "if __name__ == '__main__':\n"
        "    pool = ProcessPoolExecutor(1, initializer=_start_local_worker, initargs=(os.getpid(),))\n"
        "    print(pool.submit(os.getpid).result(), flush=True)\n"
        "    time.sleep(60)\n")
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True, cwd=ROOT,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    worker = int(proc.stdout.readline())
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert ended(worker), f"worker {worker} outlived its killed parent"


def test_a_dask_run_ends_its_worker_process_when_its_experiment_is_killed(tmp_path):
    """A Dask worker lets a task run on when its client is gone: the run's watch ends the worker process (its
    nanny starts another)."""
    script = tmp_path / "client.py"
    script.write_text(
        "import os, sys, time\n"
        "from distributed import Client, get_worker\n"
        "from pipelines.experiment.backend import _end_with_task\n"
        "def run(pid_file):\n"
        "    _end_with_task(get_worker(), get_worker().get_current_task())\n"
        "    open(pid_file, 'w').write(str(os.getpid()))\n"
        "    time.sleep(60)\n"
        "if __name__ == '__main__':\n"
        "    client = Client(sys.argv[1])\n"
        "    client.submit(run, sys.argv[2], pure=False)\n"
        "    time.sleep(60)\n")
    pid_file = tmp_path / "worker.pid"
    with cluster() as c:
        proc = subprocess.Popen([sys.executable, str(script), c.scheduler_address, str(pid_file)], cwd=ROOT,
                                env={**os.environ, "PYTHONPATH": str(ROOT)})
        for _ in range(300):
            if pid_file.is_file() and pid_file.read_text():
                break
            time.sleep(0.1)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        worker = int(pid_file.read_text())
        assert ended(worker, 20.0), f"Dask worker {worker} went on running a run of a killed experiment"


def ended(pid: int, seconds: float = 10.0) -> bool:
    for _ in range(int(seconds * 10)):
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.1)
    os.kill(pid, signal.SIGKILL)
    return False
