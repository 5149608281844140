"""The paper's items give exactly the results they gave before items came from the protocol, and the analysis
reads a protocol without the simulator."""

from __future__ import annotations

import hashlib
import json
import math
import subprocess
import sys
from pathlib import Path

import pandas as pd

from analysis.data import tidy_from_frame
from analysis.items import PAPER_PROTOCOL, paper_vocabulary
from analysis.options import AnalysisOptions
from analysis.results import analyze, results_json
from analysis.synthetic import generate_study

REPO = Path(__file__).resolve().parents[2]
# Captured from the analysis before this change (the generated 18-participant study, seed 0), floats to 10
# significant digits.
BEFORE = Path(__file__).with_name("paper_items_results_before.json")


def _same(got: object, want: object, where: str = "") -> None:
    if isinstance(want, float) and isinstance(got, float):
        assert math.isclose(got, want, rel_tol=1e-8, abs_tol=1e-12), f"{where}: {got} != {want}"
    elif isinstance(want, dict):
        assert isinstance(got, dict) and set(got) == set(want), f"{where}: keys {sorted(got)} != {sorted(want)}"
        for k in want:
            _same(got[k], want[k], f"{where}.{k}")
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), where
        for i, (g, w) in enumerate(zip(got, want, strict=True)):
            _same(g, w, f"{where}[{i}]")
    else:
        assert got == want, f"{where}: {got!r} != {want!r}"


def test_the_papers_items_give_the_results_they_gave_before() -> None:
    before = json.loads(BEFORE.read_text())
    measures, preferences = generate_study(18, 0)
    def digest(frame: pd.DataFrame) -> str:
        return hashlib.sha256(frame.to_csv(index=False).encode()).hexdigest()

    assert digest(measures) == before["synthetic_measures_sha256"]
    assert digest(preferences) == before["synthetic_preferences_sha256"]
    results = analyze(tidy_from_frame(measures, "generated"), AnalysisOptions())
    _same(json.loads(results_json(results))["results"], before["results"], "results")


def test_data_without_a_protocol_take_the_papers_items_from_its_file() -> None:
    vocabulary = paper_vocabulary()
    assert PAPER_PROTOCOL == REPO / "protocols" / "paper.toml" and "paper.toml" in vocabulary.source
    assert vocabulary.likert_keys == ("recognition", "control", "speed", "helpfulness", "trust", "frustration",
                                      "collaboration")
    assert [m.key for m in vocabulary if m.lower_is_better] == ["time_s", "input_magnitude", "input_integral_s",
                                                                 "frustration"]
    assert vocabulary.measure("collaboration").label == "Future Collab." and vocabulary.scale == (1, 7)


def test_reading_a_protocols_items_never_loads_the_simulator(tmp_path: Path) -> None:
    measures, _ = generate_study(4, 1)
    csv = tmp_path / "m.csv"
    measures.to_csv(csv, index=False)
    script = (
        "import sys\n"
        "from analysis.data import load_source\n"
        "from analysis.pipeline import run_analysis\n"
        f"data = load_source({str(csv)!r}, protocol={str(PAPER_PROTOCOL)!r})\n"
        "assert data.vocabulary.likert_keys, data.vocabulary\n"
        "loaded = [m for m in ('pybullet', 'study.worlds', 'study.scenes') if m in sys.modules]\n"
        "assert not loaded, loaded\n"
    )
    done = subprocess.run([sys.executable, "-c", script], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr


def test_a_hypothesis_on_an_item_the_protocol_does_not_ask_cannot_be_tested() -> None:
    from analysis.hypotheses import evaluate
    from analysis.items import vocabulary_from_file

    short = vocabulary_from_file(REPO / "protocols" / "pilot-short.toml")  # helpfulness and frustration only
    measures, _ = generate_study(6, 0, short)
    assert set(measures["measure"]) == {"time_s", "input_magnitude", "helpfulness", "frustration"}
    hypotheses = {h.code: h for h in evaluate(analyze(tidy_from_frame(measures, "short", vocabulary=short),
                                                      AnalysisOptions()))}
    h4 = hypotheses["H4"]
    assert h4.verdict == "cannot be tested"
    assert all("the study's questionnaire has no item 'recognition'" in c.text for c in h4.claims)
    assert all(c.holds is not None for c in hypotheses["H5"].claims)  # helpfulness is asked: tested
