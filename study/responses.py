"""The simulated participant's questionnaire answers and preference, from what it experienced.

A documented response model (equations in docs/simulated-participants.md), not fitted to any result:

1. ``Features`` of the treatment's experience (``features``), each on a fixed range: the completion time
   relative to the treatments it already did in this task, its effort at the stick, how much it fought the
   robot, whether the robot's help went to the right goal, how much the robot drove alone, its belief in the
   robot at the end, its failed attempts, and whether it never succeeded (units on each field).
2. A latent score per item the model knows on the 1-7 scale (``latent_scores``): 4 plus a weighted sum of the
   features (``WEIGHTS``: the change in scale points for a full-range change of the feature).
3. The participant's response style (``draw_style``, seeded from the participant): an overall bias (some use
   the upper part of the scale), a spread (extreme or cautious responders), a per-item bias, and item noise.
   answer = clip(round(4 + spread (latent - 4) + bias + item_bias + noise), 1, 7), mapped linearly onto the
   questionnaire's scale when it is not 1-7.
4. Preference: the treatment with the best overall score (the mean of its stored answers on the 1-7 scale,
   items where lower is better reversed), or "none" when the best two lie within ``TIE_MARGIN``.

Which items are asked, their scale and their direction come from the protocol (``study.protocol.Questionnaire``,
``LikertItem``). An item the protocol asks that the model has no weights for is answered from the mean latent
of the protocol's items the model knows, each turned so that higher is better by its protocol direction, then
turned into the new item's own direction (4, the scale's middle, when the protocol asks no item the model knows).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from study.protocol import LikertItem, Questionnaire
from study.simulated import AttemptExperience, stable_seed

TIE_MARGIN = 0.25  # scale points between the best two overall scores below which it states no preference
FIGHT_SATURATION = 0.2  # fraction of ticks fighting that counts as the worst fight


@dataclass(frozen=True)
class Features:
    """What a treatment of a task was like to the participant, the response model's input.

    log_time_ratio: ln(T / T_ref), unitless; T its total completion time (s), T_ref the geometric mean of the
    earlier treatments' totals in this task; 0 for the task's first treatment (nothing to compare with yet).
    stick_effort: [0, 1], the fraction of ticks it pushed the stick. fight: [0, 1], min(1, fight fraction /
    ``FIGHT_SATURATION``) (fighting the robot a fifth of the time is as bad as it gets). right_goal_help:
    [-1, 1], a (2 m - 1): the robot's share a of the ticks, signed by whether it aimed at the right goal (m:
    fraction of assisted ticks the predicted goal matched its target). robot_alone: [0, 1], the fraction of ticks
    the robot drove alone toward its target. belief: [-0.5, 0.5], its belief in the robot at the end minus 0.5
    (the belief starts at its trust). failures_before: failed attempts before the one that counted (a count).
    never_succeeded: 1 when no attempt succeeded, else 0.
    """

    log_time_ratio: float
    stick_effort: float
    fight: float
    right_goal_help: float
    robot_alone: float
    belief: float
    failures_before: float
    never_succeeded: float

    def as_dict(self) -> dict[str, float]:
        """{feature name: value}, as the ``simulated_answers`` event stores them."""
        return dataclasses.asdict(self)


# Latent score = 4 + sum(weight x feature), per item the model knows.
WEIGHTS: dict[str, dict[str, float]] = {
    # "How confident are you that the robot recognized the objective?": it aimed right and drove there.
    "recognition": {"right_goal_help": 2.0, "robot_alone": 1.5, "fight": -1.5, "failures_before": -0.5},
    # "How in control did you feel?": fighting takes control away; the robot driving alone a little too.
    "control": {"fight": -2.5, "robot_alone": -0.5, "failures_before": -0.5, "never_succeeded": -1.0},
    # "How quickly was the robot able to accomplish the task?": relative time, failures, the robot's pace.
    "speed": {"log_time_ratio": -2.0, "robot_alone": 1.0, "failures_before": -0.5, "never_succeeded": -1.5},
    # "How helpful was the robot's behavior?": right-goal assistance and hand-overs; fights.
    "helpfulness": {"right_goal_help": 2.5, "robot_alone": 1.0, "fight": -1.0},
    # "How trustworthy was the robot's behavior?": its belief after the attempt, fights, failures.
    "trust": {"belief": 3.0, "fight": -1.5, "failures_before": -0.5},
    # "How frustrating was this task for you?" (a high score is a bad experience): slow, fighting, failing,
    # effort.
    "frustration": {"log_time_ratio": 2.0, "fight": 3.0, "failures_before": 1.0, "never_succeeded": 1.5,
                    "stick_effort": 1.0},
}
# "How interested are you in collaborating with the robot again?": what it made of helpfulness, trust and
# frustration (deviations from the scale's middle).
COLLABORATION_WEIGHTS = {"helpfulness": 0.4, "trust": 0.4, "frustration": -0.3}
# The items the model has a latent for, in the order their per-item biases are drawn.
MODELLED_ITEMS: tuple[str, ...] = (*WEIGHTS, "collaboration")

STYLE_DISTRIBUTIONS = {
    "bias": "normal, mean 0, sd 0.5 scale points (added to every answer)",
    "spread": "lognormal, median 1, log-sd 0.2 (multiplies the latent's distance from 4)",
    "item_bias": "normal, mean 0, sd 0.3 per item (this person's view of that item)",
    "noise_sd": "0.6 scale points per answer",
}


@dataclass(frozen=True)
class ResponseStyle:
    """A participant's way of answering: bias and item_bias in scale points, spread unitless, noise_sd in scale
    points. ``seed`` seeds the per-answer noise (combined with the task and treatment). item_bias holds the
    items of ``MODELLED_ITEMS``; ``bias_for`` gives any other item its own."""

    bias: float
    spread: float
    item_bias: Mapping[str, float]
    noise_sd: float
    seed: int

    def bias_for(self, item_id: str) -> float:
        """This person's bias on an item (scale points): drawn with the style for the modelled items, and for any
        other item from a stream of its own (seeded by the style and the item), so adding an item to the
        protocol leaves every other answer as it was."""
        if item_id in self.item_bias:
            return self.item_bias[item_id]
        return float(np.random.default_rng(stable_seed("item-bias", self.seed, item_id)).normal(0.0, 0.3))


def draw_style(pilot_seed: int, participant_code: str) -> ResponseStyle:
    """The participant's response style from ``STYLE_DISTRIBUTIONS``, seeded by (pilot seed, code)."""
    seed = stable_seed("response-style", pilot_seed, participant_code)
    rng = np.random.default_rng(seed)
    bias = float(rng.normal(0.0, 0.5))
    spread = float(math.exp(0.2 * rng.standard_normal()))
    item_bias = {item: float(rng.normal(0.0, 0.3)) for item in MODELLED_ITEMS}
    return ResponseStyle(bias=bias, spread=spread, item_bias=item_bias, noise_sd=0.6, seed=seed)


@dataclass(frozen=True)
class TreatmentExperience:
    """What one treatment of a task was like, over all its attempts.

    total_time_s: s, the attempts' completion times summed. attempts: attempts made; failures: those that did
    not succeed; succeeded: one of them did. The fractions are over all the attempts' ticks (see
    ``study.simulated.AttemptExperience``). belief_end: [0, 1], its belief in the robot after the last attempt.
    """

    total_time_s: float
    attempts: int
    failures: int
    succeeded: bool
    active_fraction: float
    fight_fraction: float
    handover_fraction: float
    assisted_fraction: float
    goal_match_fraction: float
    belief_end: float

    @classmethod
    def combine(cls, experiences: Sequence[AttemptExperience], times_s: Sequence[float],
                outcomes: Sequence[str]) -> TreatmentExperience:
        """Pool a treatment's attempts: their operator experiences, completion times (s) and outcomes."""
        ticks = sum(e.ticks for e in experiences)
        assisted = sum(e.assisted_ticks for e in experiences)

        def frac(name: str) -> float:
            return sum(getattr(e, name) for e in experiences) / ticks if ticks else 0.0

        return cls(
            total_time_s=float(sum(times_s)),
            attempts=len(outcomes),
            failures=sum(o != "success" for o in outcomes),
            succeeded=any(o == "success" for o in outcomes),
            active_fraction=frac("active_ticks"),
            fight_fraction=frac("fight_ticks"),
            handover_fraction=frac("handover_ticks"),
            assisted_fraction=frac("assisted_ticks"),
            goal_match_fraction=(sum(e.goal_match_ticks for e in experiences) / assisted) if assisted else 0.5,
            belief_end=float(experiences[-1].belief_end) if experiences else 0.5,
        )


def features(exp: TreatmentExperience, reference_time_s: float | None) -> Features:
    """The model's features of ``exp`` (see ``Features``); reference_time_s: s, the geometric mean of the
    earlier treatments' times in this task, or None for the task's first treatment."""
    log_time_ratio = 0.0
    if reference_time_s is not None and reference_time_s > 0 and exp.total_time_s > 0:
        log_time_ratio = math.log(exp.total_time_s / reference_time_s)
    failures_before = exp.failures - (0 if exp.succeeded else 1)
    return Features(
        log_time_ratio=log_time_ratio,
        stick_effort=exp.active_fraction,
        fight=min(1.0, exp.fight_fraction / FIGHT_SATURATION),
        right_goal_help=exp.assisted_fraction * (2.0 * exp.goal_match_fraction - 1.0),
        robot_alone=exp.handover_fraction,
        belief=exp.belief_end - 0.5,
        failures_before=float(max(0, failures_before)),
        never_succeeded=0.0 if exp.succeeded else 1.0,
    )


def latent_scores(feat: Features) -> dict[str, float]:
    """Each modelled item's latent score on the 1-7 scale (before style and noise): 4 + weights . features."""
    values = feat.as_dict()
    scores = {item: 4.0 + sum(w * values[k] for k, w in weights.items()) for item, weights in WEIGHTS.items()}
    scores["collaboration"] = 4.0 + sum(w * (scores[k] - 4.0) for k, w in COLLABORATION_WEIGHTS.items())
    return scores


def _latent_for(item: LikertItem, latents: Mapping[str, float], questionnaire: Questionnaire) -> float:
    if item.id in latents:
        return latents[item.id]
    # An item the model does not know: the mean of the asked items it knows, each turned so that higher is
    # better by the protocol's direction (8 - v reverses the 1-7 scale), then turned into this item's direction.
    oriented = [latents[it.id] if it.higher_is_better else 8.0 - latents[it.id]
                for it in questionnaire.items if it.id in latents]
    mean = float(np.mean(oriented)) if oriented else 4.0
    return mean if item.higher_is_better else 8.0 - mean


def answer_items(latents: Mapping[str, float], style: ResponseStyle, questionnaire: Questionnaire,
                 key: object) -> dict[str, int]:
    """The participant's answers to every item of ``questionnaire``, from the latent scores, its style and
    item noise seeded by (style seed, ``key``): round(4 + spread (latent - 4) + bias + item bias + noise),
    clipped to 1-7 and mapped linearly onto the questionnaire's scale (scale_min..scale_max)."""
    rng = np.random.default_rng(stable_seed("response-noise", style.seed, key))
    low, high = questionnaire.scale_min, questionnaire.scale_max
    answers: dict[str, int] = {}
    for item in questionnaire.items:
        latent = _latent_for(item, latents, questionnaire)
        value = 4.0 + style.spread * (latent - 4.0) + style.bias + style.bias_for(item.id)
        value += float(rng.normal(0.0, style.noise_sd))
        on_seven = min(7.0, max(1.0, value))
        scaled = low + (on_seven - 1.0) * (high - low) / 6.0
        answers[item.id] = int(min(high, max(low, round(scaled))))
    return answers


def overall_score(answers: Mapping[str, int], questionnaire: Questionnaire) -> float:
    """The mean answer on a 1-7 scale with items where lower is better reversed (higher: a better experience);
    items without an answer are left out, 4 when none is answered."""
    low, high = questionnaire.scale_min, questionnaire.scale_max
    values = []
    for item in questionnaire.items:
        if item.id not in answers:
            continue
        on_seven = 1.0 + (answers[item.id] - low) * 6.0 / max(1, high - low)
        values.append(on_seven if item.higher_is_better else 8.0 - on_seven)
    return float(np.mean(values)) if values else 4.0


def choose_preference(scores: Sequence[float], labels: Sequence[str], margin: float = TIE_MARGIN) -> str:
    """The label of the best-scored treatment, or "none" when the best two are within ``margin``."""
    if not scores:
        return "none"
    order = sorted(range(len(scores)), key=lambda i: scores[i], reverse=True)
    if len(order) > 1 and scores[order[0]] - scores[order[1]] < margin:
        return "none"
    return labels[order[0]]


def reference_time(earlier_times_s: Sequence[float]) -> float | None:
    """s: the geometric mean of the earlier treatments' times in the task, or None before the first."""
    valid = [t for t in earlier_times_s if t > 0]
    return float(math.exp(np.mean(np.log(valid)))) if valid else None
