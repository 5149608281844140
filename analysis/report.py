"""``report.md``: the hypotheses in plain sentences with APA-style statistics, the results per task and
measure, Table I, the figures and the data's caveats (who was dropped and why, sphericity, simulated data,
which attempt counted). Only composition: every number comes from ``analysis.results``."""

from __future__ import annotations

from collections import defaultdict

from analysis import apa
from analysis.hypotheses import Hypothesis
from analysis.measures import treatment_key
from analysis.results import StudyResults

CORRECTION_WORDS: dict[str, str] = {
    "none": "uncorrected, as the paper did",
    "holm": "Holm-corrected",
    "bonferroni": "Bonferroni-corrected",
}


def _simulated_sentence(simulated: str) -> str:
    return {
        "all": "**These data are simulated**: every participant is a simulated participant, so nothing here is "
               "evidence about people; it shows what the protocol and the analysis do.",
        "some": "**Some participants are simulated** (the data's `simulated` column); their answers are not "
                "people's.",
        "none": "The data mark every participant as a real (not simulated) participant.",
        "unknown": "The data do not say whether participants are simulated (no `simulated` column).",
    }[simulated]


def caveats(results: StudyResults) -> list[str]:
    """The data's caveats, one Markdown bullet each (without the bullet)."""
    data, o = results.data, results.options
    out = [_simulated_sentence(data.simulated)]
    by_drop: dict[tuple[str, str, str], list[str]] = defaultdict(list)
    for e in results.entries:
        for d in e.record["dropped"]:
            by_drop[(d["participant"], e.record["task"], d["reason"])].append(e.record["measure"])
    if by_drop:
        lines = [f"{p} from {task} ({', '.join(ms)}): {reason}" for (p, task, reason), ms in sorted(by_drop.items())]
        out.append("Participants dropped from a test because a cell was missing (complete cases only): "
                   + "; ".join(lines) + ".")
    else:
        out.append("No participant was dropped: every participant has every cell.")
    out.append(f"Attempts: {data.attempt_summary}.")
    out.extend(f"Attempt left out: {note}." for note in data.attempt_notes)
    violated = []
    for e in results.entries:
        if e.sphericity_violated(o.alpha):
            rm = e.record["rm_anova"]
            violated.append(f"{e.record['task']} / {e.record['measure']} (W = {apa.unit_interval(rm['mauchly_W'])}, "
                            f"{apa.p_value(rm['mauchly_p'])}, ε = {apa.unit_interval(rm['eps_gg'])})")
    if violated:
        out.append("Mauchly's test rejects sphericity (p < alpha) in " + "; ".join(violated)
                   + ("; there the Greenhouse-Geisser corrected p decides." if o.anova == "rm" else
                      "; the between-subjects ANOVA used here ignores this."))
    else:
        out.append("Mauchly's test rejects sphericity nowhere.")
    if o.anova == "between":
        out.append("The omnibus test used here is the paper's between-subjects one-way ANOVA (F(2, 51) for 18 "
                   "participants), which treats each participant's observations as independent; the design "
                   "calls for the repeated-measures ANOVA (F(2, 34)), which results.json holds beside it.")
    else:
        out.append("The paper reported a between-subjects one-way ANOVA (F(2, 51) for 18 participants); this "
                   "report uses the repeated-measures ANOVA the within-subjects design calls for (F(2, 34)); the "
                   "paper's is in results.json under between_anova.")
    out.append("The Likert items are ordinal: Friedman and Wilcoxon signed-rank tests (Holm) are in results.json "
               "beside the parametric tests the paper used.")
    if data.ignored_measures:
        out.append("Measures in the data that this analysis does not know, left out: "
                   + ", ".join(data.ignored_measures) + ".")
    if data.preferences is None:
        out.append("The data hold no preferences, so Fig. 5 is not drawn.")
    for e in results.entries:
        out.extend(f"{e.record['task']} / {e.record['measure']}: {note}." for note in e.record["notes"])
    return out


def _directions(results: StudyResults) -> str:
    """Which measures are better low and which high, from the data's vocabulary (the protocol's items)."""
    spell = results.data.spell
    present = results.data.measure_keys
    vocabulary = results.data.vocabulary
    lower = [spell(k) for k in present if vocabulary.measure(k).lower_is_better]
    higher = [spell(k) for k in present if not vocabulary.measure(k).lower_is_better]
    parts = [f"lower is better for {', '.join(lower)}" if lower else "",
             f"higher for {', '.join(higher)}" if higher else ""]
    return "; ".join(p for p in parts if p)


def _items_sentence(results: StudyResults) -> str:
    """The questionnaire's items as the analysis read them (label, direction, scale) and where from."""
    vocabulary, spell = results.data.vocabulary, results.data.spell
    items = [m for m in vocabulary if m.likert]
    listed = ", ".join(f"{spell(m.key)} (\"{m.label}\", {'lower' if m.lower_is_better else 'higher'} is better)"
                       for m in items)
    low, high = vocabulary.scale
    return f"- Questionnaire items, answered {low}-{high}, from {vocabulary.source}: {listed}."


def _results_table(results: StudyResults) -> list[str]:
    o, spell = results.options, results.data.spell
    ni_pair = f"{spell(treatment_key(o.treatment))} vs {spell(treatment_key(o.reference))}"
    lines = [
        "| Task | Measure | n | Repeated-measures ANOVA | Paper's between-subjects ANOVA "
        f"| Non-inferiority ({ni_pair}) |",
        "|---|---|---|---|---|---|",
    ]
    for e in results.entries:
        r = e.record
        rm = apa.anova(r["rm_anova"], "rm", corrected=e.sphericity_violated(o.alpha)) if r["rm_anova"] else "n/a"
        between = apa.anova(r["between_anova"], "between") if r["between_anova"] else "n/a"
        ni = r["noninferiority"]
        ni_text = "n/a" if ni is None else (
            f"{'non-inferior' if ni['noninferior'] else 'not shown'} at {ni['margin_pct']:g} %, "
            f"{apa.p_value(ni['p'])}; supported margin {apa.number(ni['smallest_margin_pct'], 1)} %"
        )
        lines.append(f"| {r['task']} | {r['measure']} | {r['n']} | {rm} | {between} | {ni_text} |")
    return lines


def _posthoc_lines(results: StudyResults) -> list[str]:
    o = results.options
    lines = []
    for e in results.entries:
        gate = e.omnibus_p(o.anova, o.alpha)
        if gate is None or gate >= o.alpha:
            continue
        unit = results.data.vocabulary.measure(e.measure_key).unit
        pairs = "; ".join(f"{row['a']} - {row['b']}: {apa.t_test(row, o.p_column, unit, p_label=o.correction)}"
                          for row in e.record["posthoc"])
        lines.append(f"- {e.record['task']} / {e.record['measure']}: {pairs}")
    return lines


def build_report(results: StudyResults, hypotheses: list[Hypothesis], table_markdown: str,
                 figures: list[str]) -> str:
    """The text of report.md. figures: the file names of the figures written (PNG), linked from the report."""
    data, o = results.data, results.options
    spell = data.spell
    lines = [
        "# VOSA study analysis",
        "",
        f"Source: `{data.source}`. {len(data.participants)} participants; tasks: "
        f"{', '.join(spell(t) for t in data.tasks)}; treatments: {', '.join(spell(t) for t in data.treatments)}.",
        "",
        _simulated_sentence(data.simulated),
        "",
        "## Settings",
        "",
        f"- Significance level alpha = {o.alpha:g} for every test.",
        "- Omnibus test: " + ("single-factor repeated-measures ANOVA (treatment within participants), "
                              "Greenhouse-Geisser corrected where Mauchly's test rejects sphericity."
                              if o.anova == "rm" else
                              "the paper's between-subjects one-way ANOVA (labelled as such; see the caveats)."),
        f"- Post-hoc: paired two-tailed t-tests for every pair, read only where the omnibus test rejects, "
        f"{CORRECTION_WORDS[o.correction]} (all of uncorrected, Holm and Bonferroni are in results.json).",
        f"- Non-inferiority of {spell(treatment_key(o.treatment))} against {spell(treatment_key(o.reference))}: "
        f"one-sided paired t-test at alpha against a margin of {o.margin_pct:g} % of "
        f"{spell(treatment_key(o.reference))}'s mean, with the {(1 - 2 * o.alpha) * 100:g} % CI of the difference; "
        f"{_directions(results)}.",
        _items_sentence(results),
        f"- Attempt that counts: {o.attempt} ({data.attempt_summary}).",
        "- Differences are always the first-named treatment minus the second.",
        "",
        "## Hypotheses",
        "",
    ]
    for h in hypotheses:
        lines += [f"### {h.code}: {h.verdict}", "", h.statement, ""]
        lines += [f"- {c.text}" for c in h.claims]
        lines.append("")
    lines += ["## Results per task and measure", "", *_results_table(results), ""]
    posthoc = _posthoc_lines(results)
    if posthoc:
        lines += ["### Post-hoc paired t-tests (where the omnibus test rejects)", "", *posthoc, ""]
    lines += ["## Table I: Likert responses", "", table_markdown.rstrip(), ""]
    if figures:
        lines += ["## Figures", ""]
        lines += [f"- [{name}]({name})" for name in figures]
        lines.append("")
    lines += ["## Caveats", ""]
    lines += [f"- {c}" for c in caveats(results)]
    return "\n".join(lines) + "\n"
