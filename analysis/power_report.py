"""The files of ``vosa-study power``: power.csv, power.png / power.pdf, power.md and power.json.

Everything is rendered in memory from a ``PowerStudy`` (``analysis.power``), then written as one folder by
the command (``study.outputs.publish``, as export and analyze): the folder holds the whole new set or what it
held before, never a mix.
"""

from __future__ import annotations

import hashlib
import json
import math
import platform
from importlib import metadata
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from analysis.figures import PALETTE, render
from analysis.hypotheses import HYPOTHESES
from analysis.power import ANALYTIC, ANALYTIC_BOUND, RESAMPLING, TARGET_POWER, VERDICT, PowerStudy, TestLabel
from analysis.report import CORRECTION_WORDS

POWER_FILES: tuple[str, ...] = ("power.csv", "power.png", "power.pdf", "power.md", "power.json")
PACKAGES: tuple[str, ...] = ("numpy", "scipy", "pandas", "pingouin", "statsmodels", "matplotlib")


def power_files(study: PowerStudy, source: str | Path) -> dict[str, str | bytes]:
    """Every output file's name and content."""
    files: dict[str, str | bytes] = {"power.csv": power_csv(study)}
    for fmt, content in render(power_figure(study)).items():
        files[f"power.{fmt}"] = content
    files["power.md"] = power_markdown(study)
    files["power.json"] = power_json(study, source)
    return files


def power_csv(study: PowerStudy) -> str:
    """power.csv: one row per hypothesis / claim / test, method and N; power and its 95 % Wilson interval
    (resampling only; empty for analytic rows)."""
    return study.table.to_csv(index=False, lineterminator="\n", float_format="%.4f")


def _verdict_rows(study: PowerStudy, code: str, method: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    t = study.table
    rows = t[(t["hypothesis"] == code) & (t["test"] == VERDICT) & (t["method"] == method)]
    return (rows["n"].to_numpy(int), rows["power"].to_numpy(float), rows["ci_low"].to_numpy(float),
            rows["ci_high"].to_numpy(float))


def power_figure(study: PowerStudy) -> Figure:
    """Power against N, one panel per hypothesis: resampling (points, 95 % Wilson interval), the analytic
    bound (line), and the 80 % line."""
    fig = Figure(figsize=(12.0, 6.6))
    axes = fig.subplots(2, 3, sharex=True, sharey=True).ravel()
    for ax, h in zip(axes, HYPOTHESES, strict=False):
        ax.axhline(TARGET_POWER, color="#555555", lw=0.8, ls="--")
        ax.set_title(h.code, loc="left", fontsize=11, fontweight="bold")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        if h.code in study.untestable:
            ax.text(0.5, 0.5, "cannot be tested\nfrom this source", ha="center", va="center", transform=ax.transAxes,
                    color="#777777")
            continue
        n, power, low, high = _verdict_rows(study, h.code, RESAMPLING)
        ax.errorbar(n, power, yerr=np.clip(np.vstack([power - low, high - power]), 0.0, None), fmt="o", ms=4, capsize=2,
                    color=PALETTE[2], label="resampling (the report's verdict), 95 % CI")
        n, bound, _, _ = _verdict_rows(study, h.code, ANALYTIC_BOUND)
        ax.plot(n, bound, "-", color=PALETTE[1], label="analytic bound (weakest test, pingouin)")
    for ax in axes[2:5]:
        ax.set_xlabel("participants N")
        ax.tick_params(labelbottom=True)
    for ax in axes[::3]:
        ax.set_ylabel("P(hypothesis supported)")
    legend = axes[5]
    legend.axis("off")
    drawn = next((ax for ax in axes[:5] if len(ax.lines) > 1), axes[0])
    handles, labels = drawn.get_legend_handles_labels()
    legend.legend([*handles, drawn.lines[0]], [*labels, "80 %"], loc="center", frameon=False)
    simulated = " (simulated participants)" if study.data.simulated == "all" else ""
    fig.suptitle(f"Power of H1-H5 from {Path(study.data.source).name}{simulated}: {study.settings.reps} resamples "
                 f"per N", fontsize=11)
    return fig


def _n_text(n: int | None, study: PowerStudy, method: str) -> str:
    if n is not None:
        return f"N = {n}"
    if method == RESAMPLING:
        return f"not reached by N = {study.n_grid[-1]}"
    return "never (an effect on the wrong side, or none)"


def _simulated_paragraph(simulated: str) -> str:
    return {
        "all": "**These data are simulated** (the data's `simulated` column is true for every participant). "
               "Powers computed from simulated participants say how the protocol and the analysis behave on the "
               "simulator's operator model; they say nothing about the effects in people, so they cannot size a "
               "study of people. Size it from a real pilot's data (docs/analysis.md, \"The planning workflow\").",
        "some": "**Some participants are simulated** (the data's `simulated` column). The resamples mix them with "
                "people; the powers describe that mixture, not people.",
        "none": "Every participant is marked as a person (not simulated).",
        "unknown": "The data do not say whether participants are simulated (no `simulated` column); if any are, "
                   "these powers say nothing about people.",
    }[simulated]


def power_markdown(study: PowerStudy) -> str:
    """power.md: in plain words, the N for 80 % per hypothesis, how the powers were computed, and what they
    can and cannot say."""
    data, s, o, plan = study.data, study.settings, study.settings.options, study.plan
    pool = len(data.participants)
    lines = [
        "# How many participants? Power of H1-H5",
        "",
        f"Source: `{data.source}`, {pool} participants. {_simulated_paragraph(data.simulated)}",
        "",
        "## N for 80 % power",
        "",
        "| Hypothesis | The report on the source | Resampling: N for 80 % | Analytic: N for 80 % (a lower bound) |",
        "|---|---|---|---|",
    ]
    for h in HYPOTHESES:
        if h.code in study.untestable:
            lines.append(f"| {h.code} | cannot be tested | - | - |")
            continue
        n80 = study.n80[TestLabel(h.code, "", "", VERDICT)]
        lines.append(f"| {h.code} | {study.source_verdicts[h.code]} | {_n_text(n80[RESAMPLING], study, RESAMPLING)} "
                     f"| {_n_text(n80[ANALYTIC_BOUND], study, ANALYTIC)} |")
    lines += ["", "In words:", ""]
    for h in HYPOTHESES:
        lines.append(f"- {_sentence(study, h.code)}")
    lines += [
        "",
        "## How it was computed",
        "",
        f"- **Resampling**: for each N in {', '.join(map(str, study.n_grid))}, {s.reps} resamples of N participants "
        f"drawn with replacement from the source's {pool} (seed {s.seed}). " + " ".join(plan.notes),
    ]
    if study.rounded:
        asked = ", ".join(f"{a} -> {u}" for a, u in study.rounded)
        lines.append(f"- N asked for that is not a whole block of {plan.block} was rounded up: {asked}.")
    lines += [
        "- Each resample is judged by the report's own verdict (`report.md`): for \"A better than B\", the "
        "repeated-measures ANOVA (Greenhouse-Geisser corrected where Mauchly's test rejects sphericity) must "
        f"reject at alpha = {o.alpha:g}, then the paired t-test of A and B ({CORRECTION_WORDS[o.correction]}) "
        "must reject with the difference on A's better side; for \"A not inferior to B\", the one-sided paired "
        f"test against a margin of {o.margin_pct:g} % of B's mean must reject. For the ratings the report quotes "
        "the Wilcoxon signed-rank test beside the t-test but decides by the t-test, and so does this. A "
        "hypothesis is supported when every claim holds. The power is the share of resamples that support it, "
        "with its 95 % Wilson interval.",
        "- **Analytic**: pingouin's `power_rm_anova` for the omnibus test (the source's generalised eta squared, "
        "mean correlation between treatments, and epsilon where sphericity is rejected) and `power_ttest` "
        "(paired) for the post-hoc test (the source's d_z, on the claim's side) and for the non-inferiority "
        "test (d = (mean difference - margin) / SD). A hypothesis needs every one of its tests to reject, so the "
        "analytic line per hypothesis is its weakest test's power: under the analytic model (normal data with "
        "the source's effect sizes) an upper bound, and its N for 80 % a lower bound on the N needed. Every "
        "test's own powers are in power.csv.",
        "",
        "## What resampling a small pool can and cannot say",
        "",
        f"- Resampling treats the {pool} participants as the whole population: the effects the pool shows are taken "
        "as the true effects. With a small pool those effects are themselves uncertain, so a power of 0.9 means "
        "\"0.9 if the effects are as this pool shows them\", not 0.9 for the next study. The Wilson interval "
        "covers only the Monte Carlo error of the resamples, not that uncertainty.",
        "- It cannot find an effect the pool does not show: a hypothesis the pool contradicts stays unsupported at "
        "every N, however large; and a pool that happens to show a large effect promises too much.",
        "- Resamples larger than the pool repeat participants, so variation between people is limited to what the "
        f"{pool} participants show; the analytic line assumes normal data with the same effect sizes and does not "
        "have that limit.",
    ]
    if pool < 6:
        lines.append(f"- **With only {pool} participants nothing here is an estimate**: resamples are copies of the "
                     "same few people, the SDs and correlations come from a handful of values, and the powers are "
                     "close to 0 or 1 by construction. Use this only to check that the tool runs on the data.")
    lines += [
        "",
        "## Settings",
        "",
        f"alpha = {o.alpha:g}; non-inferiority margin {o.margin_pct:g} % of SAG's mean; post-hoc tests "
        f"{CORRECTION_WORDS[o.correction]}; attempt rule {data.attempt_rule}; design: {plan.design or 'none known'}; "
        f"block {plan.block}; {s.reps} resamples per N; seed {s.seed}. All in power.json.",
    ]
    if study.untestable:
        lines += ["", "## Cannot be tested from this source", ""]
        lines += [f"- {code}: {why}" for code, why in study.untestable.items()]
    return "\n".join(lines) + "\n"


def _sentence(study: PowerStudy, code: str) -> str:
    if code in study.untestable:
        return f"{code} cannot be tested from these data."
    n80 = study.n80[TestLabel(code, "", "", VERDICT)]
    t = study.table
    rows = t[(t["hypothesis"] == code) & (t["test"] == VERDICT) & (t["method"] == RESAMPLING)]
    last = rows.iloc[-1]
    resampled = n80[RESAMPLING]
    if resampled is not None:
        at = rows[rows["n"] == resampled].iloc[0]
        first = (f"{code} is supported in 80 % of resamples from N = {resampled} (power {at['power']:.3f}, 95 % CI "
                 f"{at['ci_low']:.3f} to {at['ci_high']:.3f})")
    else:
        first = (f"{code} does not reach 80 % within N = {int(last['n'])} (power there {last['power']:.3f}, 95 % CI "
                 f"{last['ci_low']:.3f} to {last['ci_high']:.3f})")
    bound = n80[ANALYTIC_BOUND]
    second = (f"the analytic tests need at least N = {bound}" if bound is not None else
              "at least one of its tests never reaches 80 % analytically (its effect in the source is on the wrong "
              "side or nil)")
    return f"{first}; {second}."


def _source_hash(source: Path) -> str | None:
    """sha256 of a source file, or of an export folder's data files (names and contents, sorted)."""
    digest = hashlib.sha256()
    if source.is_file():
        digest.update(source.read_bytes())
        return digest.hexdigest()
    files = sorted(p for p in (source / "data" if (source / "data").is_dir() else source).glob("*.csv"))
    if not files:
        return None
    for p in files:
        digest.update(p.name.encode())
        digest.update(p.read_bytes())
    return digest.hexdigest()


def _finite(value: float) -> float | None:
    return value if math.isfinite(value) else None


def power_json(study: PowerStudy, source: str | Path) -> str:
    """power.json: the settings and versions that reproduce the run, and the N for 80 % per row family."""
    s, o, plan = study.settings, study.settings.options, study.plan
    path = Path(source)
    versions: dict[str, str | None] = {"python": platform.python_version()}
    for name in ("vosa-study", *PACKAGES):
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    document = {
        "source": str(path),
        "source_sha256": _source_hash(path),
        "participants": len(study.data.participants),
        "simulated": study.data.simulated,
        "n_asked": list(s.n_values),
        "n_grid": list(study.n_grid),
        "n_rounded": [{"asked": a, "used": u} for a, u in study.rounded],
        "reps": s.reps,
        "seed": s.seed,
        "protocol": plan.protocol,
        "design": plan.design,
        "design_block": plan.block,
        "balanced": plan.balanced,
        "sampling_notes": list(plan.notes),
        "alpha": o.alpha,
        "margin_pct": o.margin_pct,
        "correction": o.correction,
        "attempt_rule": study.data.attempt_rule,
        "target_power": TARGET_POWER,
        "ci": "95 % Wilson (statsmodels proportion_confint)",
        "source_verdicts": study.source_verdicts,
        "untestable": study.untestable,
        "n80": [{"hypothesis": lb.hypothesis, "task": lb.task, "measure": lb.measure, "test": lb.test,
                 **{method: n for method, n in by.items()}} for lb, by in study.n80.items()],
        "versions": versions,
    }
    return json.dumps(document, indent=2, allow_nan=False, default=_finite) + "\n"
