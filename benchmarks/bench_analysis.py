"""Benchmark: ``analyze`` on 1,000 generated participants (design 5: under 30 s).

Prints, for a generated study of N participants (18 and 1,000): the wall time of the whole command
(``python -m analysis SOURCE --preferences FILE --out DIR`` in a fresh process, imports included) and, in
this process, the time of each stage (read and validate, the tests, the hypotheses and tables, the figures,
writing). Run: ``.venv/bin/python benchmarks/bench_analysis.py [--participants 18 1000]``.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGET_S = 30.0


def stages(csv: Path, prefs: Path, out: Path) -> dict[str, float]:
    """Seconds per stage of the pipeline, in this process (imports already paid)."""
    from analysis.data import load_source
    from analysis.figures import Arbitration, figure_arbitration, figure_measures, figure_preferences, render
    from analysis.hypotheses import evaluate
    from analysis.io import write_atomic
    from analysis.options import AnalysisOptions
    from analysis.report import build_report
    from analysis.results import analyze, results_json
    from analysis.tables import likert_table, table_latex, table_markdown

    times: dict[str, float] = {}
    t = time.perf_counter()
    data = load_source(csv, preferences=prefs)
    times["read + validate"] = time.perf_counter() - t
    t = time.perf_counter()
    results = analyze(data, AnalysisOptions())
    times["tests (27 task x measure)"] = time.perf_counter() - t
    t = time.perf_counter()
    hypotheses = evaluate(results)
    table = likert_table(results)
    texts = {"results.json": results_json(results), "table1.tex": table_latex(results, table),
             "report.md": build_report(results, hypotheses, table_markdown(results, table), [])}
    times["hypotheses, tables, report"] = time.perf_counter() - t
    t = time.perf_counter()
    images = [render(f) for f in (figure_arbitration(Arbitration()), figure_measures(results),
                                  figure_preferences(data))]
    times["figures (3 x PNG + PDF)"] = time.perf_counter() - t
    t = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    for name, text in texts.items():
        write_atomic(out / name, text)
    for i, image in enumerate(images):
        for fmt, content in image.items():
            write_atomic(out / f"fig{i}.{fmt}", content)
    times["write"] = time.perf_counter() - t
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, nargs="+", default=[18, 1000])
    args = parser.parse_args()
    from analysis.synthetic import generate_study

    with tempfile.TemporaryDirectory(prefix="bench-analysis-") as tmp:
        root = Path(tmp)
        for n in args.participants:
            measures, prefs = generate_study(n, seed=n)
            csv, prefs_csv = root / f"s{n}.csv", root / f"s{n}_preferences.csv"
            measures.to_csv(csv, index=False)
            prefs.to_csv(prefs_csv, index=False)
            t = time.perf_counter()
            proc = subprocess.run(
                [sys.executable, "-m", "analysis", str(csv), "--preferences", str(prefs_csv), "--out",
                 str(root / f"out{n}")], capture_output=True, text=True, check=False,
            )
            wall = time.perf_counter() - t
            if proc.returncode != 0:
                raise SystemExit(f"analyze failed on {n} participants: {proc.stderr.strip()}")
            print(f"N = {n:5d} participants ({len(measures)} rows): whole command {wall:6.2f} s"
                  + (f" (target < {TARGET_S:.0f} s: {'met' if wall < TARGET_S else 'MISSED'})" if n >= 1000 else ""))
            for stage, seconds in stages(csv, prefs_csv, root / f"stages{n}").items():
                print(f"    {stage:30s} {seconds:6.2f} s")


if __name__ == "__main__":
    main()
