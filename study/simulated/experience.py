"""What an attempt felt like to the simulated participant: the counts it keeps, the questionnaire's input.

``AttemptExperience`` is what ``study.responses`` answers from (and what the pilot stores as a
``simulated_experience`` event); ``Experience`` keeps the counts during the attempt. A new count is a new
field of ``AttemptExperience`` (an int field is a counter: ``COUNTERS``) and one ``counts[...] += 1`` where it
happens.

Units: seconds; positions (the goal match) in metres, base frame.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from vosa.arrays import norm
from vosa.assistance import Diagnostics

GOAL_MATCH_M = 0.06  # the robot's predicted goal this close to its true target counts as "the right one"
ASSISTED_ALPHA = 0.05  # alpha above this: the robot took part in the motion


@dataclass(frozen=True)
class AttemptExperience:
    """What one attempt felt like to the operator, the questionnaire model's input (study.responses).

    duration_s: s, from the first to the last observation. ticks: observed ticks. active_ticks: ticks with
    the stick out of centre. input_integral_s: s, integral of the stick's (normalised) deflection over time.
    fight_ticks / fight_episodes: ticks and onsets of pushing back against the arm moving away from its target.
    handover_ticks: ticks with its hands off while the arm moved toward its target by itself. probes /
    probe_successes: let-go trials and how many showed the robot carrying on. assisted_ticks: ticks the robot
    took part (alpha > 0.05 in the diagnostics). goal_match_ticks: of those, ticks the robot's predicted goal
    lay within GOAL_MATCH_M (6 cm; horizontally for placements) of its true current target. regrasps: grasps
    that failed and were retried. replans: approaches re-planned because the target object moved.
    watch_starts: 1 when it started the attempt with its hands off to watch the robot (let-go propensity).
    mode_switches / gripper_presses / home_presses:
    B, trigger and Y presses. subgoals_done / subgoals_total: sub-goals completed of the plan.
    belief_end: [0, 1], its belief that the robot helps at the end of the attempt (it starts at its trust).
    resume_pauses: how often, taking the stick back from a robot that drove alone, it held the stick still to
    see where the arm was (``resume_pause_s``; stored only when above 0, see ``payload``).
    """

    duration_s: float = 0.0
    belief_end: float = 0.0
    ticks: int = 0
    active_ticks: int = 0
    input_integral_s: float = 0.0
    fight_ticks: int = 0
    fight_episodes: int = 0
    handover_ticks: int = 0
    probes: int = 0
    probe_successes: int = 0
    assisted_ticks: int = 0
    goal_match_ticks: int = 0
    regrasps: int = 0
    replans: int = 0
    watch_starts: int = 0
    mode_switches: int = 0
    gripper_presses: int = 0
    home_presses: int = 0
    subgoals_done: int = 0
    subgoals_total: int = 0
    resume_pauses: int = 0

    def payload(self) -> dict[str, Any]:
        """What the pilot stores of it (its fields; those of ``STORED_WHEN_COUNTED`` only when above 0, so a
        pilot with their mechanism off stores what it stored before the counter existed)."""
        values = asdict(self)
        for name in STORED_WHEN_COUNTED:
            if values[name] == 0:
                del values[name]
        return values

    @property
    def fight_fraction(self) -> float:
        """Fraction of ticks spent fighting the robot, [0, 1]."""
        return self.fight_ticks / self.ticks if self.ticks else 0.0

    @property
    def active_fraction(self) -> float:
        """Fraction of ticks with the stick deflected, [0, 1] (effort)."""
        return self.active_ticks / self.ticks if self.ticks else 0.0

    @property
    def handover_fraction(self) -> float:
        """Fraction of ticks the robot drove toward its target alone, [0, 1]."""
        return self.handover_ticks / self.ticks if self.ticks else 0.0

    @property
    def assisted_fraction(self) -> float:
        """Fraction of ticks the robot took part in the motion, [0, 1]."""
        return self.assisted_ticks / self.ticks if self.ticks else 0.0

    @property
    def goal_match_fraction(self) -> float:
        """Of the assisted ticks, the fraction the robot aimed at its true target, [0, 1] (0.5 if none)."""
        return self.goal_match_ticks / self.assisted_ticks if self.assisted_ticks else 0.5


# Counters of a mechanism that is off by default (a field's default of 0 fills them in when read back).
STORED_WHEN_COUNTED = ("resume_pauses",)

COUNTERS = tuple(
    k for k in AttemptExperience.__dataclass_fields__ if k not in ("duration_s", "input_integral_s", "belief_end")
)



class Experience:
    """The counts of one attempt as it goes (``counts``: each of ``COUNTERS``; ``input_integral_s``: s of
    stick deflection), and the policy's diagnostics recorded for the questionnaire (never used to steer)."""

    def __init__(self, subgoals_total: int) -> None:
        self.counts: dict[str, int] = dict.fromkeys(COUNTERS, 0)
        self.counts["subgoals_total"] = subgoals_total
        self.input_integral_s = 0.0

    def record_diagnostics(
        self, diagnostics: Diagnostics, true_target: Callable[[], tuple[np.ndarray, bool] | None]
    ) -> None:
        """Count an assisted tick, and whether the robot aimed at its true target now (``true_target()``: the
        point, metres, base frame, and whether only the horizontal position counts; None: none now)."""
        if diagnostics.alpha <= ASSISTED_ALPHA:
            return
        self.counts["assisted_ticks"] += 1
        goal = diagnostics.predicted_goal
        target = true_target()
        if goal is None or target is None:
            return
        point, horizontal = target
        diff = np.asarray(goal, dtype=float) - point
        if norm(diff[:2] if horizontal else diff) < GOAL_MATCH_M:
            self.counts["goal_match_ticks"] += 1

    def experience(self, duration_s: float, belief_end: float) -> AttemptExperience:
        """The attempt so far: ``duration_s`` from the first to the last observation, its ``belief_end``."""
        return AttemptExperience(duration_s=duration_s, input_integral_s=self.input_integral_s,
                                 belief_end=belief_end, **self.counts)
