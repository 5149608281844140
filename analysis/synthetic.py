"""A generated study for tests, the benchmark and the docs: plausible numbers, clearly marked simulated.

``generate_study(participants, seed)`` returns the tidy measures table (with attempt and outcome columns and
a few failed first attempts, as in the paper's study) and the preference table, as the strings a CSV holds.
The model is simple and documented, not a simulation of the robot:

- time (s) and input magnitude: a per-task, per-treatment mean (``TIME_S``, ``INPUT``, shaped like the
  paper's Fig. 4) times a participant factor (log-normal, sd 0.15, shared across treatments: some people are
  slower at everything) times a per-cell factor (log-normal, sd 0.18);
- a first attempt fails with probability ``FAILURE_RATE`` (then a second, successful one follows); the
  failed one's time and input are a fraction (0.3 to 0.9) of the successful one's;
- Likert answers, to the items of a protocol (the paper's, ``protocols/paper.toml``, by default): the per-cell
  mean of the paper's Table I (pick and place: our guesses; the paper omits them) plus a participant offset
  (normal, sd 0.6) and noise (normal, sd 1.1), rounded and clipped to 1-7, then mapped onto the protocol's
  scale; an item the paper does not have gets the mean of the cell's other items, each turned so that higher
  is better, in its own direction (4 when the protocol has none of the paper's items);
- preferences: drawn per task from ``PREFERENCE`` (shaped like the paper's Fig. 5).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from analysis.items import paper_vocabulary
from analysis.measures import Measure, Vocabulary

TREATMENT_SPELLING: dict[str, str] = {"teleop": "Teleop", "sag": "SAG", "vosa": "VOSA"}
TIME_S: dict[str, dict[str, float]] = {
    "pick_and_place": {"teleop": 95.0, "sag": 78.0, "vosa": 83.0},
    "deceptive_grasping": {"teleop": 55.0, "sag": 110.0, "vosa": 48.0},
    "shelving": {"teleop": 160.0, "sag": 118.0, "vosa": 113.0},
}
INPUT: dict[str, dict[str, float]] = {
    "pick_and_place": {"teleop": 520.0, "sag": 220.0, "vosa": 255.0},
    "deceptive_grasping": {"teleop": 420.0, "sag": 900.0, "vosa": 260.0},
    "shelving": {"teleop": 1300.0, "sag": 470.0, "vosa": 430.0},
}
# Per item (the paper's Table I by column), per task: the means of Teleop, SAG and VOSA on the 1-7 scale.
LIKERT_MEANS: dict[str, dict[str, tuple[float, float, float]]] = {
    "recognition": {
        "pick_and_place": (3.0, 5.4, 5.1),
        "deceptive_grasping": (2.44, 2.05, 5.05),
        "shelving": (1.83, 5.05, 5.88),
    },
    "control": {
        "pick_and_place": (5.9, 4.8, 4.9),
        "deceptive_grasping": (5.78, 4.06, 4.67),
        "shelving": (6.22, 4.5, 4.61),
    },
    "speed": {
        "pick_and_place": (4.4, 5.2, 5.0),
        "deceptive_grasping": (4.61, 2.06, 5.17),
        "shelving": (4.56, 5.11, 6.0),
    },
    "helpfulness": {
        "pick_and_place": (3.1, 5.3, 5.0),
        "deceptive_grasping": (2.06, 1.83, 5.16),
        "shelving": (2.17, 5.0, 6.11),
    },
    "trust": {
        "pick_and_place": (4.6, 5.0, 4.9),
        "deceptive_grasping": (4.33, 2.06, 5.06),
        "shelving": (4.17, 4.77, 5.5),
    },
    "frustration": {
        "pick_and_place": (2.4, 2.2, 2.4),
        "deceptive_grasping": (1.61, 5.28, 2.11),
        "shelving": (2.5, 2.56, 2.06),
    },
    "collaboration": {
        "pick_and_place": (5.0, 5.6, 5.5),
        "deceptive_grasping": (5.72, 3.33, 5.67),
        "shelving": (5.17, 5.44, 6.22),
    },
}
PREFERENCE: dict[str, dict[str, float]] = {
    "pick_and_place": {"teleop": 0.28, "sag": 0.39, "vosa": 0.28, "none": 0.05},
    "deceptive_grasping": {"teleop": 0.38, "sag": 0.02, "vosa": 0.58, "none": 0.02},
    "shelving": {"teleop": 0.17, "sag": 0.2, "vosa": 0.6, "none": 0.03},
}
FAILURE_RATE = 0.04
FAILURE_REASONS: tuple[str, ...] = ("failure: object tipped over", "failure: object left the workspace")
MEASURE_COLUMNS: list[str] = ["participant", "task", "treatment", "measure", "value", "attempt", "outcome",
                              "simulated"]


def participant_codes(participants: int) -> list[str]:
    """P01 ... P18 (the width grows with N: P0001 ... P1000)."""
    width = max(2, len(str(participants)))
    return [f"P{i:0{width}d}" for i in range(1, participants + 1)]


def _cell_means(items: list[Measure], task: str, treatment: str) -> np.ndarray:
    """The 1-7 means of ``items`` in one task x treatment cell (see the module docstring for new items)."""
    column = ("teleop", "sag", "vosa").index(treatment)
    known = {m.key: LIKERT_MEANS[m.key][task][column] for m in items if m.key in LIKERT_MEANS}
    oriented = [8.0 - known[m.key] if m.lower_is_better else known[m.key] for m in items if m.key in known]
    overall = float(np.mean(oriented)) if oriented else 4.0
    return np.asarray([known.get(m.key, 8.0 - overall if m.lower_is_better else overall) for m in items])


def generate_study(participants: int = 18, seed: int = 0,
                   vocabulary: Vocabulary | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(measures, preferences) of a generated study of ``participants`` people, deterministic for a seed.

    vocabulary: whose Likert items are answered, on its scale (None: the paper's protocol's). measures: columns
    ``MEASURE_COLUMNS`` (time_s in seconds, input_magnitude in units of 0.1 s at full deflection, Likert
    answers on the scale; attempt and outcome filled for time and input, empty for the questionnaire;
    simulated "true"). preferences: participant, task, preference (a treatment or "none"). Values are
    strings, as a CSV holds them.
    """
    if participants < 1:
        raise ValueError(f"participants must be at least 1, got {participants}")
    vocabulary = vocabulary or paper_vocabulary()
    items = [m for m in vocabulary if m.likert]
    low, high = vocabulary.scale
    rng = np.random.default_rng(seed)
    rows: list[tuple[str, ...]] = []
    prefs: list[tuple[str, str, str]] = []
    for code in participant_codes(participants):
        speed = float(rng.lognormal(0.0, 0.15))
        mood = float(rng.normal(0.0, 0.6))
        for task in TIME_S:
            for t, spelled in TREATMENT_SPELLING.items():
                time_s = TIME_S[task][t] * speed * float(rng.lognormal(0.0, 0.18))
                effort = INPUT[task][t] * speed * float(rng.lognormal(0.0, 0.18))
                attempt = 1
                if rng.random() < FAILURE_RATE:
                    share = float(rng.uniform(0.3, 0.9))
                    reason = FAILURE_REASONS[int(rng.integers(len(FAILURE_REASONS)))]
                    rows.append((code, task, spelled, "time_s", f"{time_s * share:.2f}", "1", reason, "true"))
                    rows.append((code, task, spelled, "input_magnitude", f"{effort * share:.1f}", "1", reason, "true"))
                    attempt = 2
                rows.append((code, task, spelled, "time_s", f"{time_s:.2f}", str(attempt), "success", "true"))
                rows.append((code, task, spelled, "input_magnitude", f"{effort:.1f}", str(attempt), "success", "true"))
                noise = rng.normal(0.0, 1.1, size=len(items))
                on_seven = np.clip(np.rint(_cell_means(items, task, t) + mood + noise), 1, 7)
                answers = np.rint(low + (on_seven - 1.0) * (high - low) / 6.0).astype(int)
                rows.extend((code, task, spelled, item.key, str(a), "", "", "true")
                            for item, a in zip(items, answers, strict=True))
            choices = list(PREFERENCE[task])
            weights = np.asarray([PREFERENCE[task][c] for c in choices])
            pick = choices[int(rng.choice(len(choices), p=weights / weights.sum()))]
            prefs.append((code, task, TREATMENT_SPELLING.get(pick, pick)))
    measures = pd.DataFrame(rows, columns=MEASURE_COLUMNS)
    preferences = pd.DataFrame(prefs, columns=["participant", "task", "preference"])
    return measures, preferences
