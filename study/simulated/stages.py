"""Where the simulated participant is in its plan: the stages of a sub-goal and how it moves between them.

A sub-goal runs through the stages of ``Stage``: GRASP (line up, reach in; study.simulated.grasp), CLOSING (wait
for the gripper), LIFT and PLACE (study.simulated.carry), OPENING (wait for the gripper), RETURN (wait for the
robot's return to the sensing pose), then the next sub-goal's GRASP, or DONE; OPENING_RETRY opens the gripper
to grasp again (study.simulated.recovery says when). ``Progress`` is where it is, ``Motion`` the state of the
motion it is making in the stage, ``Hold`` what it knows of the object in its hand.

Every stage change goes through ``change_stage``. A new stage: a member of ``Stage`` (in
``Stage.waits_for_gripper`` when it begins with a press of the gripper), its handler (``handler(op, goal, snap)
-> JoystickState``) in ``study.simulated.operator.HANDLERS``, and the ``change_stage`` calls into it.

Units: seconds on the world's clock; metres, base frame.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from study.simulated.plan import SubGoal

if TYPE_CHECKING:
    from study.simulated.operator import SimulatedOperator

SATISFICE_S = 30.0  # s into a sub-goal at which its tolerances have doubled
SATISFICE_MAX = 2.5  # the loosest it gets, times its own tolerances


class Stage(enum.Enum):
    GRASP = "grasp"
    CLOSING = "closing"
    LIFT = "lift"
    OPENING_RETRY = "opening-retry"
    PLACE = "place"
    OPENING = "opening"
    RETURN = "return"
    DONE = "done"

    @property
    def waits_for_gripper(self) -> bool:
        """The stage begins with a press of the gripper and waits for it to close or open."""
        return self in (Stage.CLOSING, Stage.OPENING_RETRY, Stage.OPENING)


@dataclass
class Progress:
    """Where it is in the plan: the sub-goal ``index``, its ``stage`` since ``since`` (s), and since when it
    has worked on this sub-goal (``subgoal_since``, s; None until it starts judging tolerances)."""

    plan: list[SubGoal]
    stage: Stage
    since: float = 0.0
    index: int = 0
    subgoal_since: float | None = None

    @property
    def goal(self) -> SubGoal:
        """The sub-goal it works on now."""
        return self.plan[self.index]


@dataclass
class Motion:
    """The motion it is making in the current stage.

    judgement: (3,) m, its error in judging where the target is (drawn per approach). xy_stage: it moves in
    x-y (else in z). lined_up: in front of its object, level with it and in its lane: going forward.
    backing: a finger was against the object: backing out. squaring: going forward, it corrects a sideways
    error. rising: it goes up before it moves sideways. stall_z / stall_since: the lowest the held object got
    (m) and when (s), to see it rest. planned_object: (3,) m, where its target object was when it planned the
    approach (None: not yet). lost_line_ups: how often in this sub-goal its line-up in front of the object was
    lost on the way in (study.simulated.recovery.LINE_UP_TRIES). drift_sides: the sum, over those losses, of the
    side the tool had drifted to (+1: +y of its lane, -1: -y; ``recovery.pull_lean``).
    """

    judgement: np.ndarray = field(default_factory=lambda: np.zeros(3))
    xy_stage: bool = True
    lined_up: bool = False
    backing: bool = False
    squaring: bool = False
    rising: bool = False
    stall_z: float = math.inf
    stall_since: float = 0.0
    planned_object: np.ndarray | None = None
    lost_line_ups: int = 0
    drift_sides: float = 0.0


@dataclass
class Hold:
    """The object in its hand and the release: the tool's and the object's heights when it closed (m),
    the tool's offset from the object ((3,) m), when it opened (s), whether it has seen the robot's return
    start, and when it last pressed Y (s)."""

    grasp_ee_z: float = 0.0
    grasp_object_z: float = 0.0
    hold_offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    open_time: float = 0.0
    return_seen: bool = False
    last_home_press: float = -math.inf


def change_stage(op: SimulatedOperator, stage: Stage) -> None:
    """Go on to ``stage`` now: the one way the stage changes.

    A stage that waits for the gripper (``Stage.waits_for_gripper``) keeps everything else as it was: its
    hands stay where they were through the press, its judgement of the target stands. Any other stage is a new
    motion: hands back on the stick (no let-go, no watching, no open probe, no fight), the x-y stage first,
    not lined up, not backing out, no stall seen, and a fresh judgement of where the target is.
    """
    op.progress.stage = stage
    op.progress.since = op.clock.now
    if stage.waits_for_gripper:
        return
    op.trust.released = False
    op.trust.watching = False
    op.trust.probe_open = False
    op.trust.fighting = False
    op.motion.xy_stage = True
    op.motion.lined_up = False
    op.motion.backing = False
    op.motion.stall_z = math.inf
    op.new_approach()


def tolerances(op: SimulatedOperator) -> tuple[float, float]:
    """m: the x-y and z errors it accepts now. The longer a sub-goal drags on, the less exacting it gets
    (satisficing): x (1 + elapsed / SATISFICE_S), at most SATISFICE_MAX times its own tolerances."""
    progress, now = op.progress, op.clock.now
    if progress.subgoal_since is None:
        progress.subgoal_since = now
    factor = min(SATISFICE_MAX, 1.0 + (now - progress.subgoal_since) / SATISFICE_S)
    return op.params.tolerance_xy_m * factor, op.params.tolerance_z_m * factor


def finish_subgoal(op: SimulatedOperator) -> None:
    progress = op.progress
    op.counts["subgoals_done"] += 1
    progress.index += 1
    progress.subgoal_since = None
    op.motion.planned_object = None
    op.motion.lost_line_ups = 0
    op.motion.drift_sides = 0.0
    if progress.index >= len(progress.plan):
        change_stage(op, Stage.DONE)
    else:
        change_stage(op, Stage.GRASP)
