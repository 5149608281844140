"""The paper's figures, drawn with matplotlib's object API on the Agg canvas (no window, no global state).

- Fig. 3: the study's arbitration function alpha(c), from the [assistance] table of the protocol the study
  ran under (``study_arbitration``), computed by ``vosa.arbitration`` (the same code the assistance runs).
- Fig. 4: completion time and input magnitude per task and treatment: bars at the mean with standard-error
  bars, and every participant's value as a point (the complete cases the tests used).
- Fig. 5: preference counts per task (each treatment and "no preference").

Each ``figure_*`` returns a ``matplotlib.figure.Figure``; ``render`` turns one into PNG and PDF bytes.
"""

from __future__ import annotations

import io
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from analysis.data import StudyData
from analysis.measures import NO_PREFERENCE, ordered
from analysis.results import DV, SUBJECT, WITHIN, StudyResults
from study.protocol import assistance_from_text
from vosa.arbitration import ALPHA_MAX, DEFAULT_ALPHA_FUNCTION, default_alpha_params, make_alpha_function

# Colour-blind-safe (Okabe-Ito); the treatment's position picks the colour, so figures agree with each other.
PALETTE: tuple[str, ...] = ("#999999", "#E69F00", "#0072B2", "#009E73", "#CC79A7", "#56B4E9", "#D55E00")
FIG4_MEASURES: tuple[str, ...] = ("time_s", "input_magnitude")
FIG4_LABELS: dict[str, str] = {"time_s": "Completion time (s)", "input_magnitude": "Input magnitude"}
LABEL_MAX_CHARS = 32  # a figure's tick or legend label; the report and results.json keep the full names


def short(name: str, limit: int = LABEL_MAX_CHARS) -> str:
    """A name fit for a figure label: underscores as spaces, at most ``limit`` characters (an ellipsis marks
    the cut), so a long task or treatment name neither crashes the layout nor hides the plot."""
    text = " ".join(str(name).replace("_", " ").split())
    return text if len(text) <= limit else text[: limit - 1].rstrip() + "…"


def render(fig: Figure, dpi: int = 150) -> dict[str, bytes]:
    """The figure as {"png": bytes, "pdf": bytes}; the PDF carries no creation date, so reruns are identical."""
    FigureCanvasAgg(fig)
    out = {}
    for fmt in ("png", "pdf"):
        buffer = io.BytesIO()
        metadata = {"CreationDate": None} if fmt == "pdf" else {"Software": None}
        fig.savefig(buffer, format=fmt, dpi=dpi, bbox_inches="tight", metadata=metadata)
        out[fmt] = buffer.getvalue()
    return out


@dataclass(frozen=True)
class Arbitration:
    """The arbitration Fig. 3 draws: the alpha function's name (``vosa.arbitration.ALPHA_FUNCTIONS``), its
    parameters (unitless confidences; a sigmoid's steepness per unit of c), the cap alpha_max, and where
    they came from (shown in the figure)."""

    function: str = DEFAULT_ALPHA_FUNCTION
    params: Mapping[str, float] = field(default_factory=default_alpha_params)
    alpha_max: float = ALPHA_MAX
    source: str = "vosa's defaults: the data hold no protocol"


def study_arbitration(protocol: tuple[str, str] | None) -> Arbitration:
    """The arbitration of the study's protocol, ``protocol`` = (file name, text) as ``StudyData.protocol``
    keeps it (an export's ``materials/``, a database); ``vosa.arbitration``'s defaults when None (a tidy CSV).
    Only the [assistance] table is read (the rest may be of another version); a mistake in it raises its
    ConfigError."""
    if protocol is None:
        return Arbitration()
    name, text = protocol
    a = assistance_from_text(text, name)
    return Arbitration(a.alpha_function, dict(a.alpha_params), a.alpha_max, f"protocol {name}")


def alpha_curve(arbitration: Arbitration, points: int = 501) -> tuple[np.ndarray, np.ndarray]:
    """(c, alpha(c)) at ``points`` confidences on [0, 1], by ``vosa.arbitration.make_alpha_function``."""
    fn = make_alpha_function(arbitration.function, arbitration.alpha_max, **arbitration.params)
    c = np.linspace(0.0, 1.0, points)
    return c, np.array([fn(float(x)) for x in c])


def figure_arbitration(arbitration: Arbitration) -> Figure:
    """Fig. 3: alpha, the robot's share of the command, against the confidence c of the predicted goal."""
    c, alpha = alpha_curve(arbitration)
    fig = Figure(figsize=(4.0, 3.0))
    ax = fig.add_subplot()
    ax.plot(c, alpha, color=PALETTE[2], linewidth=2)
    ax.axhline(arbitration.alpha_max, color="0.6", linestyle=":", linewidth=1)
    ax.annotate(f"alpha_max = {arbitration.alpha_max:g}", (0.02, arbitration.alpha_max), xytext=(0, 4),
                textcoords="offset points", fontsize=8, color="0.35")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("Confidence c(t)")
    ax.set_ylabel("Arbitration α")
    params = ", ".join(f"{k} {v:g}" for k, v in arbitration.params.items())
    ax.set_title(f"Arbitration function ({arbitration.function}: {params})\n{short(arbitration.source, 60)}",
                 fontsize=9)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def figure_measures(results: StudyResults, seed: int = 0) -> Figure:
    """Fig. 4: one panel per objective measure (time, input); per task, one bar per treatment at the mean
    with +- 1 standard error, and each participant's value as a jittered point."""
    data = results.data
    measures = [m for m in FIG4_MEASURES if any(e.measure_key == m for e in results.entries)]
    if not measures:
        raise ValueError("no time_s or input_magnitude in the data")
    treatments = data.treatments
    rng = np.random.default_rng(seed)
    fig = Figure(figsize=(5.0 * len(measures), 3.8))
    axes = [fig.add_subplot(1, len(measures), i + 1) for i in range(len(measures))]
    width = 0.8 / max(len(treatments), 1)
    for ax, measure in zip(axes, measures, strict=True):
        tasks = [t for t in data.tasks if results.entry(t, measure) is not None]
        # Each treatment is named at its first bar: the first task may have none for it (every attempt failed).
        labelled: set[str] = set()
        for ti, task in enumerate(tasks):
            entry = results.entry(task, measure)
            assert entry is not None
            for key, stats in zip(entry.treatment_keys, entry.record["treatments"], strict=True):
                j = treatments.index(key)
                x = ti - 0.4 + width * (j + 0.5)
                colour = PALETTE[j % len(PALETTE)]
                values = entry.data.loc[entry.data[WITHIN] == stats["treatment"], DV].to_numpy(float)
                # Many participants would hide the bar: fade the points as N grows, keep the mean and SE on top.
                fade = 0.9 if len(values) <= 50 else max(0.08, 45.0 / len(values))
                jitter = rng.uniform(-width * 0.25, width * 0.25, size=len(values))
                ax.scatter(x + jitter, values, s=6, color=colour, edgecolors="black", linewidths=0.3, alpha=fade,
                           zorder=3)
                if stats["mean"] is not None:
                    ax.bar(x, stats["mean"], width * 0.9, color=colour, alpha=0.55, zorder=2,
                           label=None if key in labelled else short(stats["treatment"]))
                    labelled.add(key)
                    ax.errorbar(x, stats["mean"], yerr=stats["se"] or 0.0, fmt="_", color="black", markersize=12,
                                capsize=3, linewidth=1.2, zorder=5)
        ax.set_xticks(range(len(tasks)))
        ax.set_xticklabels([short(data.spell(t)) for t in tasks], fontsize=9)
        ax.set_ylabel(FIG4_LABELS[measure] if data.spell(measure) == measure else short(data.spell(measure)))
        top = max((float(np.nanmax(e.data[DV])) for t in tasks if (e := results.entry(t, measure)) is not None
                   and len(e.data)), default=1.0)
        ax.set_ylim(0, top * 1.25)
        ax.grid(axis="y", alpha=0.3)
    # The legend on the first panel with a bar (matplotlib warns about a legend with nothing to show).
    with_bars = [ax for ax in axes if ax.get_legend_handles_labels()[0]]
    if with_bars:
        with_bars[0].legend(fontsize=8, frameon=False, ncols=len(treatments), loc="upper left")
    n = len({p for e in results.entries if e.measure_key in measures for p in e.data[SUBJECT]})
    fig.suptitle(f"Mean ± standard error and each participant (N = {n})", fontsize=10)
    fig.tight_layout()
    return fig


def preference_counts(data: StudyData) -> dict[str, dict[str, int]]:
    """{task key: {treatment key or "no preference": count}} over the preference table, every option
    present (zero counts included) in the paper's order."""
    if data.preferences is None:
        raise ValueError("the data have no preferences")
    prefs = data.preferences
    options = [*data.treatments, *[k for k in ordered(set(prefs["preference_key"]), ()) if k not in
                                   data.treatments and k != NO_PREFERENCE], NO_PREFERENCE]
    tasks = ordered(set(prefs["task_key"]), tuple(data.tasks))
    counts = prefs.groupby(["task_key", "preference_key"]).size()
    return {t: {o: int(counts.get((t, o), 0)) for o in options} for t in tasks}


def figure_preferences(data: StudyData) -> Figure:
    """Fig. 5: how many participants preferred each treatment (or none) in each task."""
    counts = preference_counts(data)
    tasks = list(counts)
    options = list(next(iter(counts.values()))) if counts else []
    fig = Figure(figsize=(6.0, 3.4))
    ax = fig.add_subplot()
    width = 0.8 / max(len(options), 1)
    for j, option in enumerate(options):
        xs = np.arange(len(tasks)) - 0.4 + width * (j + 0.5)
        heights = [counts[t][option] for t in tasks]
        colour = "#FFFFFF" if option == NO_PREFERENCE else PALETTE[j % len(PALETTE)]
        label = NO_PREFERENCE if option == NO_PREFERENCE else short(data.spell(option))
        ax.bar(xs, heights, width * 0.9, color=colour, edgecolor="black", linewidth=0.6, label=label)
        for x, h in zip(xs, heights, strict=True):
            ax.annotate(str(h), (x, h), xytext=(0, 2), textcoords="offset points", ha="center", fontsize=7)
    ax.set_xticks(range(len(tasks)))
    ax.set_xticklabels([short(data.spell(t)) for t in tasks], fontsize=9)
    ax.set_ylabel("Participants")
    ax.set_title("Preferred treatment per task", fontsize=10)
    # Headroom above the tallest bar so the legend and the count labels never cover a bar.
    tallest = max((max(v.values(), default=0) for v in counts.values()), default=0)
    ax.set_ylim(0, tallest * 1.3 + 1)
    ax.legend(fontsize=8, frameon=False, ncols=min(len(options), 4), loc="upper center")
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return fig
