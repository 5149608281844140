"""The paper's Table I: Likert mean +- standard error per task and treatment, as CSV, Markdown and LaTeX.

One column per Likert item of the study's protocol, in its order, titled with the item's label and an arrow
for its direction (both from the protocol). Marks (stated under the table): the best mean of each task and
item is bold (highest; lowest for an item where lower is better, such as frustration; ties all bold). A
``*`` marks a treatment that differs significantly from every other treatment of the task on that item: the
omnibus ANOVA rejects and so does each of its post-hoc tests, at alpha under the chosen correction (the
reading of the paper's marks that fits its table). Means and standard errors are over the participants the
item's tests used (complete cases).
"""

from __future__ import annotations

from collections.abc import Callable

import pandas as pd

from analysis.measures import Measure
from analysis.results import StudyResults

TABLE_COLUMNS: tuple[str, ...] = ("task", "treatment", "item", "n", "mean", "se", "best", "significant")


def likert_table(results: StudyResults) -> pd.DataFrame:
    """One row per task x treatment x Likert item: columns ``TABLE_COLUMNS`` (mean and se on the items' scale;
    item: the data's spelling of the item)."""
    rows = []
    for entry in results.entries:
        info = results.data.vocabulary.measure(entry.measure_key)
        if not info.likert:
            continue
        stats = entry.record["treatments"]
        means = [s["mean"] for s in stats if s["mean"] is not None]
        best = (min(means) if info.lower_is_better else max(means)) if means else None
        for key, s in zip(entry.treatment_keys, stats, strict=True):
            others = [k for k in entry.treatment_keys if k != key]
            significant = bool(others) and all(entry.differs(key, o, results.options) for o in others)
            rows.append({
                "task": entry.record["task"], "treatment": s["treatment"], "item": entry.record["measure"],
                "n": s["n"], "mean": s["mean"], "se": s["se"],
                "best": best is not None and s["mean"] is not None and abs(s["mean"] - best) < 1e-12,
                "significant": significant,
            })
    return pd.DataFrame(rows, columns=list(TABLE_COLUMNS))


def table_csv(table: pd.DataFrame) -> str:
    """Table I as a tidy CSV (one row per task x treatment x item), means and SEs to 4 decimals."""
    return table.to_csv(index=False, float_format="%.4f", lineterminator="\n")


def _grid(table: pd.DataFrame,
          cell: Callable[[pd.Series], str]) -> tuple[list[str], list[tuple[str, str, list[str]]]]:
    """(item columns, rows of (task, treatment, cells)) in the table's own order, each cell made by ``cell``."""
    items = list(dict.fromkeys(table["item"]))
    rows = []
    for (task, treatment), group in table.groupby(["task", "treatment"], sort=False):
        by_item = {r["item"]: r for _, r in group.iterrows()}
        rows.append((str(task), str(treatment), [cell(by_item[i]) if i in by_item else "" for i in items]))
    return items, rows


def _items(results: StudyResults) -> dict[str, Measure]:
    """{the data's spelling of an item: its measure (label, direction)}, for the table's column titles."""
    return {e.record["measure"]: results.data.vocabulary.measure(e.measure_key) for e in results.entries}


def _title(item: Measure, down: str, up: str, escape: Callable[[str], str] = str) -> str:
    """A column's title: the item's label (through ``escape``) and its direction's arrow (``down`` when lower is
    better)."""
    return f"{escape(item.label)} ({down if item.lower_is_better else up})"


def _caption(results: StudyResults, table: pd.DataFrame) -> str:
    o = results.options
    n = int(table["n"].max()) if not table.empty else 0
    gate = "repeated-measures ANOVA" if o.anova == "rm" else "between-subjects ANOVA (the paper's)"
    corr = {"none": "uncorrected (the paper's)", "holm": "Holm", "bonferroni": "Bonferroni"}[o.correction]
    return (
        f"Likert questionnaire responses (mean ± standard error, up to {n} participants). Bold: best mean. "
        f"*: differs from every other treatment ({gate} and paired t-tests, {corr}, p < {o.alpha:g})."
    )


def table_markdown(results: StudyResults, table: pd.DataFrame) -> str:
    """Table I as a Markdown table, one row per task x treatment, with its caption below."""
    def cell(r: pd.Series) -> str:
        text = "–" if pd.isna(r["mean"]) else f"{r['mean']:.2f} ± {r['se']:.2f}" if not pd.isna(r["se"]) \
            else f"{r['mean']:.2f}"
        # Escaped: a bare * next to the bold markers would be read as emphasis.
        text += "\\*" if r["significant"] else ""
        return f"**{text}**" if r["best"] else text

    items, rows = _grid(table, cell)
    measures = _items(results)
    header = ["Task", "Method", *[_title(measures[i], "↓", "↑") for i in items]]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    previous = None
    for task, treatment, cells in rows:
        lines.append("| " + " | ".join([task if task != previous else "", treatment, *cells]) + " |")
        previous = task
    caption = _caption(results, table).replace("*:", "\\*:")
    return "\n".join(lines) + f"\n\n{caption}\n"


_LATEX_ESCAPES = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
                  "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}"}


def latex_escape(text: str) -> str:
    """``text`` with LaTeX's special characters escaped (``pick_and_place`` -> ``pick\\_and\\_place``)."""
    return "".join(_LATEX_ESCAPES.get(ch, ch) for ch in str(text))


def table_latex(results: StudyResults, table: pd.DataFrame) -> str:
    """Table I as a LaTeX ``table*`` with a booktabs ``tabular`` (needs ``\\usepackage{booktabs}``):
    columns Task, Method and one per item, a ``\\midrule`` between tasks."""
    def cell(r: pd.Series) -> str:
        if pd.isna(r["mean"]):
            return "--"
        text = f"{r['mean']:.2f} $\\pm$ {r['se']:.2f}" if not pd.isna(r["se"]) else f"{r['mean']:.2f}"
        text += "*" if r["significant"] else ""
        return f"\\textbf{{{text}}}" if r["best"] else text

    items, rows = _grid(table, cell)
    caption = latex_escape(_caption(results, table)).replace("±", r"$\pm$")
    measures = _items(results)
    header = ["Task", "Method", *[_title(measures[i], "$\\downarrow$", "$\\uparrow$", latex_escape) for i in items]]
    out = [
        r"\begin{table*}[t]",
        r"\centering",
        f"\\caption{{{caption}}}",
        r"\label{tab:likert}",
        f"\\begin{{tabular}}{{ll{'c' * len(items)}}}",
        r"\toprule",
        " & ".join(header) + r" \\",
        r"\midrule",
    ]
    previous = None
    for task, treatment, cells in rows:
        if previous is not None and task != previous:
            out.append(r"\midrule")
        first = latex_escape(task) if task != previous else ""
        out.append(" & ".join([first, latex_escape(treatment), *cells]) + r" \\")
        previous = task
    out += [r"\bottomrule", r"\end{tabular}", r"\end{table*}"]
    return "\n".join(out) + "\n"
