"""The share of teleoperation time spent switching joystick modes, from a study database.

Herlant, Holladay and Srinivasa (HRI 2016, "Assistive teleoperation of robot arms via automatic time-optimal
mode switching") found that able-bodied users of a joystick-driven Kinova JACO spent 17.4 % of their task time
switching modes (``HERLANT_2016_SHARE``). The same figure from our data, for any treatment (Teleop by
default, where nothing else moves the arm): for every mode change in an attempt's stored trajectory, the pause
from the last tick with the stick deflected before it to the first deflected tick after it (the hand off the
stick to press B and to find the new mode's direction), summed, divided by the attempts' completion times. A
gripper action or the robot's homing inside that pause bounds it: the time the gripper closes and the robot
returns to its sensing pose is grasping and waiting, not switching (before this rule, 80 % of the pauses
before a switch in a fitted pilot's pick and place were such time).
A switch with no input after it (the attempt ended) counts up to the attempt's last sample.

Works on real participants' and simulated participants' databases alike (``vosa-study pilot`` writes one).
Units: seconds.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from study.errors import UserError
from study.storage import StudyStore

HERLANT_2016_SHARE = 0.174


@dataclass(frozen=True)
class ModeSwitchShare:
    """attempts: attempts counted; switches: mode changes in their trajectories; pause_s: s, the pauses around
    them summed; attempt_time_s: s, the attempts' completion times summed."""

    attempts: int
    switches: int
    pause_s: float
    attempt_time_s: float

    @property
    def share(self) -> float:
        """Fraction of the attempts' time spent switching modes, [0, 1] (0 without attempts)."""
        return self.pause_s / self.attempt_time_s if self.attempt_time_s > 0 else 0.0


def _deflected(row: Mapping[str, Any]) -> bool:
    return any(abs(float(row.get(k) or 0.0)) > 1e-9 for k in ("uh_x", "uh_y", "uh_z"))


def _busy(rows: Sequence[Mapping[str, Any]], i: int) -> bool:
    """Whether at row ``i`` the hand or the robot was busy with something other than switching modes: the stick
    deflected, the gripper changing state (the trigger pulled or released), or the robot homing on its own."""
    row = rows[i]
    if _deflected(row) or bool(row.get("homing")):
        return True
    return i > 0 and "gripper_closed" in row and row.get("gripper_closed") != rows[i - 1].get("gripper_closed")


def switch_pauses(rows: Sequence[Mapping[str, Any]]) -> tuple[int, float]:
    """(number of mode changes, s of pauses around them) in one attempt's trajectory rows (time ``t`` in s,
    the human command ``uh_x/y/z``, the joystick ``mode``; where stored, ``gripper_closed`` and ``homing``), in
    order. A pause runs from the last busy tick before the switch to the first busy tick after it (``_busy``: a
    push, a gripper action, the robot's homing), so the time the gripper closes or the robot returns to its
    sensing pose is not counted as switching. A pause is counted once even when several switches fall into it
    (pressing B twice)."""
    switches, pause = 0, 0.0
    last_busy_t: float | None = None
    counted_until = -float("inf")
    for i, row in enumerate(rows):
        if i > 0 and row.get("mode") != rows[i - 1].get("mode"):
            switches += 1
            start = float(rows[i - 1]["t"]) if last_busy_t is None else last_busy_t
            nxt = next((float(rows[j]["t"]) for j in range(i, len(rows)) if _busy(rows, j)), float(rows[-1]["t"]))
            start = max(start, counted_until)
            if nxt > start:
                pause += nxt - start
                counted_until = nxt
        if _busy(rows, i):
            last_busy_t = float(row["t"])
    return switches, pause


def mode_switch_share(db_path: Path | str, treatment: str = "teleop", phase: str = "task") -> ModeSwitchShare:
    """The mode-switching share of ``treatment``'s attempts in ``phase`` ("task" or "practice") of the study
    database at ``db_path``: every finished attempt, successful or not (its time is time spent either way)."""
    path = Path(db_path)
    if not path.is_file():
        raise UserError(f"{path}: no such study database")
    attempts = switches = 0
    pause = total = 0.0
    with StudyStore.open(path, verify=False) as store:
        for attempt in store.attempts():
            if attempt.treatment != treatment or attempt.phase != phase or attempt.completion_time_s is None:
                continue
            n, p = switch_pauses(store.trajectory(attempt.id))
            attempts += 1
            switches += n
            pause += p
            total += float(attempt.completion_time_s)
    return ModeSwitchShare(attempts, switches, pause, total)
