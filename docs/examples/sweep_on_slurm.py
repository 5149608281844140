"""Run a sweep on a SLURM cluster through dask-jobqueue (docs/scaling.md walks through it).

    # on the cluster's login node, in the shared checkout (its .venv made by `make .venv/.installed`):
    .venv/bin/python docs/examples/sweep_on_slurm.py protocols/sweeps/h1h2-population.toml --out /shared/sweeps/h1h2 \
        --queue compute --account hri-lab --jobs 8 --cores 32 --memory 64GB --walltime 04:00:00
    # add --dry-run to print the batch script each job runs, and submit nothing

Each SLURM job is one node's worth of Dask workers (``--cores`` worker processes of one thread: a participant's
session is single-threaded). The script starts the scheduler here, asks SLURM for ``--jobs`` such jobs, and runs
the sweep on them with the same code as ``vosa-study sweep`` (``study.sweeps.runner.run_sweep``), so it resumes
the same way: run it again after a walltime or a cancel and finished participants and cells are skipped. The
sweep folder must be on the shared file system at the same path on every node, and the workers must import
this checkout (the prologue activates its virtual environment).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def make_cluster(args: argparse.Namespace) -> object:
    """The SLURMCluster of ``args``: one job per node, ``cores`` single-threaded worker processes per job."""
    from dask_jobqueue import SLURMCluster

    return SLURMCluster(
        queue=args.queue,
        account=args.account,
        cores=args.cores,
        processes=args.cores,          # one worker process per core, each with one thread
        memory=args.memory,
        walltime=args.walltime,
        job_script_prologue=[f"source {REPO / '.venv' / 'bin' / 'activate'}", f"cd {REPO}"],
        log_directory=str(Path(args.out) / "slurm-logs"),
        scheduler_options={"dashboard_address": ":8787"},
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("sweep", type=Path, help="the sweep file")
    parser.add_argument("--out", required=True, help="the sweep folder, on the shared file system")
    parser.add_argument("--queue", required=True, help="the SLURM partition")
    parser.add_argument("--account", default=None, help="the SLURM account to charge")
    parser.add_argument("--jobs", type=int, default=2, help="SLURM jobs (nodes) to ask for")
    parser.add_argument("--cores", type=int, default=32, help="cores per job = worker processes per job")
    parser.add_argument("--memory", default="64GB", help="memory per job")
    parser.add_argument("--walltime", default="04:00:00", help="each job's time limit")
    parser.add_argument("--dry-run", action="store_true", help="print the batch script and submit nothing")
    args = parser.parse_args(argv)

    sys.path.insert(0, str(REPO))
    cluster = make_cluster(args)
    try:
        if args.dry_run:
            print(cluster.job_script())
            return 0
        from distributed import Client

        from study.sweeps.backends import DaskBackend
        from study.sweeps.runner import run_sweep

        cluster.scale(jobs=args.jobs)
        client = Client(cluster)
        print(f"Dask dashboard: {client.dashboard_link}; waiting for the first SLURM job to start", flush=True)
        client.wait_for_workers(1)
        with DaskBackend(client) as backend:
            summary = run_sweep(args.sweep, args.out, backend=backend,
                                progress=lambda p: print(f"\r{p.participants_done}/{p.participants_total} "
                                                         f"participants, {p.cells_done}/{p.cells_total} cells",
                                                         end="", flush=True))
        print(f"\n{len(summary.cells)} cells; summary in {Path(args.out) / 'sweep.md'}")
        return 0
    finally:
        cluster.close()


if __name__ == "__main__":
    sys.exit(main())
