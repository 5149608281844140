"""``analysis.power``: resampling power agrees with pingouin's analytic power on normal data with a known
effect, grows with N, is reproducible for a seed, and is drawn balanced over the design's sequences."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from analysis.data import StudyData, tidy_from_frame
from analysis.options import AnalysisOptions
from analysis.power import ANALYTIC, RESAMPLING, VERDICT, PowerSettings, compute_power, parse_n_spec
from analysis.resampling import plan_sampling
from analysis.synthetic import generate_study
from study.design import DesignSpec, allocate
from study.errors import UserError

REPO = Path(__file__).resolve().parents[2]
PAPER = REPO / "protocols" / "paper.toml"
MEANS = {"Teleop": 100.0, "SAG": 92.0, "VOSA": 94.0}  # time (s): VOSA faster than Teleop, close to SAG


def normal_pool(participants: int, seed: int) -> StudyData:
    """Pick and place times under compound symmetry: a participant effect (SD 15 s) plus noise (SD 15 s), so
    every pair of treatments correlates 0.5 and every difference has SD 21.2 s."""
    rng = np.random.default_rng(seed)
    person = rng.normal(0.0, 15.0, size=participants)
    rows = []
    for i in range(participants):
        for treatment, mean in MEANS.items():
            value = mean + person[i] + rng.normal(0.0, 15.0)
            rows.append((f"P{i:04d}", "pick_and_place", treatment, "time_s", f"{max(value, 0.5):.6f}", "false"))
    frame = pd.DataFrame(rows, columns=["participant", "task", "treatment", "measure", "value", "simulated"])
    return tidy_from_frame(frame, "normal pool")


@pytest.fixture(scope="module")
def known_effect() -> pd.DataFrame:
    data = normal_pool(2000, seed=1)
    study = compute_power(data, PowerSettings(n_values=(12, 24, 48), reps=1000, seed=3,
                                              options=AnalysisOptions(margin_pct=10.0)))
    return study.table


@pytest.mark.parametrize("test", ["rm_anova", "paired_t vosa-teleop", "noninferiority vosa-sag (10 % margin)"])
def test_resampling_power_is_within_005_of_the_analytic_power(known_effect: pd.DataFrame, test: str) -> None:
    rows = known_effect[(known_effect["hypothesis"] == "H1") & (known_effect["test"] == test)]
    wide = rows.pivot(index="n", columns="method", values="power")
    assert list(wide.index) == [12, 24, 48]
    assert (wide[RESAMPLING] - wide[ANALYTIC]).abs().max() <= 0.05, wide
    # The effect is real but moderate: the powers are neither all ~0 nor all ~1, so the check has teeth.
    assert wide[ANALYTIC].min() < 0.7 and wide[ANALYTIC].max() > 0.3, wide


def test_power_grows_with_n_within_monte_carlo_error(known_effect: pd.DataFrame) -> None:
    for (_, _), rows in known_effect[known_effect["method"] == RESAMPLING].groupby(["hypothesis", "test"]):
        power = rows.sort_values("n")["power"].to_numpy()
        se = np.sqrt(2 * np.maximum(power * (1 - power), 1e-4) / 1000)
        assert np.all(np.diff(power) >= -3 * se[1:]), rows
    verdict = known_effect[(known_effect["test"] == VERDICT) & (known_effect["method"] == RESAMPLING)]
    assert verdict["power"].iloc[-1] > verdict["power"].iloc[0] + 0.2


def test_every_resampled_power_has_a_wilson_interval_around_it(known_effect: pd.DataFrame) -> None:
    rows = known_effect[known_effect["method"] == RESAMPLING]
    assert ((rows["ci_low"] <= rows["power"]) & (rows["power"] <= rows["ci_high"])).all()
    assert ((rows["ci_high"] - rows["ci_low"]) < 0.07).all()  # 1,000 resamples: at most about +-0.031
    assert known_effect.loc[known_effect["method"] != RESAMPLING, "ci_low"].isna().all()


def test_the_same_seed_gives_the_same_powers_and_another_seed_others() -> None:
    measures, _ = generate_study(18, seed=2)
    data = tidy_from_frame(measures, "generated")

    def run(seed: int) -> pd.DataFrame:
        return compute_power(data, PowerSettings(n_values=(6, 12), reps=200, seed=seed)).table

    first = run(5)
    pd.testing.assert_frame_equal(first, run(5))
    assert not first["power"].equals(run(6)["power"])


def _with_allocations(data: StudyData, drop: set[int] = frozenset()) -> StudyData:
    """``data`` as a database export would hold it: each participant's Williams allocation (by enrollment
    order) and the paper's protocol, leaving out the participants in ``drop``."""
    text = PAPER.read_text(encoding="utf-8")
    tasks = ["pick_and_place", "deceptive_grasping", "shelving"]
    rows = []
    for i, code in enumerate(data.participants):
        if i in drop:
            continue
        for task, order in allocate(DesignSpec(), ["teleop", "sag", "vosa"], tasks, i).items():
            rows += [(code, task, pos, t) for pos, t in enumerate(order)]
    allocations = pd.DataFrame(rows, columns=["participant", "task_key", "position", "treatment_key"])
    return dataclasses.replace(data, allocations=allocations, protocol=("paper.toml", text))


def test_resamples_are_balanced_over_the_williams_sequences() -> None:
    measures, _ = generate_study(18, seed=2)
    data = _with_allocations(tidy_from_frame(measures, "generated"))
    plan = plan_sampling(data)
    assert plan.block == 6 and plan.balanced
    # Enrollment index i has sequence i mod 6: P01, P07, P13 share the first.
    assert [sorted(s) for s in plan.strata] == [[i, i + 6, i + 12] for i in range(6)]
    drawn = plan.draw(12, 300, np.random.default_rng(0))
    stratum_of = {p: s for s, members in enumerate(plan.strata) for p in members}
    for row in drawn:
        counts = np.bincount([stratum_of[p] for p in row], minlength=6)
        assert (counts == 2).all()
    assert len(np.unique(drawn)) == 18  # every participant is drawn at some point
    with pytest.raises(ValueError, match="whole number of blocks"):
        plan.draw(10, 1, np.random.default_rng(0))


def test_a_sequence_without_participants_is_drawn_from_everyone_and_said() -> None:
    measures, _ = generate_study(12, seed=2)
    data = _with_allocations(tidy_from_frame(measures, "generated"), drop={2, 8})  # sequence 3 empty
    plan = plan_sampling(data)
    assert plan.strata[2] == ()
    assert any("Sequence(s) 3 of 6 have no participant" in note for note in plan.notes)
    assert any("2 participant(s)" in note for note in plan.notes)
    assert plan.draw(6, 5, np.random.default_rng(1)).shape == (5, 6)


def test_a_tidy_csv_is_drawn_from_the_whole_pool_unless_a_protocol_sets_the_blocks() -> None:
    measures, _ = generate_study(18, seed=2)
    data = tidy_from_frame(measures, "generated")
    plain = plan_sampling(data)
    assert plain.block == 1 and not plain.balanced and "no protocol" in plain.notes[0]
    with_protocol = plan_sampling(data, PAPER)
    assert with_protocol.block == 6 and not with_protocol.balanced and "no allocations" in with_protocol.notes[0]


def test_n_is_rounded_up_to_whole_blocks_and_the_rounding_is_reported() -> None:
    measures, _ = generate_study(18, seed=2)
    data = _with_allocations(tidy_from_frame(measures, "generated"))
    study = compute_power(data, PowerSettings(n_values=(6, 10, 12), reps=100))
    assert study.n_grid == (6, 12)
    assert study.rounded == ((10, 12),)
    assert set(study.table["n"]) == {6, 12}


@pytest.mark.parametrize(("spec", "values"), [("6:60:6", tuple(range(6, 61, 6))), ("6,12, 24", (6, 12, 24)),
                                              ("18", (18,)), ("6:7:6", (6,))])
def test_n_specs_are_parsed(spec: str, values: tuple[int, ...]) -> None:
    assert parse_n_spec(spec) == values


@pytest.mark.parametrize("spec", ["6:x", "6:60", "60:6:6", "6:60:0", "", "six", "6;12", "6:60:6:1"])
def test_malformed_n_specs_are_refused(spec: str) -> None:
    with pytest.raises(UserError, match="--n"):
        parse_n_spec(spec)
