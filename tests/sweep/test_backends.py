"""The sweep's backends: an existing Dask scheduler (--scheduler), one host per cell on a cluster of several
hosts (SQLite's WAL needs its writers on one host), the SLURM example's batch script, and bad addresses."""

from __future__ import annotations

import subprocess
import sys
from concurrent.futures import Future
from pathlib import Path
from typing import Any

import pytest

from study.errors import UserError
from study.pilot import ParticipantJob
from study.sweeps.backends import DaskBackend, make_backend
from study.sweeps.runner import run_sweep

pytest.importorskip("distributed")

REPO = Path(__file__).resolve().parents[2]
TINY = Path(__file__).parent / "protocols" / "tiny.toml"


class FakeExecutor:
    def __init__(self, log: list, kwargs: dict[str, Any]) -> None:
        self.log, self.kwargs = log, kwargs

    def submit(self, fn: Any, *args: Any) -> Future:
        if "workers" in self.kwargs:  # loose, so a task whose host left runs elsewhere instead of waiting
            assert self.kwargs["allow_other_workers"] is True
        self.log.append((self.kwargs.get("workers"), args[0]))
        future: Future = Future()
        future.set_result((args[1], "completed", 1, 1))
        return future


class FakeClient:
    """What DaskBackend uses of a distributed.Client; ``workers`` is the scheduler's view."""

    dashboard_link = "http://scheduler:8787/status"

    def __init__(self, workers: dict[str, dict[str, Any]]) -> None:
        self.workers = workers
        self.log: list = []
        self.scheduler = type("S", (), {"address": "tcp://scheduler:8786"})()

    def scheduler_info(self) -> dict[str, Any]:
        return {"workers": self.workers}

    def get_executor(self, **kwargs: Any) -> FakeExecutor:
        assert kwargs["pure"] is False  # a participant run again must run again, not reuse a result
        return FakeExecutor(self.log, kwargs)

    def close(self) -> None:
        pass


def _workers(*hosts: str, threads: int = 2) -> dict[str, dict[str, Any]]:
    return {f"tcp://{h}:{4000 + i}": {"host": h, "nthreads": 1} for h in hosts for i in range(threads)}


def test_on_several_hosts_each_cell_stays_on_one_host_and_cells_spread() -> None:
    client = FakeClient(_workers("node1", "node2"))
    backend = DaskBackend(client)
    assert backend.capacity() == 4 and backend.dashboard == FakeClient.dashboard_link
    for code in ("P01", "P02", "P03"):
        for cell in ("a.db", "b.db", "c.db", "d.db"):
            backend.submit(ParticipantJob(cell, code, 0)).result()
    hosts: dict[str, set] = {}
    for restriction, db in client.log:
        assert restriction is not None and len(restriction) == 1
        hosts.setdefault(db, set()).add(restriction[0])
    assert all(len(h) == 1 for h in hosts.values())
    assert sorted(next(iter(h)) for h in hosts.values()) == ["node1", "node1", "node2", "node2"]
    # A host that leaves hands its cells to the others (its writers are gone with it).
    client.workers = _workers("node2")
    backend._info = (float("-inf"), {})
    client.log.clear()
    backend.submit(ParticipantJob("a.db", "P04", 0))
    assert client.log == [(None, "a.db")]  # one host left: no restriction needed


def test_on_one_host_jobs_are_not_restricted() -> None:
    client = FakeClient(_workers("localhost"))
    DaskBackend(client).submit(ParticipantJob("a.db", "P01", 0)).result()
    assert client.log == [(None, "a.db")]


def test_an_unreachable_scheduler_is_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("study.sweeps.backends.CONNECT_TIMEOUT_S", 2.0)
    with pytest.raises(UserError, match=r"--scheduler tcp://127.0.0.1:1: cannot connect"):
        make_backend(None, "tcp://127.0.0.1:1", tmp_path / "log")


@pytest.mark.slow
def test_a_sweep_runs_on_an_existing_scheduler_and_leaves_it_running(tmp_path: Path) -> None:
    from distributed import Client, LocalCluster

    sweep = tmp_path / "sweep.toml"
    sweep.write_text(f'protocol = "{TINY}"\nparticipants = 1\nseed = 5\n')
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster:
        seen: list[str] = []
        summary = run_sweep(sweep, tmp_path / "out", scheduler=cluster.scheduler_address,
                            announce=lambda b: seen.append(b.description))
        assert summary.participants_run == 1 and len(summary.cells) == 1
        assert seen == [f"Dask distributed, scheduler {cluster.scheduler_address}, 1 worker(s)"]
        with Client(cluster.scheduler_address, timeout="10s") as client:  # still up: not ours to close
            assert len(client.scheduler_info()["workers"]) == 1
    assert (tmp_path / "out" / "sweep.csv").is_file()


def test_the_slurm_example_writes_a_batch_script_of_single_threaded_workers(tmp_path: Path) -> None:
    pytest.importorskip("dask_jobqueue")
    proc = subprocess.run(
        [sys.executable, str(REPO / "docs" / "examples" / "sweep_on_slurm.py"), "sweep.toml", "--out",
         str(tmp_path), "--queue", "compute", "--account", "hri-lab", "--cores", "32", "--memory", "64GB",
         "--dry-run"], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    script = proc.stdout
    assert "#SBATCH -p compute" in script and "#SBATCH -A hri-lab" in script
    assert "--cpus-per-task=32" in script and "--nworkers 32" in script and "--nthreads 1" in script
    assert f"source {REPO / '.venv' / 'bin' / 'activate'}" in script


def test_without_dask_the_process_pool_runs_and_scheduler_is_refused(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from study.sweeps.backends import ProcessPoolBackend

    monkeypatch.setattr("study.sweeps.backends.WorkerPlugin", object)  # what an install without [scale] has
    with make_backend(2, None, tmp_path / "log") as backend:
        assert isinstance(backend, ProcessPoolBackend) and backend.capacity() == 2
        assert backend.dashboard is None
    with pytest.raises(UserError, match=r"--scheduler tcp://x:8786: needs Dask distributed.*\[scale\]"):
        make_backend(None, "tcp://x:8786", tmp_path / "log")
