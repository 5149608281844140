"""The simulated participant's questionnaire answers and preference, from what it experienced.

A documented response model (equations in docs/simulated-participants.md). Everything the answers depend on is
one ``ResponseModel`` (data: ``from_mapping`` / ``to_mapping``, a population file's ``[responses]`` table);
``HAND_SET_RESPONSES`` is the hand-set one, the default, and ``study.calibration.responses`` fits one:

1. ``Features`` of the treatment's experience (``features``), each on a fixed range: the completion time
   relative to the treatments it already did in this task, its effort at the stick, how much it fought the
   robot, whether the robot's help went to the right goal, how much the robot drove alone, its belief in the
   robot at the end, its failed attempts, whether it never succeeded, and how much the robot took part at all
   (units on each field).
2. A latent score per item the model knows on the 1-7 scale (``latent_scores``): 4 plus a weighted sum of the
   features (``ItemResponse.weights``: the change in scale points for a full-range change of the feature) and
   of other items' latents' distances from 4 (``ItemResponse.combines``: collaboration).
3. The participant's response style (``draw_style``, seeded from the participant, its distributions the
   model's): an overall bias (some use the upper part of the scale), a spread (extreme or cautious
   responders), a per-item bias, and item noise: v = 4 + spread (latent - 4) + bias + item_bias + noise.
4. The item's cut points c_1 < ... < c_6 on the 1-7 scale (``ItemResponse.cut_points``): the answer is k when
   c_{k-1} < v < c_k (an ordered model's thresholds: where easy experiences pile up at the scale's end). The
   even cut points 1.5, ..., 6.5 make it round(clip(v, 1, 7)); on a questionnaire scale other than 1-7 the
   cut-warped value is mapped linearly onto it and rounded (``answer_items``).
5. Preference: the treatment with the best overall score (the mean of its stored answers on the 1-7 scale,
   items where lower is better reversed), or "none" when the best two lie within ``TIE_MARGIN``.

Which items are asked, their scale and their direction come from the protocol (``study.protocol.Questionnaire``,
``LikertItem``). An item the protocol asks that the model has no weights for is answered from the mean latent
of the protocol's items the model knows, each turned so that higher is better by its protocol direction, then
turned into the new item's own direction (4, the scale's middle, when the protocol asks no item the model knows).
"""

from __future__ import annotations

import dataclasses
import difflib
import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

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
    never_succeeded: 1 when no attempt succeeded, else 0. robot_share: [0, 1], a: the fraction of ticks the robot
    took part (``TreatmentExperience.assisted_fraction``), whatever goal it aimed at: people credit a robot
    they see take part with recognising and helping even when it is not always right, which right_goal_help
    (about 0 both for a robot that did nothing and for one half right) cannot tell apart. Last, so that the
    hand-set model's sums (weight 0.0 on it) are those of the code before it.
    """

    log_time_ratio: float
    stick_effort: float
    fight: float
    right_goal_help: float
    robot_alone: float
    belief: float
    failures_before: float
    never_succeeded: float
    robot_share: float

    def as_dict(self) -> dict[str, float]:
        """{feature name: value}, as the ``simulated_answers`` event stores them."""
        return dataclasses.asdict(self)


# Latent score = 4 + sum(weight x feature), per item the model knows.
# robot_share, the robot's share of the motion whatever goal it aimed at, weighs 0.0 in every hand-set item (so
# the hand-set answers are those of the code before it: last in each item, and x + 0.0 is x exactly); the response
# fit frees the features an item has a weight for (study.calibration.responses.item_features), so it weighs it.
WEIGHTS: dict[str, dict[str, float]] = {
    # "How confident are you that the robot recognized the objective?": it aimed right and drove there.
    "recognition": {"right_goal_help": 2.0, "robot_alone": 1.5, "fight": -1.5, "failures_before": -0.5,
                    "robot_share": 0.0},
    # "How in control did you feel?": fighting takes control away; the robot driving alone a little too.
    "control": {"fight": -2.5, "robot_alone": -0.5, "failures_before": -0.5, "never_succeeded": -1.0,
                "robot_share": 0.0},
    # "How quickly was the robot able to accomplish the task?": relative time, failures, the robot's pace.
    "speed": {"log_time_ratio": -2.0, "robot_alone": 1.0, "failures_before": -0.5, "never_succeeded": -1.5,
              "robot_share": 0.0},
    # "How helpful was the robot's behavior?": right-goal assistance and hand-overs; fights.
    "helpfulness": {"right_goal_help": 2.5, "robot_alone": 1.0, "fight": -1.0, "robot_share": 0.0},
    # "How trustworthy was the robot's behavior?": its belief after the attempt, fights, failures.
    "trust": {"belief": 3.0, "fight": -1.5, "failures_before": -0.5, "robot_share": 0.0},
    # "How frustrating was this task for you?" (a high score is a bad experience): slow, fighting, failing,
    # effort.
    "frustration": {"log_time_ratio": 2.0, "fight": 3.0, "failures_before": 1.0, "never_succeeded": 1.5,
                    "stick_effort": 1.0, "robot_share": 0.0},
}
# "How interested are you in collaborating with the robot again?": what it made of helpfulness, trust and
# frustration (deviations from the scale's middle).
COLLABORATION_WEIGHTS = {"helpfulness": 0.4, "trust": 0.4, "frustration": -0.3}
# The items the model has a latent for, in the order their per-item biases are drawn.
MODELLED_ITEMS: tuple[str, ...] = (*WEIGHTS, "collaboration")
FEATURE_NAMES: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(Features))
# The cut points between the answers 1|2, ..., 6|7 on the 1-7 scale that make an answer the rounded value.
EVEN_CUT_POINTS: tuple[float, ...] = (1.5, 2.5, 3.5, 4.5, 5.5, 6.5)
STYLE_KEYS: tuple[str, ...] = ("bias_sd", "spread_log_sd", "item_bias_sd", "noise_sd")


@dataclass(frozen=True)
class ItemResponse:
    """How one item is answered. weights: {feature: scale points for a full-range change of it}; combines:
    {an earlier item: the share of its latent's distance from 4}; the latent is 4 + weights . features +
    sum combines[j] (L_j - 4). cut_points: c_1 < ... < c_6 on the 1-7 scale, c_k the value between the
    answers k and k + 1 (scale points)."""

    weights: Mapping[str, float]
    combines: Mapping[str, float] = field(default_factory=dict)
    cut_points: tuple[float, ...] = EVEN_CUT_POINTS


@dataclass(frozen=True)
class ResponseModel:
    """Everything the simulated answers depend on (see the module docstring).

    items: {item: ItemResponse}, in the order the per-item biases are drawn (the order is who a person is).
    The response style's distributions, the scale-use mechanism's parameters: bias_sd (scale points: a
    person's bias, normal, mean 0), spread_log_sd (a person's spread, lognormal, median 1), item_bias_sd
    (scale points: a person's bias on one item, normal, mean 0), noise_sd (scale points: per answer).
    """

    items: Mapping[str, ItemResponse]
    bias_sd: float = 0.5
    spread_log_sd: float = 0.2
    item_bias_sd: float = 0.3
    noise_sd: float = 0.6

    @property
    def probit_unit(self) -> float:
        """Scale points: the SD of an answer's value around its latent over people (bias, item bias and noise
        together), the unit of an ordered probit of the answers (``study.calibration.responses``)."""
        return math.sqrt(self.bias_sd**2 + self.item_bias_sd**2 + self.noise_sd**2)

    def cut_points_for(self, item_id: str) -> tuple[float, ...]:
        """The item's cut points (scale points); the even ones for an item the model does not know."""
        item = self.items.get(item_id)
        return item.cut_points if item is not None else EVEN_CUT_POINTS

    def feature_weights(self, item_id: str) -> dict[str, float]:
        """The item's latent - 4 as weights on the features alone (scale points per full range), the items it
        combines expanded; {} for an item the model does not know."""
        item = self.items.get(item_id)
        if item is None:
            return {}
        weights = dict(item.weights)
        for other, share in item.combines.items():
            for name, w in self.feature_weights(other).items():
                weights[name] = weights.get(name, 0.0) + share * w
        return weights

    def latent_scores(self, feat: Features) -> dict[str, float]:
        """Each modelled item's latent score on the 1-7 scale (before style and noise), in the items' order."""
        values = feat.as_dict()
        scores: dict[str, float] = {}
        for name, item in self.items.items():
            from_features = sum(w * values[k] for k, w in item.weights.items())
            scores[name] = 4.0 + (from_features + sum(w * (scores[k] - 4.0) for k, w in item.combines.items()))
        return scores

    def to_mapping(self) -> dict[str, Any]:
        """The model as a TOML-writable table (``from_mapping`` reads it back to an equal model)."""
        items = {name: {"weights": dict(item.weights), "combines": dict(item.combines),
                        "cut_points": list(item.cut_points)} for name, item in self.items.items()}
        return {**{key: getattr(self, key) for key in STYLE_KEYS}, "items": items}

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any], source: str, prefix: str = "responses") -> ResponseModel:
        """The model of a ``[responses]`` table (``to_mapping``'s layout); a key left out keeps the hand-set
        model's value (an item's missing key its hand-set item's; a new item's: no weights, no combines, the
        even cut points), and new items come after the hand-set ones in the draw order. ConfigError naming
        ``source`` and the dotted key (under ``prefix``) for an unknown key or feature, a new item named like
        a known one (a typo), a combined item not defined before, a value of the wrong type, a negative SD,
        and cut points that are not 6 increasing numbers."""
        from study.config_file import ConfigTable

        base = HAND_SET_RESPONSES
        top = ConfigTable(source, values, f"{prefix}.")
        style = {key: top.number(key, getattr(base, key), low=0.0) for key in STYLE_KEYS}
        if style["noise_sd"] <= 0:
            raise top.error("noise_sd", "a number > 0 (the answers' noise: the probit's unit)", values["noise_sd"])
        items = dict(base.items)
        for name, table in top.named_tables("items", required=False):
            near = difflib.get_close_matches(name, list(items), n=1, cutoff=0.8)
            if name not in items and near:  # a misspelt item would pass as a new one and change nothing
                raise top.error(f"items.{name}", f"an item of the model (did you mean {near[0]}?) or a new "
                                "item's name unlike any of them", name)
            old = items.get(name, ItemResponse({}))  # named_tables has checked the name
            weights = _number_table(table, "weights", old.weights, FEATURE_NAMES, "a feature of the model")
            order = list(items)
            earlier = order[: order.index(name)] if name in items else order  # a latent combines computed ones
            combines = _number_table(table, "combines", old.combines, earlier, "an item defined before this one")
            cuts = table.raw("cut_points", old.cut_points, "a list of 6 increasing numbers")
            expected = "a list of 6 increasing numbers (the cut points between the answers 1|2 ... 6|7)"
            if (not isinstance(cuts, list | tuple) or len(cuts) != len(EVEN_CUT_POINTS)
                    or not all(isinstance(c, int | float) and not isinstance(c, bool) and math.isfinite(c)
                               for c in cuts)):
                raise table.error("cut_points", expected, cuts)
            if any(b <= a for a, b in itertools.pairwise(cuts)):
                raise table.error("cut_points", expected + "; these do not increase", list(cuts))
            table.done()
            items[name] = ItemResponse(weights, combines, tuple(float(c) for c in cuts))
        top.done()
        return cls(items, **style)


def _number_table(parent: Any, key: str, default: Mapping[str, float], known: Sequence[str],
                  what: str) -> dict[str, float]:
    """A table of {name: number} whose names are ``known`` (ConfigError naming the key otherwise)."""
    raw = parent.raw(key, dict(default), "a table of numbers")
    if not isinstance(raw, Mapping):
        raise parent.error(key, "a table of {name = number}", raw)
    out = {}
    for name, value in raw.items():
        if name not in known:
            near = difflib.get_close_matches(name, known, n=1)
            hint = f"; did you mean {near[0]}?" if near else ""
            raise parent.error(f"{key}.{name}", f"{what} ({', '.join(known) or 'none'}){hint}", name)
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise parent.error(f"{key}.{name}", "a number", value)
        out[name] = float(value)
    return out


HAND_SET_RESPONSES = ResponseModel(
    {**{item: ItemResponse(weights) for item, weights in WEIGHTS.items()},
     "collaboration": ItemResponse({}, COLLABORATION_WEIGHTS)})

STYLE_DISTRIBUTIONS = {
    "bias": "normal, mean 0, sd bias_sd (hand-set 0.5) scale points (added to every answer)",
    "spread": "lognormal, median 1, log-sd spread_log_sd (hand-set 0.2) (multiplies the latent's distance from 4)",
    "item_bias": "normal, mean 0, sd item_bias_sd (hand-set 0.3) per item (this person's view of that item)",
    "noise_sd": "noise_sd (hand-set 0.6) scale points per answer",
}


@dataclass(frozen=True)
class ResponseStyle:
    """A participant's way of answering: bias and item_bias in scale points, spread unitless, noise_sd in scale
    points. ``seed`` seeds the per-answer noise (combined with the task and treatment). item_bias holds the
    model's items; ``bias_for`` gives any other item its own, with SD item_bias_sd (scale points)."""

    bias: float
    spread: float
    item_bias: Mapping[str, float]
    noise_sd: float
    seed: int
    item_bias_sd: float = 0.3

    def bias_for(self, item_id: str) -> float:
        """This person's bias on an item (scale points): drawn with the style for the modelled items, and for any
        other item from a stream of its own (seeded by the style and the item), so adding an item to the
        protocol leaves every other answer as it was."""
        if item_id in self.item_bias:
            return self.item_bias[item_id]
        return float(np.random.default_rng(stable_seed("item-bias", self.seed, item_id)).normal(0.0,
                                                                                               self.item_bias_sd))


def draw_style(pilot_seed: int, participant_code: str, model: ResponseModel | None = None) -> ResponseStyle:
    """The participant's response style from ``model``'s distributions (default ``HAND_SET_RESPONSES``),
    seeded by (pilot seed, code)."""
    model = model or HAND_SET_RESPONSES
    seed = stable_seed("response-style", pilot_seed, participant_code)
    rng = np.random.default_rng(seed)
    bias = float(rng.normal(0.0, model.bias_sd))
    spread = float(math.exp(model.spread_log_sd * rng.standard_normal()))
    item_bias = {item: float(rng.normal(0.0, model.item_bias_sd)) for item in model.items}
    return ResponseStyle(bias=bias, spread=spread, item_bias=item_bias, noise_sd=model.noise_sd, seed=seed,
                         item_bias_sd=model.item_bias_sd)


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
        robot_share=exp.assisted_fraction,
    )


def latent_scores(feat: Features, model: ResponseModel | None = None) -> dict[str, float]:
    """Each modelled item's latent score on the 1-7 scale (before style and noise) under ``model`` (default
    ``HAND_SET_RESPONSES``): 4 + weights . features (+ the items it combines)."""
    return (model or HAND_SET_RESPONSES).latent_scores(feat)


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
                 key: object, model: ResponseModel | None = None) -> dict[str, int]:
    """The participant's answers to every item of ``questionnaire``, from the latent scores, its style and
    item noise seeded by (style seed, ``key``): v = 4 + spread (latent - 4) + bias + item bias + noise, cut at
    the item's cut points of ``model`` (default ``HAND_SET_RESPONSES``; ``cut_position``), clipped to 1-7 and
    mapped linearly onto the questionnaire's scale (scale_min..scale_max) and rounded."""
    model = model or HAND_SET_RESPONSES
    rng = np.random.default_rng(stable_seed("response-noise", style.seed, key))
    low, high = questionnaire.scale_min, questionnaire.scale_max
    answers: dict[str, int] = {}
    for item in questionnaire.items:
        latent = _latent_for(item, latents, questionnaire)
        value = 4.0 + style.spread * (latent - 4.0) + style.bias + style.bias_for(item.id)
        value += float(rng.normal(0.0, style.noise_sd))
        on_seven = min(7.0, max(1.0, cut_position(value, model.cut_points_for(item.id))))
        scaled = low + (on_seven - 1.0) * (high - low) / 6.0
        answers[item.id] = int(min(high, max(low, round(scaled))))
    return answers


def answer_treatment(latents: Mapping[str, float], style: ResponseStyle, questionnaire: Questionnaire, task: str,
                     treatment: str, model: ResponseModel | None = None) -> dict[str, int]:
    """The participant's answers to the questionnaire on ``treatment`` in ``task`` from that treatment's latent
    scores (``latent_scores``) under ``model`` (default ``HAND_SET_RESPONSES``): the one place that keys the
    answers' noise (by "task/treatment"), so the pilot and re-answering a pilot offline draw the same answers."""
    return answer_items(latents, style, questionnaire, f"{task}/{treatment}", model)


def preferred_label(answers: Sequence[Mapping[str, int]], labels: Sequence[str],
                    questionnaire: Questionnaire) -> str:
    """The label the participant prefers (``choose_preference`` of the ``overall_score`` of each treatment's
    answers, in ``labels``' order), or "none"."""
    return choose_preference([overall_score(a, questionnaire) for a in answers], list(labels))


def cut_position(value: float, cut_points: Sequence[float]) -> float:
    """The value (scale points) warped so that the k-th cut point lands on k + 0.5, where rounding changes
    answer: value plus the offset (k + 0.5 - c_k) interpolated between the cut points, constant beyond them.
    The even cut points give the offset 0.0 exactly, so the value itself."""
    offsets = [k + 1.5 - c for k, c in enumerate(cut_points)]
    return value + float(np.interp(value, cut_points, offsets))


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
