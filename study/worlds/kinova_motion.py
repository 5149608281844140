"""The Kinova world's moves and interruptions: the way to the sensing pose, and what a fault or a lost link means.

The sensing pose (the authors' reset, their Y button and the start of every task): back the tool off (a twist
toward -x and +z for 3 s, linear only), wait until the arm is still (Kortex refuses a joint move started while
the arm still slows down, with CONTROL_WRONG_STARTING_SPEED), then one joint-angle move to the scene's
``[sensing_pose]`` angles (Kortex's ReachJointAngles) or, as an option, the arm's saved action of that name,
waited on by its END / ABORT notification. ``SensingPoseMove`` does it one control tick at a time, so the trial
loop keeps ticking (and the experimenter's keys keep working) while it runs; ``reset`` runs the same ticks until
it is done.

``interruption`` turns what the arm reported (its state, a refused or lost request) into the
``WorldInterrupted`` line the experimenter reads: what happened and what to do before resuming with ``run``.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from study.worlds.base import WorldInterrupted
from study.worlds.kinova_arm import ArmFeedback, KinovaArm, _one_line, is_link_error, sub_error_name

if TYPE_CHECKING:
    from study.worlds.kinova import KinovaConfig

# The authors' sensing pose (their reset command, the same in every task file), Kortex's 0..360 degree readings.
AUTHORS_SENSING_JOINTS_DEG = (287.87, 79.29, 152.622, 253.799, 281.052, 116.668, 90.08)

RESUME = "then run the same `vosa-study run` command again to resume"


class Phase(enum.Enum):
    BACKOFF = "backing off"
    SETTLE = "waiting for the arm to be still"
    MOVE = "moving to the sensing pose"
    DONE = "at the sensing pose"


@dataclass
class SensingPoseMove:
    """One run of back-off, settle, joint move. ``tick(now, fb)`` once per control tick (``now`` in seconds on the
    world's clock, ``fb`` the feedback just read); it sends what the phase needs and returns True once the arm is
    at the pose. A failure stops the arm and raises ``WorldInterrupted``.

    target_deg: (7,) degrees for ``start_joint_move``, or None to run the saved action ``action``.
    """

    arm: KinovaArm
    config: KinovaConfig
    target_deg: np.ndarray | None
    action: str
    started: float
    note: Callable[[str], None]
    phase: Phase = Phase.BACKOFF
    phase_started: float = 0.0
    retries: int = 0

    def __post_init__(self) -> None:
        self.phase_started = self.started
        if self.config.backoff_s <= 0:
            self.phase = Phase.SETTLE

    @property
    def name(self) -> str:
        return self.action if self.target_deg is None else "the sensing pose"

    @property
    def commands_twists(self) -> bool:
        """The move drives the arm with twists now (the watchdog guards them)."""
        return self.phase is Phase.BACKOFF

    def _enter(self, phase: Phase, now: float) -> None:
        self.phase, self.phase_started = phase, now

    def tick(self, now: float, fb: ArmFeedback) -> bool:
        if self.phase is Phase.BACKOFF:
            if now - self.phase_started < self.config.backoff_s:
                self.arm.send_twist(np.asarray(self.config.backoff_velocity_m_s, dtype=float))
            else:
                self.arm.stop_motion()
                self._enter(Phase.SETTLE, now)
        elif self.phase is Phase.SETTLE:
            if float(np.max(np.abs(fb.joint_speeds))) <= self.config.still_deg_s:
                self._start(now)
            elif now - self.phase_started > self.config.settle_timeout_s:
                self._fail(f"the arm did not come to rest within {self.config.settle_timeout_s:g} s before "
                           f"moving to {self.name}; check it in Kinova's web app, {RESUME}")
        elif self.phase is Phase.MOVE:
            self._follow(now)
        return self.phase is Phase.DONE

    def _start(self, now: float) -> None:
        if self.target_deg is None:
            self.arm.start_action(self.action)
        else:
            self.arm.start_joint_move(self.target_deg)
        self._enter(Phase.MOVE, now)

    def _follow(self, now: float) -> None:
        result = self.arm.action_result()
        if result == "ACTION_END":
            self._enter(Phase.DONE, now)
        elif result is not None:
            detail = self.arm.action_detail or result
            if "CONTROL_WRONG_STARTING_SPEED" in detail and self.retries < self.config.start_retries:
                # Still slowing down after all (the joint speeds are sampled once a tick): settle and start again.
                self.retries += 1
                self.note(f"{self.name}: refused while the arm still moved; waiting for it to be still again")
                self._enter(Phase.SETTLE, now)
                return
            self._fail(f"the arm aborted the move to {self.name} ({detail}); clear the fault, the emergency stop "
                       f"or the obstacle, {RESUME}")
        elif now - self.phase_started > self.config.home_timeout_s:
            self._fail(f"the arm did not reach {self.name} within {self.config.home_timeout_s:g} s; check it in "
                       f"Kinova's web app, {RESUME}")

    def _fail(self, line: str) -> None:
        self.arm.stop_motion()
        raise WorldInterrupted(line)


ESTOP_LINE = (f"the arm's emergency stop is pressed: release it, clear the fault (the controller or Kinova's web "
              f"app), {RESUME}")
FAULT_LINE = f"the arm is in fault: check it and clear the fault (the controller or Kinova's web app), {RESUME}"


def fault_line(fb: ArmFeedback) -> str:
    """The experimenter's line for an arm that reports a fault (the emergency stop, or another fault)."""
    return ESTOP_LINE if fb.estop else FAULT_LINE


def interruption(arm: KinovaArm, exc: BaseException, doing: str) -> WorldInterrupted:
    """The ``WorldInterrupted`` for a Kortex request that failed while ``doing`` (e.g. "sending a twist"):
    a lost link, another session in control, a fault or the emergency stop."""
    api = arm.api
    sub = sub_error_name(api, exc)
    if is_link_error(api, exc):
        return WorldInterrupted(f"the link to the arm was lost while {doing} ({_one_line(exc)}): check the "
                                f"Ethernet cable and the arm's power, {RESUME}")
    if sub == "SESSION_NOT_IN_CONTROL":
        return WorldInterrupted(f"another session took control of the arm while {doing} (the web app or another "
                                f"program): release it there, {RESUME}")
    if sub == "ROBOT_IN_EMERGENCY_STOP":
        return WorldInterrupted(ESTOP_LINE)
    if sub == "ROBOT_IN_FAULT":
        return WorldInterrupted(FAULT_LINE)
    return WorldInterrupted(f"the arm refused {doing} ({sub or _one_line(exc)}): check it in Kinova's web app, "
                            f"clear the fault or release the emergency stop, {RESUME}")


def kortex_errors(arm: KinovaArm) -> tuple[type[BaseException], ...]:
    """The exceptions a Kortex request raises when the arm refuses it or the link fails."""
    api = arm.api
    return (api.KServerException, api.KClientException, TimeoutError, ConnectionError, OSError)
