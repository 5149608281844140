"""Benchmark a sweep's throughput: simulated participants per minute on 1 and on 2 Dask workers, in one run.

    .venv/bin/python benchmarks/bench_sweep.py                        # pilot-short, 6 participants, 1 and 2 workers
    .venv/bin/python benchmarks/bench_sweep.py --participants 6 --protocol protocols/paper.toml
    .venv/bin/python benchmarks/bench_sweep.py --local-pool           # the process pool instead of Dask

One cell of N participants of the protocol is prepared twice (fresh temporary folders, the same seed, so the
same people), then run through ``study.pilot.run_participants`` on a Dask ``LocalCluster`` with 1 worker and
with 2 workers (``study.sweeps.backends.make_backend``, as ``vosa-study sweep`` does). Only the participants'
sessions are timed: the cluster's start and the analysis are not. Printed: participants per minute for each,
their ratio (the target is at least 1.8), the share of the time the workers spent in attempts, the CPU seconds
per participant and the cores the workers actually got (CPU seconds / wall seconds: on a loaded machine fewer
than the workers), the ratio per core got, and the hours 1,000 such participants would take on 2, 32 and 256
cores if every worker kept the 2-worker run's rate per worker (one participant is one task; a cluster has no
shared state but each cell's SQLite database, so the rate per worker is the assumption, and it is optimistic
where a machine's cores share memory bandwidth). Figures only; nothing is asserted. On a shared machine the
figures are inflated by the other load: compare the two runs of one invocation, not runs of different days.
"""

from __future__ import annotations

import argparse
import os
import resource
import sqlite3
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def session_seconds(db: Path) -> float:
    """Seconds the participants spent in attempts, summed (first attempt's start to last attempt's end, each)."""
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        rows = conn.execute("SELECT max(ended_at) - min(started_at) FROM attempts GROUP BY code").fetchall()
    finally:
        conn.close()
    return float(sum(r[0] for r in rows))


def children_cpu_s() -> float:
    """CPU seconds (user + system) of this process's ended and waited-for children: the workers, once closed."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def run_once(
    protocol: Path, participants: int, seed: int, workers: int, local_pool: bool
) -> tuple[float, int, float, float]:
    """(wall seconds of the participants' sessions, participants run, seconds spent in attempts summed over
    the participants, CPU seconds of the workers from their start to their end) for one cell on ``workers``
    workers."""
    from study.pilot import ParticipantJob, run_participants
    from study.sweeps.backends import make_backend
    from study.sweeps.runner import DB_FILE, LOG_FILE, cell_folder, prepare_cells
    from study.sweeps.spec import load_sweep

    with tempfile.TemporaryDirectory(prefix="bench_sweep_") as tmp:
        sweep = Path(tmp) / "sweep.toml"
        sweep.write_text(f'protocol = "{protocol.resolve()}"\nparticipants = {participants}\nseed = {seed}\n')
        out = Path(tmp) / "out"
        spec = load_sweep(sweep)
        cells, _, todo = prepare_cells(spec, out)
        jobs = [ParticipantJob(str(cell_folder(out, c) / DB_FILE), code, seed) for c in cells for code in todo[c.id]]
        cpu_before = children_cpu_s()
        with make_backend(workers, None, out / LOG_FILE, local_pool) as backend:
            started = time.perf_counter()
            run_participants(backend.submit, jobs, backend.capacity, out / LOG_FILE)
            wall = time.perf_counter() - started
        cpu = children_cpu_s() - cpu_before
        return wall, len(jobs), session_seconds(cell_folder(out, cells[0]) / DB_FILE), cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--protocol", type=Path, default=REPO / "protocols" / "pilot-short.toml")
    parser.add_argument("--participants", type=int, default=6, help="participants per run (default 6)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--local-pool", action="store_true", help="the local process pool instead of Dask")
    args = parser.parse_args()
    backend = "local process pool" if args.local_pool else "Dask LocalCluster"
    print(f"bench_sweep: {args.protocol.name}, {args.participants} participants, seed {args.seed}, {backend}; "
          f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at the start")
    rates, cores = {}, {}
    for workers in (1, 2):
        wall, n, busy, cpu = run_once(args.protocol, args.participants, args.seed, workers, args.local_pool)
        rates[workers] = n / wall * 60.0
        cores[workers] = cpu / wall
        print(f"  {workers} worker(s): {n} participants in {wall:.1f} s = {rates[workers]:.2f} participants/min; "
              f"workers in attempts {100 * busy / (workers * wall):.0f} % of the time; {cpu / n:.1f} CPU s a "
              f"participant (workers' start included); the workers got {cores[workers]:.2f} cores on average")
    ratio = rates[2] / rates[1]
    print(f"  ratio 2 / 1 workers: {ratio:.2f} (target >= 1.8); load average at the end {os.getloadavg()[0]:.1f}")
    print(f"  ratio per core the workers got: {(rates[2] / cores[2]) / (rates[1] / cores[1]):.2f} (1.0: no loss "
          f"to the sweep's machinery; below the wall ratio's target only because other load took the cores)")
    per_worker = rates[2] / 2.0
    for cores in (2, 32, 256):
        hours = 1000.0 / (per_worker * cores) / 60.0
        print(f"  projected: 1,000 participants on {cores:>3} cores: {hours:.2f} h "
              f"(at the 2-worker run's {per_worker:.2f} participants/min per worker)")


if __name__ == "__main__":
    main()
