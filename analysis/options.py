"""The analysis's settings, as one frozen value (light: no pandas, so the command line can import it fast)."""

from __future__ import annotations

from dataclasses import dataclass

CORRECTIONS: tuple[str, ...] = ("holm", "bonferroni", "none")
ANOVA_KINDS: tuple[str, ...] = ("rm", "between")
ATTEMPT_RULES: tuple[str, ...] = ("successful", "first", "last")


@dataclass(frozen=True)
class AnalysisOptions:
    """What the analysis does with the data; every field is stated in the report.

    alpha: the significance level of every test (two-sided tests at alpha; the non-inferiority test one-sided
    at alpha, with its (1 - 2 alpha) CI). correction: which post-hoc p decides ("none", the paper's
    uncorrected p and the default, as design 4 says; "holm"; "bonferroni"); all three are always in
    results.json. margin_pct: the
    non-inferiority margin in percent of the reference treatment's mean (our default, 20 %, is a choice:
    the paper states none in advance, only the smallest margin its data support). anova: which omnibus test
    gates the post-hoc tests in the report: "rm" (repeated measures, correct for the within-subjects design)
    or "between" (the paper's between-subjects one-way ANOVA, labelled as such). treatment, reference: the
    non-inferiority pair (names matched without case). attempt: which attempt counts when a cell holds
    several ("successful", "first", "last"). Fig. 3's arbitration function is not an option: it is the
    study's own protocol's (``analysis.figures.study_arbitration``).
    """

    alpha: float = 0.05
    correction: str = "none"
    margin_pct: float = 20.0
    anova: str = "rm"
    treatment: str = "vosa"
    reference: str = "sag"
    attempt: str = "successful"

    def problems(self) -> list[str]:
        """What is wrong with these settings, one line each naming the option (empty when all is well)."""
        out = []
        if not 0.0 < self.alpha < 0.5:
            out.append(f"--alpha: expected a number between 0 and 0.5, got {self.alpha:g}")
        if self.correction not in CORRECTIONS:
            out.append(f"--correction: expected one of {', '.join(CORRECTIONS)}, got {self.correction!r}")
        if not 0.0 < self.margin_pct < 100.0:
            out.append(f"--margin: expected a percentage between 0 and 100, got {self.margin_pct:g}")
        if self.anova not in ANOVA_KINDS:
            out.append(f"--anova: expected one of {', '.join(ANOVA_KINDS)}, got {self.anova!r}")
        if self.attempt not in ATTEMPT_RULES:
            out.append(f"--attempt: expected one of {', '.join(ATTEMPT_RULES)}, got {self.attempt!r}")
        if self.treatment.strip().lower() == self.reference.strip().lower():
            out.append(f"--reference {self.reference}: expected a treatment other than --treatment {self.treatment} "
                       "(the non-inferiority test compares two)")
        return out

    @property
    def p_column(self) -> str:
        """The post-hoc column that decides: p, p_holm or p_bonferroni."""
        return {"none": "p", "holm": "p_holm", "bonferroni": "p_bonferroni"}[self.correction]
