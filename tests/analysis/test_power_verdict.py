"""The vectorised verdict (``analysis.power.claim_outcomes``) equals the report's own (``evaluate`` on
``analyze``, through ``report_claims``) claim by claim on a sample of resamples: small and larger N, repeated
participants, participants with a missing cell, uncorrected and Holm post-hoc tests, two margins."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.data import StudyData, tidy_from_frame
from analysis.hypotheses import HYPOTHESES
from analysis.options import AnalysisOptions
from analysis.power import claim_outcomes, entry_arrays, report_claims
from analysis.synthetic import generate_study

pytestmark = pytest.mark.slow  # the report's own path: about a second per resample

CLAIMS = [c for h in HYPOTHESES for c in h.claims]


@pytest.fixture(scope="module")
def data() -> StudyData:
    measures, _ = generate_study(18, seed=3)
    # Two missing cells, so complete-case dropping differs between resamples.
    gone = ((measures["participant"] == "P04") & (measures["task"] == "pick_and_place")
            & (measures["treatment"] == "VOSA") & (measures["measure"] == "time_s")) | (
        (measures["participant"] == "P11") & (measures["task"] == "shelving") & (measures["treatment"] == "SAG")
        & (measures["measure"] == "recognition"))
    measures.loc[gone, "value"] = "NA"
    return tidy_from_frame(measures, "generated")


@pytest.mark.parametrize(("options", "sizes"), [
    (AnalysisOptions(), (4, 6, 6, 12, 12, 18)),
    (AnalysisOptions(correction="holm", margin_pct=8.0), (6, 12, 18)),
])
def test_vectorised_claims_equal_the_reports(data: StudyData, options: AnalysisOptions, sizes: tuple[int, ...]) -> None:
    rng = np.random.default_rng(11)
    entries = entry_arrays(data, {(c.task, c.measure) for c in CLAIMS})
    seen: set[bool] = set()
    for n in sizes:
        drawn = rng.integers(len(data.participants), size=(1, n))
        fast = claim_outcomes(entries, CLAIMS, drawn, options)
        slow = [holds for h in report_claims(data, drawn[0], options) for holds in h]
        for claim, holds in zip(CLAIMS, slow, strict=True):
            assert bool(fast[claim]["holds"][0]) == (holds is True), (n, claim, holds)
            seen.add(holds is True)
    assert seen == {True, False}  # both outcomes were compared, not one throughout
