"""A sweep's results: each cell analysed by the analysis itself, then one table, one summary, heat maps.

Per cell, ``aggregate_cell`` runs ``analysis.pipeline.run_analysis`` on the cell's database into
``cells/<id>/analysis/`` (the report, Table I, figures and results.json of any study) and keeps what the
sweep needs in ``cells/<id>/aggregate.json``: per task, treatment and measure the mean, SD and n of the
complete cases (the analysis's own descriptives), and per hypothesis the verdict from
``analysis.hypotheses.evaluate``, its claims and their effect sizes. The file carries a key over the cell's
inputs (the database's protocol, pilot settings and the counts of its participants, steps, attempts, answers
and preferences, and this module's version): a rerun with the same key reads it instead of analysing again.

A hypothesis's effect size in ``sweep.csv`` is Cohen's d_z of its first claim's pair, signed so that positive
favours VOSA (H1: VOSA vs Teleop time in pick and place; H2: VOSA vs Teleop input; H3: VOSA vs SAG time in
deceptive grasping; H4, H5: VOSA vs SAG ratings in deceptive grasping); every claim's is in
``sweep_claims.csv``.

Outputs (all written through a temporary file and a rename): ``sweep.csv`` (cell, the factors, task,
treatment, measure, mean, sd, n, and per hypothesis ``<H>_verdict`` and ``<H>_effect_dz``),
``sweep_claims.csv`` (cell, the factors, hypothesis, claim, holds, effect_dz, text), ``sweep.md`` (where each
hypothesis holds, in words) and, for the sweep file's ``[report] heatmap`` factors, ``heatmap_<H>.png`` and
``.pdf`` per hypothesis: the share of its claims that hold in each combination of the two factors (averaged
over the other factors' values), with the verdict written in each square when one cell fills it.
"""

from __future__ import annotations

import hashlib
import json
import math
import sqlite3
from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from analysis.io import write_atomic
from study.sweeps.cells import Cell, value_text
from study.sweeps.spec import SweepSpec

AGGREGATE_FILE = "aggregate.json"
ANALYSIS_DIR = "analysis"
# Bump when the aggregate's content or the way it is computed changes: cached aggregates are then redone.
AGGREGATE_VERSION = 1
_COUNTED_TABLES: tuple[str, ...] = ("participants", "steps", "attempts", "answers", "preferences")


@dataclass(frozen=True)
class ClaimResult:
    """One claim of a hypothesis in a cell: holds (True / False / None: cannot be tested), d_z, sentence."""

    holds: bool | None
    effect_dz: float | None
    text: str


@dataclass(frozen=True)
class HypothesisResult:
    """A hypothesis in a cell: code (H1 ...), the paper's statement, the analysis's verdict, its claims."""

    code: str
    statement: str
    verdict: str
    claims: tuple[ClaimResult, ...] = field(default_factory=tuple)

    @property
    def effect_dz(self) -> float | None:
        """d_z of the first claim (positive favours VOSA); None when it was not computed."""
        return self.claims[0].effect_dz if self.claims else None

    @property
    def score(self) -> float:
        """The share of its testable claims that hold (1: supported, 0: not supported); NaN when none can be
        tested."""
        tested = [c.holds for c in self.claims if c.holds is not None]
        return sum(tested) / len(tested) if tested else math.nan


@dataclass(frozen=True)
class CellAggregate:
    """What the sweep keeps of a cell: the cache key, the descriptives (dicts with task, treatment, measure,
    mean, sd, n) and the hypotheses."""

    key: str
    rows: tuple[dict[str, Any], ...]
    hypotheses: tuple[HypothesisResult, ...]

    def to_json(self) -> str:
        return json.dumps({"version": AGGREGATE_VERSION, "key": self.key, "rows": list(self.rows),
                           "hypotheses": [asdict(h) for h in self.hypotheses]}, indent=1) + "\n"

    @classmethod
    def from_json(cls, text: str) -> CellAggregate:
        data = json.loads(text)
        hypotheses = tuple(
            HypothesisResult(h["code"], h["statement"], h["verdict"], tuple(ClaimResult(**c) for c in h["claims"]))
            for h in data["hypotheses"]
        )
        return cls(data["key"], tuple(data["rows"]), hypotheses)


def input_key(db_path: Path) -> str:
    """A key over what a cell's analysis depends on (see the module docstring); read-only."""
    conn = sqlite3.connect(f"file:{db_path}?mode=ro", uri=True)
    try:
        parts: dict[str, Any] = {"version": AGGREGATE_VERSION}
        parts["protocol_hash"] = conn.execute("SELECT value FROM meta WHERE key = 'protocol_hash'").fetchone()
        parts["pilot"] = conn.execute(
            "SELECT payload FROM events WHERE kind = 'pilot_started' ORDER BY rowid LIMIT 1").fetchone()
        for table in _COUNTED_TABLES:
            parts[table] = conn.execute(f"SELECT count(*) FROM {table}").fetchone()[0]
    finally:
        conn.close()
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()


def aggregate_cell(folder: Path, db_path: Path, protocol_path: Path) -> CellAggregate:
    """The cell's aggregate: read from ``aggregate.json`` when its key matches the database, else computed by
    the analysis (into ``folder/analysis``) and stored."""
    from analysis.hypotheses import Hypothesis
    from analysis.pipeline import run_analysis

    key = input_key(db_path)
    cache = folder / AGGREGATE_FILE
    if cache.is_file():
        try:
            stored = CellAggregate.from_json(cache.read_text(encoding="utf-8"))
        except (ValueError, KeyError, TypeError):
            stored = None  # a damaged cache is recomputed
        if stored is not None and stored.key == key:
            return stored
    _, results, hypotheses = run_analysis(db_path, folder / ANALYSIS_DIR, protocol=protocol_path)
    rows = tuple(
        {"task": e.record["task"], "treatment": t["treatment"], "measure": e.record["measure"],
         "mean": t["mean"], "sd": t["sd"], "n": t["n"]}
        for e in results.entries for t in e.record["treatments"]
    )

    def result(h: Hypothesis) -> HypothesisResult:
        return HypothesisResult(h.code, h.statement, h.verdict,
                                tuple(ClaimResult(c.holds, c.effect_dz, c.text) for c in h.claims))

    aggregate = CellAggregate(key, rows, tuple(result(h) for h in hypotheses))
    write_atomic(cache, aggregate.to_json())
    return aggregate


# ---------------------------------------------------------------------------------------------------------
# The sweep's table, summary and heat maps
# ---------------------------------------------------------------------------------------------------------


def _factor_columns(spec: SweepSpec, cell: Cell) -> dict[str, Any]:
    return {f.name: cell.value(f.name) for f in spec.factors}


def sweep_tables(spec: SweepSpec, cells: Sequence[Cell], aggregates: Sequence[CellAggregate]) -> tuple[Any, Any]:
    """(sweep.csv's table, sweep_claims.csv's table) as pandas DataFrames, cells in grid order."""
    import pandas as pd

    rows, claims = [], []
    for cell, agg in zip(cells, aggregates, strict=True):
        factors = _factor_columns(spec, cell)
        verdicts: dict[str, Any] = {}
        for h in agg.hypotheses:
            verdicts[f"{h.code}_verdict"] = h.verdict
            verdicts[f"{h.code}_effect_dz"] = h.effect_dz
            for i, c in enumerate(h.claims, start=1):
                claims.append({"cell": cell.id, **factors, "hypothesis": h.code, "claim": i, "holds": c.holds,
                               "effect_dz": c.effect_dz, "text": c.text})
        rows += [{"cell": cell.id, **factors, **r, **verdicts} for r in agg.rows]
    return pd.DataFrame(rows), pd.DataFrame(claims)


def _share(n: int, of: int) -> str:
    return f"{n} of {of} cell{'s' if of != 1 else ''}"


def _verdict_kind(verdict: str) -> str:
    return "partly supported" if verdict.startswith("partly") else verdict


def sweep_markdown(spec: SweepSpec, cells: Sequence[Cell], aggregates: Sequence[CellAggregate],
                   heatmaps: Sequence[str]) -> str:
    """sweep.md: the sweep's set-up, then per hypothesis where it holds, overall and by each factor's value."""
    lines = [f"# Sweep {spec.source}", "",
             f"**These data are simulated.** {len(cells)} cell(s) of {spec.participants} simulated participant(s) "
             f"each (pilot seed {spec.seed}: the same people in every cell), base protocol "
             f"`{spec.protocol_path.name}`. Each cell is a pilot with its own database under `cells/<cell>/`; "
             "the verdicts are the analysis's own (`analysis/hypotheses.py`, default options), on each cell.", ""]
    if spec.factors:
        lines += ["Factors: " + "; ".join(f"`{f.name}` = {', '.join(value_text(v) for v in f.values)}"
                                          for f in spec.factors) + ".", ""]
    if not aggregates:
        return "\n".join(lines) + "\n"
    for index, h0 in enumerate(aggregates[0].hypotheses):
        lines += [f"## {h0.code}", "", f"*{h0.statement}*", ""]
        by_kind: dict[str, list[Cell]] = {}
        for cell, agg in zip(cells, aggregates, strict=True):
            by_kind.setdefault(_verdict_kind(agg.hypotheses[index].verdict), []).append(cell)
        for kind in ("supported", "partly supported", "not supported", "cannot be tested"):
            members = by_kind.get(kind, [])
            if not members:
                continue
            listed = "; ".join(c.describe() for c in members[:12]) + ("; ..." if len(members) > 12 else "")
            lines.append(f"- {kind.capitalize()} in {_share(len(members), len(cells))}: {listed}.")
        lines.append("")
        if set(by_kind) != {"cannot be tested"}:
            for f in spec.factors:
                if len(f.values) < 2:
                    continue
                parts = []
                for v in f.values:
                    kinds = Counter(_verdict_kind(agg.hypotheses[index].verdict)
                                    for cell, agg in zip(cells, aggregates, strict=True) if cell.value(f.name) == v)
                    parts.append(f"at {value_text(v)} " + ", ".join(f"{k} in {n}" for k, n in kinds.items())
                                 + f" (of {sum(kinds.values())})")
                lines.append(f"- By `{f.name}`: {'; '.join(parts)}.")
        effects = [agg.hypotheses[index].effect_dz for agg in aggregates]
        known = [e for e in effects if e is not None]
        if known:
            lines.append(f"- Effect size of its first claim (Cohen's d_z, positive favours VOSA): from "
                         f"{min(known):.2f} to {max(known):.2f} over the cells.")
        if f"heatmap_{h0.code}" in heatmaps:
            lines += ["", f"![{h0.code}](heatmap_{h0.code}.png)"]
        lines.append("")
    lines += ["Per cell, task, treatment and measure: `sweep.csv`; every claim with its sentence and d_z: "
              "`sweep_claims.csv`; each cell's full report: `cells/<cell>/analysis/report.md`.", ""]
    return "\n".join(lines)


def heatmap_figures(spec: SweepSpec, cells: Sequence[Cell], aggregates: Sequence[CellAggregate]) -> dict[str, Any]:
    """{"heatmap_<H>": matplotlib Figure} for the sweep's two heat-map factors; empty without them."""
    import numpy as np
    from matplotlib.figure import Figure

    if spec.heatmap is None or not aggregates:
        return {}
    row_factor, col_factor = (spec.factor(n) for n in spec.heatmap)
    figures = {}
    for index, h0 in enumerate(aggregates[0].hypotheses):
        scores = np.full((len(row_factor.values), len(col_factor.values)), np.nan)
        labels = [["" for _ in col_factor.values] for _ in row_factor.values]
        for i, rv in enumerate(row_factor.values):
            for j, cv in enumerate(col_factor.values):
                group = [agg.hypotheses[index] for cell, agg in zip(cells, aggregates, strict=True)
                         if cell.value(row_factor.name) == rv and cell.value(col_factor.name) == cv]
                known = [h.score for h in group if not math.isnan(h.score)]
                if known:
                    scores[i, j] = sum(known) / len(known)
                if len(group) == 1:
                    h = group[0]
                    dz = "" if h.effect_dz is None else f"\nd_z {h.effect_dz:.2f}"
                    labels[i][j] = _verdict_kind(h.verdict).replace(" ", "\n", 1) + dz
                elif known:
                    labels[i][j] = f"{scores[i, j]:.2f}\n({len(group)} cells)"
        fig = Figure(figsize=(1.6 + 1.5 * len(col_factor.values), 1.2 + 1.0 * len(row_factor.values)))
        ax = fig.add_subplot()
        image = ax.imshow(np.ma.masked_invalid(scores), cmap="RdYlGn", vmin=0.0, vmax=1.0, aspect="auto")
        for i in range(len(row_factor.values)):
            for j in range(len(col_factor.values)):
                ax.text(j, i, labels[i][j] or "cannot\nbe tested", ha="center", va="center", fontsize=7)
        ax.set_xticks(range(len(col_factor.values)), [value_text(v) for v in col_factor.values])
        ax.set_yticks(range(len(row_factor.values)), [value_text(v) for v in row_factor.values])
        ax.set_xlabel(col_factor.name)
        ax.set_ylabel(row_factor.name)
        ax.set_title(f"{h0.code}: share of its claims that hold (simulated)", fontsize=9)
        fig.colorbar(image, ax=ax, fraction=0.046, pad=0.04)
        figures[f"heatmap_{h0.code}"] = fig
    return figures


def write_sweep_outputs(out_dir: Path, spec: SweepSpec, cells: Sequence[Cell],
                        aggregates: Sequence[CellAggregate]) -> list[Path]:
    """Write sweep.csv, sweep_claims.csv, the heat maps and sweep.md into ``out_dir``; the paths written."""
    from analysis.figures import render

    table, claims = sweep_tables(spec, cells, aggregates)
    written = [write_atomic(out_dir / "sweep.csv", table.to_csv(index=False, float_format="%.10g")),
               write_atomic(out_dir / "sweep_claims.csv", claims.to_csv(index=False, float_format="%.10g"))]
    figures = heatmap_figures(spec, cells, aggregates)
    for stem, fig in figures.items():
        for fmt, content in render(fig).items():
            written.append(write_atomic(out_dir / f"{stem}.{fmt}", content))
    written.append(write_atomic(out_dir / "sweep.md", sweep_markdown(spec, cells, aggregates, list(figures))))
    return written
