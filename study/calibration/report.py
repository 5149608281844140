"""``calibration.md`` and its figure: every target against the pilots at the fitted parameters.

For each target (fit and held out): the paper's value (with its standard error where given), the median and the
90 % interval (5th to 95th percentile) of the statistic over the check pilots (pilots at the fitted parameters
with different seeds), whether the paper's value lies inside that interval, and what the target was used for
(the population fit, the response fit, or held out: never used by the fit, computed only here). Then the free
parameters (prior, posterior median and 90 % interval) and, where the run has Likert targets and simulated
answers, the response-model fit (``study.calibration.responses``). With a response fit, every target that
depends on the answers (``Target.answers``: Likert items, significant items, preferences) is computed on the
check pilots re-answered (``study.calibration.reanswer``, each pilot's own seed) out of sample, by cross-fitting
(``fold_models``): check pilot i is in fold i mod ``spec.response_folds`` and is re-answered by the model fitted
on the other folds' pilots, never by one fitted on its own answers; time, input and failure targets as the
pilots ran. The model written (``responses.toml``, ``fitted.toml``'s ``[responses]``) is the fit on all the
check pilots. The figure ``calibration.png`` (and .pdf)
shows each target's interval and median on a common scale: (statistic - paper's value) / scale, the scale
being the paper's standard error where given, else the check pilots' SD (1 where that is 0).

Written with the fitted population's ``fitted.toml``, the posterior's samples ``posterior.csv`` and, with a
response fit, ``responses.toml`` (the fitted ``[responses]`` table a pilot reads); every file through a
temporary file and a rename.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

from analysis.io import write_atomic
from study.calibration.spec import CalibrationSpec, Target

if TYPE_CHECKING:
    from study.calibration.responses import ItemFit
    from study.responses import ResponseModel

Model = TypeVar("Model")
FIGURE_LIMIT = 10.0  # the figure's x range, in scales either side of the paper's value

REPORT_FILE = "calibration.md"
FIGURE_STEM = "calibration"
RESPONSES_FILE = "responses.toml"
USES = {"population": "fitted (population)", "responses": "fitted (responses)", "held_out": "held out"}


@dataclass(frozen=True)
class TargetRow:
    """A target's line of the report: the target, the check pilots' median and 5th / 95th percentiles (NaN
    when no pilot gave the statistic), how many pilots gave it, and whether the paper's value lies inside."""

    target: Target
    median: float
    low: float
    high: float
    pilots: int

    @property
    def inside(self) -> bool | None:
        if not math.isfinite(self.low):
            return None
        return self.low <= self.target.value <= self.high


@dataclass(frozen=True)
class ReportFiles:
    """What the report wrote: its files, the response fit on all the check pilots (``ItemFit`` per item, or
    None), its model (None without a fit), the check pilots' statistics it reports (rows: pilots; the answer
    targets' columns re-answered out of sample) and, per check pilot, the model that re-answered it (its
    fold's; empty without a fit)."""

    paths: tuple[Path, ...]
    responses: Any
    model: Any = None
    checks: np.ndarray | None = None
    answered_by: tuple[Any, ...] = ()


def target_rows(spec: CalibrationSpec, checks: np.ndarray) -> list[TargetRow]:
    """One row per target of ``spec.all_targets`` from the check pilots' statistics (rows: pilots)."""
    rows = []
    for j, target in enumerate(spec.all_targets):
        values = checks[:, j][np.isfinite(checks[:, j])] if checks.size else np.empty(0)
        if len(values):
            low, median, high = (float(v) for v in np.quantile(values, [0.05, 0.5, 0.95]))
        else:
            low = median = high = math.nan
        rows.append(TargetRow(target, median, low, high, len(values)))
    return rows


def _num(v: float) -> str:
    if not math.isfinite(v):
        return "n/a"
    return f"{v:.3g}" if abs(v) < 1000 else f"{v:.0f}"


def _table(rows: Sequence[TargetRow], pilots: int) -> list[str]:
    """The report's table of ``rows``; an interval over fewer than all ``pilots`` (a statistic some pilots
    cannot give, as a mean among people no pilot has) says over how many."""
    out = ["| target | statistic | paper | simulated median | 90 % interval | paper inside | use |",
           "|---|---|---|---|---|---|---|"]
    for r in rows:
        t = r.target
        paper = _num(t.value) + (f" ± {_num(t.se)}" if t.se is not None else "")
        inside = {True: "yes", False: "**no**", None: "n/a"}[r.inside]
        over = f" ({r.pilots} of {pilots} pilots)" if 0 < r.pilots < pilots else ""
        out.append(f"| `{t.id}` | {t.describe()} | {paper} | {_num(r.median)} | [{_num(r.low)}, {_num(r.high)}]"
                   f"{over} | {inside} | {USES[t.fitted_by]} |")
    return out


def figure(rows: Sequence[TargetRow], checks: np.ndarray) -> Any:
    """The forest plot of the module docstring (a matplotlib Figure): each target's 90 % interval and median
    against the paper's value, on the fit's scale (``transformed``: logarithms of F and p values), divided by
    the paper's standard error where it gives one, else by the check pilots' SD; clipped at ``FIGURE_LIMIT``
    (a triangle at the edge), so that one far-off target does not flatten the others."""
    from matplotlib.figure import Figure

    from study.calibration.statistics import transformed

    fig = Figure(figsize=(8.0, 1.2 + 0.28 * len(rows)))
    ax = fig.add_subplot()
    colours = {"population": "tab:blue", "responses": "tab:green", "held_out": "tab:orange"}
    for i, r in enumerate(rows):
        stat = r.target.statistic
        values = checks[:, i][np.isfinite(checks[:, i])] if checks.size else np.empty(0)
        spread = float(np.std([transformed(stat, v) for v in values])) if len(values) > 1 else 1.0
        scale = r.target.se if r.target.se is not None else spread
        scale = scale if scale > 0 else 1.0
        paper = transformed(stat, r.target.value)

        def place(v: float, stat: str = stat, paper: float = paper, scale: float = scale) -> float:
            return float(np.clip((transformed(stat, v) - paper) / scale, -FIGURE_LIMIT, FIGURE_LIMIT))

        y = len(rows) - 1 - i
        if math.isfinite(r.low):
            ax.plot([place(r.low), place(r.high)], [y, y], color=colours[r.target.fitted_by], linewidth=2.5)
            median = place(r.median)
            clipped = abs(median) >= FIGURE_LIMIT
            ax.plot([median], [y], (">" if median > 0 else "<") if clipped else "o", color="black",
                    markersize=3.5)
    ax.axvline(0.0, color="grey", linewidth=0.8)
    ax.set_yticks(range(len(rows)), [r.target.id for r in reversed(rows)], fontsize=7)
    ax.set_xlim(-FIGURE_LIMIT - 0.5, FIGURE_LIMIT + 0.5)
    ax.set_xlabel("(simulated - paper) / scale, on the fit's scale (logs of F and p): the paper's SE where given, "
                  f"else the pilots' SD; clipped at {FIGURE_LIMIT:g}", fontsize=7)
    ax.set_title("90 % interval over the check pilots (blue: population fit, green: response fit, "
                 "orange: held out); dot: median", fontsize=8)
    fig.tight_layout()
    return fig


def write_report(spec: CalibrationSpec, out: Path, samples: np.ndarray, fitted: dict[str, float],
                 checks: np.ndarray, simulations: int, wall_s: float,
                 total_wall_s: float | None = None, uncovered_targets: Sequence[str] = ()) -> ReportFiles:
    """Write calibration.md, its figure, fitted.toml, posterior.csv and (with Likert targets and simulated
    answers) responses.toml into ``out``. wall_s: s, this run's wall time until the report; total_wall_s: s,
    the calibration's over all its runs (None: this run is all of it). uncovered_targets: the fit targets the
    final posterior left out of its input (the simulations do not cover them, ``Posterior.uncovered``)."""
    from analysis.figures import render
    from study.calibration.runner import check_folder, write_fitted

    written: list[Path] = []
    fits = model = None
    answered_by: list[Any] = []
    response_lines: list[str] = []
    if spec.response_targets:
        dbs = [check_folder(out, i) / "pilot.db" for i in range(spec.budget.check_pilots)]
        if all(db.is_file() for db in dbs):
            fits, model, response_lines = _response_fit(spec, dbs, out, written)
            # Unfitted (no Likert cells), the hand-set model saw no pilot: nothing to cross-fit.
            answered_by = fold_models(dbs, spec.response_folds, lambda train: fit_response_model(spec, train)[1]) \
                if fits else [model] * len(dbs)
            checks = reanswered_checks(spec, dbs, answered_by, checks)
        else:
            response_lines = ["The response model was not fitted: the simulator stores no simulated answers "
                              "(only the pilot simulator does)."]
    # fitted.toml carries the fitted response model as its [responses] table: the file is a whole population.
    written[:0] = write_fitted(spec, out, fitted, samples, simulations, None if not fits else model)
    rows = target_rows(spec, checks)
    fig = figure(rows, checks)
    for fmt, content in render(fig).items():
        written.append(write_atomic(out / f"{FIGURE_STEM}.{fmt}", content))
    fit_rows = [r for r in rows if r.target.fitted_by != "held_out"]
    held = [r for r in rows if r.target.fitted_by == "held_out"]
    inside = [r for r in fit_rows if r.inside]
    sim = spec.simulator
    lines = [
        f"# Calibration: {spec.title or spec.path.name}", "",
        f"**These data are simulated.** Written by `vosa-study calibrate {spec.source}` on "
        f"{datetime.now(UTC):%Y-%m-%d %H:%M} UTC; simulator `{sim.kind}`"
        + (f" (protocol `{sim.protocol.name}`)" if sim.protocol is not None else "")
        + f", {sim.participants} participants per simulated pilot; {spec.budget.rounds} round(s) of "
        f"{spec.budget.simulations} simulated pilots ({simulations} run in all), fit seed {spec.fit_seed}; "
        f"{spec.budget.check_pilots} check pilots at the fitted parameters with seeds {spec.check_seed} to "
        f"{spec.check_seed + spec.budget.check_pilots - 1}; {(total_wall_s or wall_s) / 60:.1f} min of wall time in "
        f"all its runs ({wall_s / 60:.1f} min in the last, until this report).",
        "",
        f"For {len(inside)} of {len(fit_rows)} fit targets the paper's value lies inside the simulated 90 % "
        "interval (the 5th to 95th percentile over the check pilots)"
        + (f"; every answer target out of sample, on pilots re-answered by a response model fitted on other "
           f"pilots ({spec.response_folds} folds, \"Response model\" below)." if answered_by and fits else "."), "",
        "## Fit targets", "", *_table(fit_rows, len(checks)), "",
    ]
    if held:
        lines += ["## Held-out targets", "",
                  "Never used by the fit: computed once, on the check pilots, and reported as they came out.", "",
                  *_table(held, len(checks)), ""]
    lines += [f"![targets]({FIGURE_STEM}.png)", "", "## Free parameters", "",
              "| parameter | prior | posterior median | 90 % interval |", "|---|---|---|---|"]
    for j, p in enumerate(spec.parameters):
        low, high = np.quantile(samples[:, j], [0.05, 0.95])
        lines.append(f"| `{p.name}` | uniform [{p.low:g}, {p.high:g}] | {fitted[p.name]:.4g} | "
                     f"[{low:.4g}, {high:.4g}] |")
    lines += ["", f"The fitted population (the posterior medians) is `fitted.toml`; the posterior's "
                  f"{len(samples)} samples are `posterior.csv`.", ""]
    if uncovered_targets:
        lines += ["Left out of the posterior's input, because the fit simulations do not cover them (every "
                  "simulation gave the same value, or the paper's value lies outside all of theirs, where the "
                  "network has seen no data): " + ", ".join(f"`{t}`" for t in uncovered_targets) + ".", ""]
    if response_lines:
        lines += ["## Response model", "", *response_lines, ""]
    written.append(write_atomic(out / REPORT_FILE, "\n".join(lines)))
    return ReportFiles(tuple(written), fits, model, checks, tuple(answered_by))


def fit_response_model(spec: CalibrationSpec, dbs: Sequence[Path]) -> tuple[list[ItemFit], ResponseModel]:
    """The response fit (``study.calibration.responses.fit_responses``) of the fit targets' Likert cells on the
    stored answers of the pilots in ``dbs``, and its model."""
    from study.calibration.responses import fit_responses, fitted_model, likert_cells, read_answers

    fits = fit_responses(read_answers(dbs), likert_cells(spec), prior_sd=spec.response_prior_sd)
    return fits, fitted_model(fits)


def fold_models(dbs: Sequence[Path], folds: int, fit: Callable[[list[Path]], Model]) -> list[Model]:
    """Per pilot of ``dbs``, the model that re-answers it: pilot i is in fold i mod ``folds`` and is answered
    by ``fit`` of the pilots of every other fold (one fit per fold), so no pilot is answered by a model fitted
    on its own answers. 2 <= folds <= len(dbs) (the calibration file's ``[response_fit] folds``)."""
    if not 2 <= folds <= len(dbs):
        raise ValueError(f"{folds} folds of {len(dbs)} pilots: expected 2 to {len(dbs)}")
    by_fold = [fit([db for i, db in enumerate(dbs) if i % folds != f]) for f in range(folds)]
    return [by_fold[i % folds] for i in range(len(dbs))]


def reanswered_checks(spec: CalibrationSpec, dbs: Sequence[Path], models: Sequence[Any],
                      checks: np.ndarray) -> np.ndarray:
    """``checks`` (rows: the check pilots of ``dbs``; columns: ``spec.all_targets``) with every target that
    depends on the answers computed on pilot i re-answered with ``models[i]`` (its own seed); the other columns
    as they are."""
    from study.calibration.reanswer import reanswer, with_answers
    from study.calibration.statistics import PilotTables, compute
    from study.storage import StudyStore

    columns = [j for j, t in enumerate(spec.all_targets) if t.answers]
    out = np.array(checks, dtype=float, copy=True)
    for i, (db, model) in enumerate(zip(dbs, models, strict=True)):
        with StudyStore.open(db, verify=False) as store:
            item_ids = store.protocol.questionnaire.item_ids
        tables = with_answers(PilotTables.from_database(db), reanswer(db, model), item_ids)
        for j in columns:
            target = spec.all_targets[j]
            out[i, j] = compute(target.statistic, target.mapping(), tables)
    return out


def _response_fit(spec: CalibrationSpec, dbs: Sequence[Path], out: Path,
                  written: list[Path]) -> tuple[Any, Any, list[str]]:
    """Fit the response model to the Likert cells of the fit targets on the check pilots' stored features;
    write ``responses.toml``; (the fits, the fitted model, the report's lines). Without Likert cells (answer
    targets of other kinds only) the model is the hand-set one, unfitted."""
    from study.calibration.responses import likert_cells, responses_toml
    from study.responses import HAND_SET_RESPONSES

    if not likert_cells(spec):
        return [], HAND_SET_RESPONSES, ["No Likert cell means among the fit targets: the answer targets are "
                                        "computed with the hand-set response model."]
    fits, model = fit_response_model(spec, dbs)
    header = (f"Fitted by vosa-study calibrate from {spec.path.name}: ordered probit per item on the features of "
              f"the {len(dbs)} check pilots' simulated answers,\nagainst the fit targets' Likert cell means and "
              "standard errors (study.calibration.responses); the [responses] table a pilot reads.")
    written.append(write_atomic(out / RESPONSES_FILE, responses_toml(model, fits, header)))
    lines = [f"An ordered probit per item on the stored features of the check pilots' simulated answers, fitted "
             f"to the fit targets' Likert cell means, each weight and cut point with a normal prior of SD "
             f"{spec.response_prior_sd:g} probit units around the hand-set model's (`{RESPONSES_FILE}`: the "
             "fitted `[responses]` table, the fit on all the check pilots). Every answer target above, fit and "
             "held out, is computed out of sample, by "
             f"cross-fitting over {spec.response_folds} folds of the check pilots ({_folds_text(spec)}): each "
             "fold's pilots re-answered (each with its own seed) by the model fitted on the other folds' pilots. "
             "The full fit's mean answer per cell (in sample) against the paper's:",
             "", "| item | task | treatment | paper | fitted model |", "|---|---|---|---|---|"]
    for f in fits:
        for task, treatment, paper, predicted in f.cells:
            lines.append(f"| {f.item} | {task} | {treatment} | {paper:.2f} | {predicted:.2f} |")
        if f.fixed:
            lines.append(f"| {f.item} | (left at the hand-set prior: {', '.join(f.fixed)}, not identified by the data) "
                         "| | | |")
    lines += ["", "Fitted cut points (scale points, between the answers 1|2 ... 6|7; hand-set 1.5 ... 6.5):", "",
              "| item | cut points |", "|---|---|"]
    lines += [f"| {f.item} | {', '.join(f'{c:.2f}' for c in model.cut_points_for(f.item))} |" for f in fits]
    return fits, model, lines


def _folds_text(spec: CalibrationSpec) -> str:
    """The folds in words: "fold 1: c01, c03 (seeds 1000, 1002); fold 2: ..." (``runner.check_folder``'s names)."""
    k = spec.response_folds
    parts = []
    for f in range(k):
        members = [i for i in range(spec.budget.check_pilots) if i % k == f]
        parts.append(f"fold {f + 1}: {', '.join(f'c{i + 1:02d}' for i in members)} (seeds "
                     f"{', '.join(str(spec.check_seed + i) for i in members)})")
    return "; ".join(parts)
