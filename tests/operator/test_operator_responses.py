"""The questionnaire response model (study.responses): features, latents, answers and preference."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import pytest

from study.protocol import LikertItem, Questionnaire, load_protocol
from study.responses import (
    MODELLED_ITEMS,
    TreatmentExperience,
    answer_items,
    choose_preference,
    draw_style,
    features,
    latent_scores,
    overall_score,
    reference_time,
)
from study.simulated import AttemptExperience

ROOT = Path(__file__).resolve().parents[2]
PAPER = load_protocol(ROOT / "protocols" / "paper.toml").questionnaire


def _item(item_id: str, higher_is_better: bool = True) -> LikertItem:
    return LikertItem(item_id, f"How much {item_id}?", ("Not at all", "Very much"), higher_is_better)


def _exp(**kw: float) -> TreatmentExperience:
    base = dict(total_time_s=60.0, attempts=1, failures=0, succeeded=True, active_fraction=0.7, fight_fraction=0.0,
                handover_fraction=0.0, assisted_fraction=0.0, goal_match_fraction=0.5, belief_end=0.6)
    base.update(kw)
    return TreatmentExperience(**base)  # type: ignore[arg-type]


def test_style_is_per_participant_and_reproducible() -> None:
    assert draw_style(0, "P01") == draw_style(0, "P01")
    assert draw_style(0, "P01") != draw_style(0, "P02")
    assert set(draw_style(0, "P01").item_bias) == set(MODELLED_ITEMS) == set(PAPER.item_ids)
    # An item outside the model gets a bias of its own, the same every time, without moving the others'.
    style = draw_style(0, "P01")
    assert style.bias_for("workload") == draw_style(0, "P01").bias_for("workload") != style.bias_for("joy")


def test_features_time_is_relative_to_earlier_treatments() -> None:
    assert features(_exp(total_time_s=60.0), None).log_time_ratio == 0.0
    assert features(_exp(total_time_s=120.0), 60.0).log_time_ratio == pytest.approx(math.log(2.0))
    assert reference_time([]) is None
    assert reference_time([40.0, 90.0]) == pytest.approx(60.0)


def test_fighting_lowers_control_and_raises_frustration() -> None:
    calm = latent_scores(features(_exp(), None))
    fought = latent_scores(features(_exp(fight_fraction=0.15), None))
    assert fought["control"] < calm["control"] - 1.5
    assert fought["frustration"] > calm["frustration"] + 1.5
    assert fought["collaboration"] < calm["collaboration"]


def test_right_goal_assistance_is_helpful_wrong_goal_is_not() -> None:
    right = latent_scores(features(_exp(assisted_fraction=0.8, goal_match_fraction=1.0, handover_fraction=0.3), None))
    wrong = latent_scores(features(_exp(assisted_fraction=0.8, goal_match_fraction=0.0), None))
    none = latent_scores(features(_exp(), None))
    assert right["helpfulness"] > none["helpfulness"] > wrong["helpfulness"]
    assert right["recognition"] > none["recognition"] > wrong["recognition"]


def test_slower_and_failing_is_rated_slower_and_more_frustrating() -> None:
    fast = latent_scores(features(_exp(total_time_s=40.0), 60.0))
    slow = latent_scores(features(_exp(total_time_s=150.0, attempts=2, failures=1), 60.0))
    assert slow["speed"] < fast["speed"] and slow["frustration"] > fast["frustration"]


def test_answers_are_integers_in_the_scale_and_reproducible() -> None:
    style = draw_style(3, "P07")
    latents = latent_scores(features(_exp(fight_fraction=0.4), None))
    a = answer_items(latents, style, PAPER, "task/sag")
    assert a == answer_items(latents, style, PAPER, "task/sag")
    assert list(a) == list(PAPER.item_ids) and all(isinstance(v, int) and 1 <= v <= 7 for v in a.values())
    five = answer_items(latents, style, Questionnaire((_item("control"),), 1, 5), "task/sag")
    assert 1 <= five["control"] <= 5
    # Extreme latents saturate at the scale's ends whatever the style, on the questionnaire's own scale.
    assert answer_items({**latents, "control": 40.0}, style, Questionnaire((_item("control"),)), "k")["control"] == 7
    assert answer_items({**latents, "control": 40.0}, style, Questionnaire((_item("control"),), 0, 10),
                        "k")["control"] == 10


def test_unknown_item_follows_the_mean_of_known_ones_in_its_direction() -> None:
    good = latent_scores(features(_exp(assisted_fraction=1.0, goal_match_fraction=1.0, handover_fraction=0.6,
                                       belief_end=0.95), None))
    style = draw_style(0, "P01")
    asked = (*PAPER.items, _item("enjoyment"), _item("annoyance", higher_is_better=False))
    answers = answer_items(good, style, Questionnaire(asked), "k")
    assert answers["enjoyment"] > answers["annoyance"]
    # Its latent is the mean of the asked items the model knows, each turned by its protocol direction.
    oriented = [good[i.id] if i.higher_is_better else 8.0 - good[i.id] for i in PAPER.items]
    mean = sum(oriented) / len(oriented)
    quiet = dataclasses.replace(style, spread=1.0, bias=0.0, noise_sd=0.0,
                                item_bias={**style.item_bias, "enjoyment": 0.0, "annoyance": 0.0})
    alone = answer_items(good, quiet, Questionnaire(asked), "k")
    assert (alone["enjoyment"], alone["annoyance"]) == (min(7, round(mean)), max(1, round(8.0 - mean)))
    # The same item asked beside helpfulness alone follows helpfulness, not the other items.
    pair = Questionnaire((PAPER.item("helpfulness"), _item("enjoyment")))
    assert answer_items(good, quiet, pair, "k")["enjoyment"] == min(7, round(good["helpfulness"]))
    # With no item the model knows, a new item sits at the scale's middle (before style and noise).
    assert answer_items(good, quiet, Questionnaire((_item("enjoyment"),)), "k") == {"enjoyment": 4}


def test_answers_are_exactly_those_before_the_items_came_from_the_protocol() -> None:
    """The model's numbers (captured before its items and features were renamed) for the paper's
    questionnaire, the short pilot's and the paper's on a 1-5 scale, with the same seeds."""
    short = load_protocol(ROOT / "protocols" / "pilot-short.toml").questionnaire
    five = Questionnaire(PAPER.items, 1, 5)
    experiences = [
        _exp(),
        _exp(total_time_s=140.0, attempts=3, failures=2, active_fraction=0.9, fight_fraction=0.12,
             handover_fraction=0.3, assisted_fraction=0.8, goal_match_fraction=0.9, belief_end=0.8),
        _exp(total_time_s=300.0, attempts=3, failures=3, succeeded=False, active_fraction=0.5, fight_fraction=0.3,
             handover_fraction=0.1, assisted_fraction=0.6, goal_match_fraction=0.2, belief_end=0.2),
    ]
    before = json.loads((Path(__file__).with_name("responses_before.json")).read_text())
    assert len(before) == 36
    for row in before:
        style = draw_style(row["seed"], row["code"])
        latents = latent_scores(features(experiences[row["exp"]], row["ref"]))
        key = f"task{row['exp']}/vosa"
        paper = answer_items(latents, style, PAPER, key)
        assert paper == row["paper"], row
        assert answer_items(latents, style, short, key) == row["short"], row
        assert answer_items(latents, style, five, key) == row["five"], row
        assert overall_score(paper, PAPER) == row["overall"]
        assert overall_score(row["short"], short) == row["overall_short"]


def test_overall_score_reverses_lower_is_better_items_and_preference_has_a_tie_margin() -> None:
    items = Questionnaire((_item("helpfulness"), _item("frustration", higher_is_better=False)))
    assert overall_score({"helpfulness": 7, "frustration": 1}, items) == 7.0
    assert overall_score({"helpfulness": 1, "frustration": 7}, items) == 1.0
    # On a 0-4 scale, 4 is the top: the same experience as 7 on the 1-7 scale.
    assert overall_score({"helpfulness": 4, "frustration": 0}, Questionnaire(items.items, 0, 4)) == 7.0
    assert choose_preference([5.0, 3.0, 4.0], ["I", "II", "III"]) == "I"
    assert choose_preference([5.0, 4.9, 4.0], ["I", "II", "III"]) == "none"


def test_treatment_experience_pools_attempts() -> None:
    a = AttemptExperience(ticks=100, active_ticks=50, fight_ticks=10, assisted_ticks=40, goal_match_ticks=10,
                          belief_end=0.2)
    b = AttemptExperience(ticks=100, active_ticks=30, fight_ticks=0, assisted_ticks=40, goal_match_ticks=30,
                          belief_end=0.7)
    exp = TreatmentExperience.combine([a, b], [120.0, 50.0], ["failure", "success"])
    assert exp.total_time_s == 170.0 and exp.attempts == 2 and exp.failures == 1 and exp.succeeded
    assert exp.active_fraction == pytest.approx(0.4) and exp.fight_fraction == pytest.approx(0.05)
    assert exp.goal_match_fraction == pytest.approx(0.5) and exp.belief_end == 0.7
    assert features(exp, None).failures_before == 1.0
