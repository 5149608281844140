"""The study's vocabulary: measures, Likert items, tasks and treatments, and how names are matched.

The objective measures (time, input) are defined here; the Likert items are the study's own, from its
protocol (``study.protocol.LikertItem``: id, label, direction; read by ``analysis.items``), so an item added
to a protocol reaches every test, Table I and the report with nothing changed here. A ``Vocabulary`` is the
two together, carried by the data (``StudyData.vocabulary``).

Names in the data are matched without regard to case, spaces, hyphens or punctuation (``SAG``, ``sag`` and
``Sag`` are one treatment; ``Future Collab.``, an item's label, is the item ``collaboration``). Every name gets
a *key* (the canonical lower-case name used inside the analysis) and keeps its *spelling* (as the data write
it, used in every output).
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass

from study.protocol import Questionnaire


@dataclass(frozen=True)
class Measure:
    """One outcome measure.

    key: canonical name. label: the column title the paper uses (an item's from its protocol). unit: for
    sentences ("s", or "" for unitless scores). lower_is_better: the direction used by the non-inferiority
    test, the "best" mark in Table I and the hypotheses. likert: a questionnaire item (ordinal; gets Friedman
    and Wilcoxon).
    """

    key: str
    label: str
    unit: str
    lower_is_better: bool
    likert: bool


# Order matters: it is the order of results.json and the report (the items follow, in protocol order).
OBJECTIVE_MEASURES: tuple[Measure, ...] = (
    Measure("time_s", "Completion time", "s", True, False),
    # Sum of ||u_h|| over 10 Hz ticks: units of 0.1 s at full stick deflection.
    Measure("input_magnitude", "Input magnitude", "", True, False),
    # The same input as a plain integral of ||u_h|| dt, in seconds at full deflection.
    Measure("input_integral_s", "Input integral", "s", True, False),
)


@dataclass(frozen=True)
class Vocabulary:
    """The measures an analysis knows: ``OBJECTIVE_MEASURES``, then the study's Likert items (protocol order).

    scale: (lowest, highest) answer of the items' scale (the protocol's scale_min, scale_max). source: where the
    items came from, for the report ("materials/paper.toml of the export", ...).
    """

    measures: tuple[Measure, ...]
    scale: tuple[int, int]
    source: str

    @classmethod
    def from_questionnaire(cls, questionnaire: Questionnaire, source: str) -> Vocabulary:
        """The objective measures and ``questionnaire``'s items (key = id, label, direction from the protocol)."""
        items = tuple(Measure(it.id, it.label, "", not it.higher_is_better, True) for it in questionnaire.items)
        return cls(OBJECTIVE_MEASURES + items, (questionnaire.scale_min, questionnaire.scale_max), source)

    def __iter__(self) -> Iterator[Measure]:
        return iter(self.measures)

    def __contains__(self, key: object) -> bool:
        return any(m.key == key for m in self.measures)

    def measure(self, key: str) -> Measure:
        """The measure of a canonical key; KeyError for a key the vocabulary lacks."""
        for m in self.measures:
            if m.key == key:
                return m
        raise KeyError(key)

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(m.key for m in self.measures)

    @property
    def likert_keys(self) -> tuple[str, ...]:
        """The Likert items' keys, in protocol order."""
        return tuple(m.key for m in self.measures if m.likert)

    def key(self, name: str) -> str:
        """The canonical key of a measure name: a key of this vocabulary as written, an item's label
        (``Future Collab.``), or a known other spelling (``_MEASURE_ALIASES``); an unknown measure keeps its
        normalised name."""
        key = name_key(name)
        if key in self:
            return key
        for m in self.measures:
            if m.likert and name_key(m.label) == key:
                return m.key
        return _MEASURE_ALIASES.get(key, key)


TASKS: tuple[str, ...] = ("pick_and_place", "deceptive_grasping", "shelving")
TREATMENTS: tuple[str, ...] = ("teleop", "sag", "vosa")
NO_PREFERENCE = "no preference"

# Other spellings of the same name (after normalisation by ``name_key``): the paper's Table I titles (for a
# protocol that gives its items no label) and a few obvious variants another lab may use. They only name a
# measure; an item's direction and label come from the protocol alone, and a spelling whose measure the
# study's protocol lacks is left out like any unknown measure.
_MEASURE_ALIASES: dict[str, str] = {
    "time": "time_s",
    "completion_time": "time_s",
    "completion_time_s": "time_s",
    "duration_s": "time_s",
    "input": "input_magnitude",
    "effort": "input_magnitude",
    "recognized": "recognition",
    "recognised": "recognition",
    "in_control": "control",
    "quickly": "speed",
    "help": "helpfulness",
    "helpful": "helpfulness",
    "trustworthy": "trust",
    "frustrating": "frustration",
    "future_collab": "collaboration",
    "future_collaboration": "collaboration",
    "collaborate": "collaboration",
    "collab": "collaboration",
}
_TASK_ALIASES: dict[str, str] = {
    "pick_place": "pick_and_place",
    "pickandplace": "pick_and_place",
    "pick_n_place": "pick_and_place",
    "deceptive_grasp": "deceptive_grasping",
    "deceptive_reaching": "deceptive_grasping",
}
_TREATMENT_ALIASES: dict[str, str] = {
    "vosa_ours": "vosa",
    "tele_op": "teleop",
    "teleoperation": "teleop",
}
_NO_PREFERENCE_KEYS = frozenset({"", "none", "no_preference", "neutral", "neutral_no_preference", "no_pref", "na"})


def name_key(name: str) -> str:
    """Lower case, every run of non-alphanumerics turned into one underscore, trimmed: ``'Future Collab.'``
    becomes ``'future_collab'``, ``'SAG'`` becomes ``'sag'``."""
    return re.sub(r"[^0-9a-z]+", "_", str(name).strip().lower()).strip("_")


def task_key(name: str) -> str:
    """The canonical key of a task name (a task of another lab's protocol keeps its normalised name)."""
    key = name_key(name)
    return _TASK_ALIASES.get(key, key)


def treatment_key(name: str) -> str:
    """The canonical key of a treatment name (an unknown treatment keeps its normalised name)."""
    key = name_key(name)
    return _TREATMENT_ALIASES.get(key, key)


def is_no_preference(name: str) -> bool:
    """True for the answers that mean "no preference" (``none``, ``neutral``, ``no preference``, empty)."""
    return name_key(name) in _NO_PREFERENCE_KEYS


def ordered(keys: list[str] | set[str], canonical: tuple[str, ...]) -> list[str]:
    """``keys`` in the canonical order first (tasks, treatments or measures), then the rest alphabetically."""
    known = [k for k in canonical if k in keys]
    return known + sorted(k for k in keys if k not in canonical)
