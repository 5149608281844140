"""Benchmark: ``power`` for 10 values of N x 1,000 resamples of 18 participants (goal: under 60 s on 2 cores).

Prints, measured in one run on a generated 18-participant study (``analysis.synthetic``, N in whole blocks
of the paper's Williams design):

- the vectorised computation (``analysis.power.compute_power``: every resample's verdict for H1-H5 plus
  the analytic power), in this process, imports paid;
- the whole command, ``vosa-study power SOURCE --n 6:60:6 --reps 1000``, in a fresh process (imports, the
  figure and the files included);
- a plain loop of the report's own code (``report_claims``: ``analyze`` + ``evaluate``, pingouin and scipy
  per resample) timed on ``--loop-reps`` resamples per N (default 2, so 20 in all) and scaled to the
  10,000 resamples, and the ratio of that estimate to the vectorised time. The scaling is linear in the
  resamples, which is how the loop behaves (each resample is an independent analysis).

Run: ``.venv/bin/python benchmarks/bench_power.py [--reps 1000] [--loop-reps 2]``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "protocols" / "paper.toml"
N_GRID = tuple(range(6, 61, 6))
TARGET_S = 60.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=1000)
    parser.add_argument("--loop-reps", type=int, default=2, help="report-code resamples timed per N")
    args = parser.parse_args()

    from analysis.data import tidy_from_frame
    from analysis.options import AnalysisOptions
    from analysis.power import PowerSettings, compute_power, report_claims
    from analysis.resampling import plan_sampling
    from analysis.synthetic import generate_study

    measures, _ = generate_study(18, seed=0)
    data = tidy_from_frame(measures, "generated (18 participants)")
    settings = PowerSettings(n_values=N_GRID, reps=args.reps, seed=0)
    total = len(N_GRID) * args.reps
    print(f"power of H1-H5, {len(N_GRID)} values of N (6..60) x {args.reps} resamples = {total:,} resamples of "
          f"18 participants; {os.cpu_count()} cores (a shared machine's timings are inflated by its load)")

    t = time.perf_counter()
    study = compute_power(data, settings, PAPER)
    vectorised_s = time.perf_counter() - t
    print(f"  vectorised (compute_power, in process): {vectorised_s:.2f} s "
          f"({'meets' if vectorised_s < TARGET_S else 'misses'} the {TARGET_S:.0f} s goal)")

    with tempfile.TemporaryDirectory() as tmp:
        csv = Path(tmp) / "measures.csv"
        measures.to_csv(csv, index=False)
        cmd = [sys.executable, "-m", "study", "power", str(csv), "--n", "6:60:6", "--reps", str(args.reps),
               "--protocol", str(PAPER), "--out", str(Path(tmp) / "power")]
        t = time.perf_counter()
        subprocess.run(cmd, check=True, cwd=REPO, capture_output=True)
        command_s = time.perf_counter() - t
    print(f"  the whole command (fresh process, imports, figure, files): {command_s:.2f} s")

    plan = plan_sampling(data, PAPER)
    rng = np.random.default_rng(1)
    options = AnalysisOptions()
    loops = 0
    t = time.perf_counter()
    for n in N_GRID:
        for drawn in plan.draw(n, args.loop_reps, rng):
            report_claims(data, drawn, options)
            loops += 1
    loop_s = time.perf_counter() - t
    per = loop_s / loops
    estimate = per * total
    print(f"  plain loop of the report's code: {loops} resamples in {loop_s:.1f} s ({per:.2f} s each), scaled to "
          f"{total:,}: {estimate:,.0f} s ({estimate / 3600:.1f} h)")
    print(f"  ratio (plain loop estimate / vectorised): {estimate / vectorised_s:,.0f}x")
    print(f"  grid used: N = {', '.join(map(str, study.n_grid))}; block {study.plan.block}")


if __name__ == "__main__":
    main()
