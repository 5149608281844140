"""The study's records as the store returns them, and the checks of what a person types: participant codes
and demographics."""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from study.errors import UserError

OUTCOMES: tuple[str, ...] = ("success", "failure", "aborted", "interrupted")


PHASES: tuple[str, ...] = ("task", "practice")


MEASURE_KEYS: tuple[str, ...] = (
    "completion_time_s",
    "input_magnitude",
    "input_integral_s",
    "mode_switches",
    "gripper_actions",
    "ended_at",
)


DEMOGRAPHIC_KEYS: tuple[str, ...] = ("age", "gender", "handedness", "robot_experience", "game_experience")


HANDEDNESS: tuple[str, ...] = ("left", "right", "ambidextrous")


_CODE = re.compile(r"[A-Za-z0-9_-]{1,16}")


def validate_code(code: object) -> str:
    """A pseudonymous participant code: 1-16 of A-Z a-z 0-9 _ -, with at least one digit; UserError otherwise.

    The digit requirement refuses codes that are plainly names ("Alice"), which must never reach the data.
    """
    if not isinstance(code, str) or not _CODE.fullmatch(code) or not any(c.isdigit() for c in code):
        raise UserError(
            f"participant code {code!r}: expected 1-16 letters, digits, _ or -, with at least one digit "
            "(a pseudonymous code like P07, never a name)"
        )
    return code


@dataclass(frozen=True)
class Demographics:
    """Optional self-reported demographics, kept in their own table, never joined into trial data.

    age: years. gender: free text as given. handedness: left | right | ambidextrous. robot_experience and
    game_experience: self-rating 1 (none) to 7 (expert).
    """

    age: int | None = None
    gender: str | None = None
    handedness: str | None = None
    robot_experience: int | None = None
    game_experience: int | None = None

    def is_empty(self) -> bool:
        return all(getattr(self, k) is None for k in DEMOGRAPHIC_KEYS)


def _int_field(name: str, value: object, low: int, high: int, what: str) -> int:
    if isinstance(value, bool):
        value = None
    if isinstance(value, str) and re.fullmatch(r"[0-9]{1,4}", value.strip()):
        value = int(value.strip())
    if not isinstance(value, int) or not low <= value <= high:
        raise UserError(f"demographics {name} {value!r}: expected {what}, a whole number from {low} to {high}")
    return value


def validate_demographics(values: Mapping[str, object] | None) -> Demographics | None:
    """Check demographics given as {key: value} (values may be strings from the command line).

    Keys: age (years, 1-120), gender (text up to 40 printable characters, surrounding spaces removed),
    handedness (left / right / ambidextrous, any case), robot_experience and game_experience (1-7). None or an
    empty string means not given. Returns None when nothing is given; UserError names the bad key and value.
    """
    if values is None:
        return None
    if not isinstance(values, Mapping):
        raise UserError(f"demographics: expected a mapping of {', '.join(DEMOGRAPHIC_KEYS)}, got {values!r}")
    out: dict[str, Any] = {}
    for key, value in values.items():
        if key not in DEMOGRAPHIC_KEYS:
            raise UserError(f"demographics: unknown key {key!r}; expected one of {', '.join(DEMOGRAPHIC_KEYS)}")
        if value is None or (isinstance(value, str) and not value.strip()):
            continue
        if key == "age":
            out[key] = _int_field(key, value, 1, 120, "the age in years")
        elif key in ("robot_experience", "game_experience"):
            out[key] = _int_field(key, value, 1, 7, "a self-rating (1 none, 7 expert)")
        elif key == "handedness":
            text = value.strip().lower() if isinstance(value, str) else None
            if text not in HANDEDNESS:
                raise UserError(f"demographics handedness {value!r}: expected one of {', '.join(HANDEDNESS)}")
            out[key] = text
        else:
            text = value.strip() if isinstance(value, str) else None
            if text is None or len(text) > 40 or not text.isprintable():
                raise UserError(f"demographics gender {value!r}: expected text of up to 40 printable characters")
            out[key] = text
    demo = Demographics(**out)
    return None if demo.is_empty() else demo


@dataclass(frozen=True)
class Participant:
    """An enrolled participant: pseudonymous code, 0-based enrollment index, simulated flag, enrollment time
    (ISO UTC) and the allocation fixed at enrollment ({task: treatment names in the participant's order})."""

    code: str
    index: int
    simulated: bool
    enrolled_at: str
    allocation: dict[str, tuple[str, ...]]


@dataclass(frozen=True)
class Attempt:
    """One attempt: ``phase`` "task" or "practice"; ``attempt`` counts from 1 per (participant, task,
    treatment); ``outcome`` None while running (or cut off, until ``mark_interrupted_attempts``). Times in
    Unix seconds; measures in the units of design 3.4 (input_magnitude in the authors' units, 0.1 s at full
    deflection); ``extra`` holds any further measures the runner reported."""

    id: int
    participant: str
    phase: str
    task: str
    treatment: str
    attempt: int
    started_at: float
    ended_at: float | None
    outcome: str | None
    reason: str | None
    completion_time_s: float | None
    input_magnitude: float | None
    input_integral_s: float | None
    mode_switches: int | None
    gripper_actions: int | None
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Answer:
    """One confirmed Likert answer; ``position`` is the treatment's 0-based place in the task's order."""

    participant: str
    task: str
    treatment: str
    position: int
    item: str
    value: int
    answered_at: str


@dataclass(frozen=True)
class Preference:
    """The preference after a task: the blinded label ("I", "II", ..., "none"), the treatment it stood for
    (None for "none"), and the optional comment."""

    participant: str
    task: str
    preference: str
    treatment: str | None
    comment: str
    answered_at: str


@dataclass(frozen=True)
class Event:
    id: int
    participant: str | None
    at: str
    kind: str
    payload: dict[str, Any]


@dataclass(frozen=True)
class Progress:
    """A participant's progress for ``status``: steps done / total, the first step not done (None when all are
    done), attempts and their outcomes, and who runs the participant now (None when nobody does)."""

    code: str
    steps_done: int
    steps_total: int
    current_step: str | None
    attempts: int
    failures: int
    interrupted: int
    running: str | None
