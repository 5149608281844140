"""Who the simulated participants are: the population, one participant's parameters, and the seeds.

A participant is an ``OperatorParams`` drawn by ``draw_params(pilot_seed, code, population)`` from a
``Population`` (the distributions), with ``numpy.random.default_rng`` seeded by ``stable_seed`` of (pilot seed,
participant code): the same code and seed are the same person on every machine, different codes different
people. The defaults are the population of docs/simulated-participants.md section 2 (written out as the
population file protocols/populations/hand-set.toml); nothing is fitted to the paper's results.

To vary the population (the calibration, a sweep): a field of ``Population`` (a sweep file's
``population.<field>`` factor), the clip ranges below, or the derived quantities of ``OperatorParams`` (each
formula is documented in docs/simulated-participants.md). A field added to ``Population`` is a new sweep
factor; off by default and listed in ``FIELDS_LEFT_OUT_AT_DEFAULT``, it leaves the sweep cells' ids and the
calibrations' fingerprints as they were while it is off.

Units: seconds, radians (degrees where a name says so), metres.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np


def stable_seed(*parts: object) -> int:
    """A 64-bit seed from ``parts`` (their ``str``), the same on every machine and Python run.

    Python's ``hash`` of a string is salted per process, so it cannot seed a participant reproducibly.
    """
    text = "\x1f".join(str(p) for p in parts)
    return int.from_bytes(hashlib.sha256(text.encode("utf-8")).digest()[:8], "little")


@dataclass(frozen=True)
class OperatorParams:
    """One simulated participant's motor and judgement characteristics.

    reaction_time_s: s, age of the observations it acts on (visuomotor delay). direction_noise_rad: rad,
    standard deviation of the angular error of its stick direction. trust: [0, 1], dispositional trust in the
    robot: the starting belief and how tolerant it is of the arm's heading. skill: [0, 1], precision: grasp /
    placement tolerances, judgement error, anticipation of the arm's motion, overshoot rate.
    switch_pause_s: s, the pause after pressing B before it moves in the new mode (at least its reaction time).
    let_go_propensity: [0, 1], the chance that it starts an attempt with its hands off the stick to watch what
    the robot does (what the familiarisation task "let go when it is on its way" teaches).
    tempo: > 0, unitless, how long its pauses at the stick last (the one after B, the look after a tap) as a
    multiple of the population's (1: as drawn; above 1 a slower person; ``practised`` scales it per attempt).
    tolerance_factor: > 0, unitless, its x-y and z tolerances as a multiple of those its skill gives (1: as
    drawn; above 1 it settles for less exact positions, and gets there sooner).
    keeps_control: it never hands control to the robot: never starts an attempt hands off, never lets go to see
    what the robot does, and fights any motion of the arm it did not push for (``study.simulated.trust``).
    glance_hz: 1/s, how often, pushing toward a target still far off, it stops to look where the arm is (for
    ``look_s``; 0: it never does, it pushes on until the fine positioning).
    stall_patience_s: s without progress toward what it is doing after which it pushes through (full deflection
    held: no tap-and-look, no let-go); 0: never. wrong_object_notice_m: m, hands off with the gripper open,
    the arm heading for another object closer than this: it takes the stick; 0: never.
    steer_forward_ratio: unitless, going forward to its object, how much forward deflection it keeps in a
    sideways correction, as a multiple of the sideways deflection (it steers through, not stops to square up);
    0: a sideways nudge alone. pause_notice_m: m, its hand off the stick for a pause (after B, a look, a
    glance), the arm heading for another object closer than this: it takes the stick at once; 0: never.
    practice_scale: > 0, unitless, how much more than the population's ``practice_gain`` its first attempts
    are slowed by unfamiliarity (1: as much; ``practice_factor``'s ``scale``). pull_lean: unitless, having lost
    its line-up in front of its object ``LINE_UP_TRIES`` times in a sub-goal, the sideways deflection per unit
    of forward deflection it pushes with, against the side its lane was lost to on average (it leans against the
    pull before it comes; 1: 45 degrees against a pull that always drew it one way); 0: it never does.
    """

    reaction_time_s: float
    direction_noise_rad: float
    trust: float
    skill: float
    switch_pause_s: float
    let_go_propensity: float = 0.0
    tempo: float = 1.0
    tolerance_factor: float = 1.0
    keeps_control: bool = False
    glance_hz: float = 0.0
    # How it gets out of trouble (docs/simulated-participants.md section 3.2); population constants, 0: off.
    stall_patience_s: float = 0.0
    wrong_object_notice_m: float = 0.0
    steer_forward_ratio: float = 0.0
    pause_notice_m: float = 0.0
    resume_pause_s: float = 0.0
    practice_scale: float = 1.0
    pull_lean: float = 0.0
    # Attentional lapses (docs/simulated-participants.md section 3.3); population constants, probability 0: off.
    lapse_probability: float = 0.0
    lapse_median_s: float = 1.0

    # Derived quantities; each formula is documented in docs/simulated-participants.md.
    @property
    def tolerance_xy_m(self) -> float:
        """m: horizontal error it accepts as "around the object" / "above the placement"."""
        return (0.006 + 0.008 * (1.0 - self.skill)) * self.tolerance_factor

    @property
    def tolerance_z_m(self) -> float:
        """m: vertical error it accepts at the grasp height and at the placement."""
        return (0.008 + 0.008 * (1.0 - self.skill)) * self.tolerance_factor

    @property
    def judgement_sd_m(self) -> float:
        """m: standard deviation of its per-approach error in judging where the target is (per axis)."""
        return 0.001 + 0.003 * (1.0 - self.skill)

    @property
    def overshoot_probability(self) -> float:
        """Chance, at each judged arrival, of holding the stick a little too long."""
        return 0.35 * (1.0 - self.skill)

    @property
    def anticipation(self) -> float:
        """Fraction of its reaction delay it extrapolates the arm's motion over (0: none, 1: all)."""
        return self.skill

    @property
    def handover_cos(self) -> float:
        """Cosine of the largest angle between the arm's motion and its target direction it accepts while
        it lets the robot drive: 20 deg for trust 0, 70 deg for trust 1."""
        return math.cos(math.radians(20.0 + 50.0 * self.trust))

    @property
    def switch_hold_s(self) -> float:
        """s: how long it holds the stick still after pressing B (its switch pause at its tempo)."""
        return self.switch_pause_s * self.tempo

    @property
    def look_s(self) -> float:
        """s: how long it looks after a tap of the stick near the target (its reaction time at its tempo)."""
        return self.reaction_time_s * self.tempo

    @property
    def resume_hold_s(self) -> float:
        """s: how long it holds the stick still when it takes it back from a robot that drove alone (the
        population's resume pause at its tempo: one slower at the stick re-orients slower)."""
        return self.resume_pause_s * self.tempo

    def practised(self, factor: float) -> OperatorParams:
        """This person after practice: its pauses (``tempo``) and the angular error of its stick direction
        times ``factor`` (``practice_factor``; 1: itself, unchanged)."""
        if factor == 1.0:
            return self
        return replace(self, tempo=self.tempo * factor, direction_noise_rad=self.direction_noise_rad * factor)


# The let-go propensity's beta (mean, concentration = a + b); docs/simulated-participants.md says why these.
LET_GO_MEAN = 0.3
LET_GO_CONCENTRATION = 4.0

# The recovery mechanisms' fields and the pause on taking the stick back (docs/simulated-participants.md section
# 3.2): >= 0, 0 switches one off.
RECOVERY_FIELDS = ("stall_patience_s", "wrong_object_notice_m", "steer_forward_ratio", "pause_notice_m",
                   "resume_pause_s", "pull_lean")

# Where the lognormal draws are clipped (no person is outside these), in the units of their names.
REACTION_RANGE_S = (0.15, 0.80)
NOISE_RANGE_DEG = (3.0, 30.0)
SWITCH_EXTRA_RANGE_S = (0.05, 1.5)
TEMPO_RANGE = (0.4, 3.0)
TOLERANCE_FACTOR_RANGE = (0.4, 3.0)
PRACTICE_SCALE_RANGE = (0.1, 5.0)


@dataclass(frozen=True)
class Population:
    """The distributions ``draw_params`` draws each participant's ``OperatorParams`` from.

    Lognormals are given by their median and the standard deviation of the log (reaction_*: s; noise_*: deg;
    switch_extra_*: s, the pause after B beyond the reaction time); the betas by their mean in (0, 1) and
    concentration a + b > 0 (a = mean x concentration, b = (1 - mean) x concentration). The defaults are the
    population of docs/simulated-participants.md; ``let_go_*`` is the beta of the let-go propensity (the chance
    of starting an attempt hands off, to watch the robot). A field's name is the factor name a sweep file varies
    (``population.<field>``), so a new field is a new factor.

    The mechanisms of issue 21 (docs/simulated-participants.md section 2), each off at its default, so the
    default population acts as it did before them: ``tempo_log_sd`` / ``tolerance_log_sd``, the log-sd of
    lognormals of median 1 of a person's ``tempo`` and ``tolerance_factor`` (0: everyone 1); ``practice_gain``
    / ``practice_rate``, the power law of practice of ``practice_factor`` (gain 0: off); and
    ``practice_gain_log_sd``, the log-sd of a lognormal of median 1 of a person's ``practice_scale`` (people
    differ in how unfamiliar they are at first; 0: everyone the population's gain);
    ``keeps_control_share``, the share [0, 1] of people who never hand control to the robot (0: none);
    ``glance_rate_hz``, how often (1/s) everyone stops mid-motion to look (0: never; each look lasts its
    ``look_s``, so a slower tempo makes it costlier).
    ``stall_patience_s`` (s), ``wrong_object_notice_m`` (m), ``steer_forward_ratio`` (unitless) and
    ``pause_notice_m`` (m) are how people get out of trouble, and ``resume_pause_s`` (s, at tempo 1) how long
    they hold the stick still on taking it back from a robot that drove alone, and ``pull_lean`` (unitless) how
    far it leans against a pull that keeps drawing it off its lane (section 3.2; 0, the default, is off), the
    same for everyone.
    ``lapse_probability`` ([0, 1), per stop it judges due; 0, the default, is off) and ``lapse_median_s`` (s, the
    lognormal median of a lapse's length) are its attentional lapses (section 3.3), the same for everyone.
    """

    reaction_median_s: float = 0.30
    reaction_log_sd: float = 0.25
    noise_median_deg: float = 10.0
    noise_log_sd: float = 0.35
    trust_mean: float = 4 / 6
    trust_concentration: float = 6.0
    skill_mean: float = 5 / 8
    skill_concentration: float = 8.0
    switch_extra_median_s: float = 0.25
    switch_extra_log_sd: float = 0.40
    let_go_mean: float = LET_GO_MEAN
    let_go_concentration: float = LET_GO_CONCENTRATION
    tempo_log_sd: float = 0.0
    tolerance_log_sd: float = 0.0
    practice_gain: float = 0.0
    practice_rate: float = 0.5
    practice_gain_log_sd: float = 0.0
    keeps_control_share: float = 0.0
    glance_rate_hz: float = 0.0
    # How people get out of trouble (docs/simulated-participants.md section 3.2): 0 is off, today's operator.
    stall_patience_s: float = 0.0
    wrong_object_notice_m: float = 0.0
    steer_forward_ratio: float = 0.0
    pause_notice_m: float = 0.0
    resume_pause_s: float = 0.0
    pull_lean: float = 0.0
    # Attentional lapses (section 3.3): 0 is off; the median matters only while the probability is above 0.
    lapse_probability: float = 0.0
    lapse_median_s: float = 1.0

    @staticmethod
    def field_range(name: str) -> tuple[float, float, bool, bool]:
        """(low, high, low_open, high_open) of a field's allowed values, from its name's suffix (a recovery
        mechanism's field, ``RECOVERY_FIELDS``, may be 0: off; a ``_probability`` is a chance below 1)."""
        if name in RECOVERY_FIELDS:
            return 0.0, math.inf, False, True
        if name.endswith("_probability"):
            return 0.0, 1.0, False, True
        if name.endswith("_mean"):
            return 0.0, 1.0, True, True
        if name.endswith("_log_sd"):
            return 0.0, 5.0, False, False
        if name.endswith("_share"):
            return 0.0, 1.0, False, False
        if name.endswith(("_gain", "_hz")):
            return 0.0, math.inf, False, True
        return 0.0, math.inf, True, True  # medians and concentrations: positive

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any], source: str) -> Population:
        """A population with ``values`` replacing the defaults; ConfigError (file ``source``, the key, what is
        expected) for an unknown name, a value that is not a number, or one out of its field's range."""
        from study.errors import ConfigError

        names = [f.name for f in fields(cls)]
        for name, value in values.items():
            if name not in names:
                raise ConfigError(source, f"population.{name}", f"one of {', '.join(names)}", name)
            low, high, low_open, high_open = cls.field_range(name)
            expected = (f"a number {'>' if low_open else '>='} {low:g}"
                        + (f" and {'<' if high_open else '<='} {high:g}" if math.isfinite(high) else ""))
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise ConfigError(source, f"population.{name}", expected, value)
            if value < low or (low_open and value == low) or value > high or (high_open and value == high):
                raise ConfigError(source, f"population.{name}", expected, value)
        return replace(cls(), **{k: float(v) for k, v in values.items()})


# Fields added after sweep folders and calibration runs were first kept: each is left out of a sweep cell's id
# and a calibration's fingerprint while it has its default value (the mechanism off), so a folder made before
# the field existed resumes with it off. A new field off by default belongs here.
FIELDS_LEFT_OUT_AT_DEFAULT = ("practice_gain_log_sd", "resume_pause_s", "lapse_probability", "lapse_median_s",
                              "pull_lean")


def population_identity(population: Population) -> dict[str, float]:
    """The population's fields as a sweep cell's id and a calibration's fingerprint hash them: every field but
    those of ``FIELDS_LEFT_OUT_AT_DEFAULT`` that have their default value."""
    default = Population()
    return {f.name: getattr(population, f.name) for f in fields(population)
            if not (f.name in FIELDS_LEFT_OUT_AT_DEFAULT and getattr(population, f.name) == getattr(default, f.name))}


def _beta(rng: np.random.Generator, mean: float, concentration: float) -> float:
    return float(rng.beta(mean * concentration, (1.0 - mean) * concentration))


def _lognormal(rng: np.random.Generator, median: float, log_sd: float, clip: tuple[float, float]) -> float:
    return float(np.clip(median * math.exp(log_sd * rng.standard_normal()), *clip))


def practice_factor(population: Population, attempts_done: int, scale: float = 1.0) -> float:
    """Unitless: how much longer its pauses and how much larger its stick's angular error are in an attempt
    after ``attempts_done`` attempts of the session (any task, practice included), than once fully practised:
    1 + practice_gain x scale x (attempts_done + 1) ^ -practice_rate, a power law of practice (Newell and
    Rosenbloom 1981, with one attempt of prior experience); scale: the person's ``practice_scale``; exactly 1
    at gain 0."""
    if population.practice_gain == 0.0:
        return 1.0
    return 1.0 + population.practice_gain * scale * math.pow(attempts_done + 1, -population.practice_rate)


PARAMETER_DISTRIBUTIONS: dict[str, str] = {
    "reaction_time_s": "lognormal, median 0.30 s, log-sd 0.25, clipped to [0.15, 0.80] s",
    "direction_noise_rad": "lognormal, median 10 deg, log-sd 0.35, clipped to [3, 30] deg",
    "trust": "beta(4, 2) (mean 0.67)",
    "skill": "beta(5, 3) (mean 0.63)",
    "switch_pause_s": "reaction_time_s + lognormal extra, median 0.25 s, log-sd 0.40, clipped to [0.05, 1.5] s",
    "let_go_propensity": "beta with mean LET_GO_MEAN (0.3) and concentration LET_GO_CONCENTRATION (4): beta(1.2, 2.8)",
    "tempo": "lognormal, median 1, log-sd tempo_log_sd (default 0: everyone 1), clipped to [0.4, 3]",
    "tolerance_factor": "lognormal, median 1, log-sd tolerance_log_sd (default 0: everyone 1), clipped to [0.4, 3]",
    "keeps_control": "true with probability keeps_control_share (default 0: nobody)",
    "practice_scale": "lognormal, median 1, log-sd practice_gain_log_sd (default 0: everyone 1), clipped to "
                      "[0.1, 5]; drawn last",
}


def draw_params(
    pilot_seed: int, participant_code: str, population: Population = Population()
) -> OperatorParams:
    """The participant's parameters, drawn from ``population`` (the default is the distributions of
    ``PARAMETER_DISTRIBUTIONS``) with a generator seeded by a stable hash of (pilot_seed,
    participant_code): the same pair always gives the same person (under another population the lognormal
    draws keep their standard-normal deviates, so a person's relative place in them is kept)."""
    pop = population
    rng = np.random.default_rng(stable_seed("operator-params", pilot_seed, participant_code))
    # The order of the draws is part of who a person is: a new parameter is drawn after the others.
    reaction = _lognormal(rng, pop.reaction_median_s, pop.reaction_log_sd, REACTION_RANGE_S)
    noise_deg = _lognormal(rng, pop.noise_median_deg, pop.noise_log_sd, NOISE_RANGE_DEG)
    trust = _beta(rng, pop.trust_mean, pop.trust_concentration)
    skill = _beta(rng, pop.skill_mean, pop.skill_concentration)
    extra = _lognormal(rng, pop.switch_extra_median_s, pop.switch_extra_log_sd, SWITCH_EXTRA_RANGE_S)
    # Drawn after every other parameter, so adding it left everyone's other parameters as they were.
    let_go = _beta(rng, pop.let_go_mean, pop.let_go_concentration)
    # Issue 21's per-person mechanisms, after the let-go propensity (at their defaults each draw is exactly the
    # neutral value, so everyone's behaviour is as before them); keeps_control, then the practice scale, last.
    tempo = _lognormal(rng, 1.0, pop.tempo_log_sd, TEMPO_RANGE)
    tolerance_factor = _lognormal(rng, 1.0, pop.tolerance_log_sd, TOLERANCE_FACTOR_RANGE)
    keeps_control = bool(rng.random() < pop.keeps_control_share)
    practice_scale = _lognormal(rng, 1.0, pop.practice_gain_log_sd, PRACTICE_SCALE_RANGE)
    return OperatorParams(
        reaction_time_s=reaction,
        direction_noise_rad=math.radians(noise_deg),
        trust=trust,
        skill=skill,
        switch_pause_s=reaction + extra,
        let_go_propensity=let_go,
        tempo=tempo,
        tolerance_factor=tolerance_factor,
        keeps_control=keeps_control,
        glance_hz=pop.glance_rate_hz,  # the population's, not a draw
        stall_patience_s=pop.stall_patience_s,
        wrong_object_notice_m=pop.wrong_object_notice_m,
        steer_forward_ratio=pop.steer_forward_ratio,
        pause_notice_m=pop.pause_notice_m,
        resume_pause_s=pop.resume_pause_s,
        practice_scale=practice_scale,
        pull_lean=pop.pull_lean,
        lapse_probability=pop.lapse_probability,
        lapse_median_s=pop.lapse_median_s,
    )
