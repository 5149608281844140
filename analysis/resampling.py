"""Drawing participants with replacement, balanced over the counterbalancing design's sequences.

A study counterbalanced by a design of B rows (a Williams design for 3 treatments: B = 6 orders, each task
a cyclic shift of the rows; ``study.design``) is balanced after every whole block of B participants. A
resample of N = b x B participants mirrors that: b draws, with replacement, from the participants of each
sequence of the design (a participant's sequence is its row, read from its stored allocations). A
sequence with nobody in the source is drawn from the whole pool instead, and the plan says so. Without
allocations (a tidy CSV) participants are drawn from the whole pool, N need not be a whole block, and the
plan says that too.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from analysis.data import StudyData
from analysis.measures import task_key, treatment_key
from study.design import allocate, design_rows
from study.errors import UserError


@dataclass(frozen=True)
class SamplingPlan:
    """How resamples are drawn.

    participants: the source's participant codes (indices below refer to them). block: participants per
    whole block (the design's rows; 1 when there is no design to balance). strata: per design sequence, the
    indices of the participants allocated to it (empty where the source has nobody in it; drawn from
    everyone then); a single stratum of everyone when resamples are not balanced. design: the design in
    words (kind, rows), or None. notes: what a reader must know about the draw, one sentence each.
    protocol: the protocol the design came from (the --protocol path, or the file name the source keeps),
    or None.
    """

    participants: tuple[str, ...]
    block: int
    strata: tuple[tuple[int, ...], ...]
    design: str | None
    notes: tuple[str, ...]
    protocol: str | None = None

    @property
    def balanced(self) -> bool:
        """Resamples are balanced over the design's sequences."""
        return len(self.strata) > 1

    def round_n(self, n: int) -> int:
        """``n`` rounded up to whole blocks."""
        return -(-n // self.block) * self.block

    def draw(self, n: int, reps: int, rng: np.random.Generator) -> np.ndarray:
        """(reps, n) participant indices: ``n`` (a whole number of blocks) participants per resample."""
        if n % self.block:
            raise ValueError(f"n = {n} is not a whole number of blocks of {self.block}")
        everyone = np.arange(len(self.participants))
        per_stratum = n // len(self.strata)
        columns = []
        for stratum in self.strata:
            pool = np.asarray(stratum) if stratum else everyone
            columns.append(pool[rng.integers(len(pool), size=(reps, per_stratum))])
        return np.concatenate(columns, axis=1)


def plan_sampling(data: StudyData, protocol: Path | None = None) -> SamplingPlan:
    """The sampling plan for ``data``: the design from ``protocol`` (a TOML file) if given, else from the
    protocol the source keeps (an export's ``materials/``, a database); balanced where the source has
    allocations. Raises ``UserError`` when ``protocol`` cannot be read or does not match the data."""
    from study.protocol import load_protocol, parse_protocol

    participants = tuple(data.participants)
    if protocol is not None:
        loaded = load_protocol(protocol)
        where = protocol_name = str(protocol)
    elif data.protocol is not None:
        name, text = data.protocol
        loaded = parse_protocol(text, name, files=())
        where, protocol_name = f"the source's protocol {name}", name
    else:
        everyone = (tuple(range(len(participants))),)
        return SamplingPlan(participants, 1, everyone, None, (
            "The source holds no protocol and no allocations (a tidy CSV): participants are drawn from the whole "
            "pool, without regard to treatment order; pass --protocol to plan in the design's whole blocks.",))
    treatments = loaded.treatment_names
    tasks = loaded.task_names
    rows = design_rows(loaded.design, treatments)
    unknown = sorted({treatment_key(t) for t in treatments} - set(data.treatments))
    if protocol is not None and len(unknown) == len(treatments):
        raise UserError(f"--protocol {protocol}: its treatments ({', '.join(treatments)}) are none of the data's "
                        f"({', '.join(data.spell(t) for t in data.treatments)}); expected the study's protocol")
    design = f"{loaded.design.kind} design, {len(rows)} sequences of {len(treatments)} treatments ({where})"
    if len(rows) <= 1:
        everyone = (tuple(range(len(participants))),)
        why = "it has no rows to balance" if not rows else "everyone has the same order"
        return SamplingPlan(participants, 1, everyone, design, (
            f"The {loaded.design.kind} design is not balanced by blocks ({why}): participants are drawn from the "
            "whole pool.",), protocol_name)
    block = len(rows)
    if data.allocations is None:
        everyone = (tuple(range(len(participants))),)
        return SamplingPlan(participants, block, everyone, design, (
            f"N is planned in whole blocks of {block} (the {design}), but the source holds no allocations, so "
            "participants are drawn from the whole pool without regard to their sequence.",), protocol_name)
    sequences = [
        tuple((task_key(t), tuple(treatment_key(x) for x in order))
              for t, order in allocate(loaded.design, treatments, tasks, i).items())
        for i in range(block)
    ]
    observed = _observed_sequences(data)
    strata: list[list[int]] = [[] for _ in sequences]
    unmatched = []
    for index, code in enumerate(participants):
        seq = observed.get(code)
        match = [s for s, want in enumerate(sequences) if seq is not None and dict(want) == seq]
        if match:
            strata[match[0]].append(index)
        else:
            unmatched.append(code)
    notes = [f"Each resample draws N / {block} participants, with replacement, from each of the {block} "
             f"sequences of the design ({design}), so every resample is as balanced as the study."]
    empty = [i + 1 for i, s in enumerate(strata) if not s]
    if empty:
        notes.append(f"Sequence(s) {', '.join(map(str, empty))} of {block} have no participant in the source; "
                     "their places are drawn from everyone.")
    if unmatched:
        shown = ", ".join(unmatched[:5]) + (", ..." if len(unmatched) > 5 else "")
        notes.append(f"{len(unmatched)} participant(s) ({shown}) have no allocation matching a sequence of the "
                     "design; they are drawn only in place of an empty sequence.")
    return SamplingPlan(participants, block, tuple(tuple(s) for s in strata), design, tuple(notes), protocol_name)


def _observed_sequences(data: StudyData) -> dict[str, dict[str, tuple[str, ...]]]:
    """Each participant's treatment order per task (keys), from the source's allocations."""
    assert data.allocations is not None
    out: dict[str, dict[str, tuple[str, ...]]] = {}
    ordered = data.allocations.sort_values(["participant", "task_key", "position"], kind="stable")
    for (code, task), group in ordered.groupby(["participant", "task_key"], sort=False):
        out.setdefault(str(code), {})[str(task)] = tuple(group["treatment_key"])
    return out
