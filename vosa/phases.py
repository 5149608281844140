"""The phase machine (paper section IV-D, design 1.6): which set of goals the assistance uses, and when the arm
returns to its sensing pose.

    OBJECT_SENSING --(arm leaves the sensing pose)--> GRASPING --(gripper closes)--> PLACING
    PLACING --(gripper opens)--> ACTIVE_SENSING --(back at the sensing pose)--> OBJECT_SENSING

- OBJECT_SENSING: the arm is at its sensing pose, where the wrist camera sees the table (VOSA perceives here
  and keeps perceiving while the camera is far enough away to see). Goals: objects. It ends when the end
  effector has moved more than ``sensing_exit_m`` from the sensing pose.
- GRASPING: goals are objects. Closing the gripper ends it: PLACING, or DONE for tasks without placing.
- PLACING: goals are the placement intents not yet used. Opening the gripper releases the object; every
  placement intent within ``placement_release_radius_m`` (5 cm) of the end effector, measured horizontally
  by default (the object sits on the intent, so the gripper is above it by the object's height), is used up.
- ACTIVE_SENSING: the return to the sensing pose. With ``auto_return`` (the assisted treatments' default) the
  machine asks for it on release; otherwise (Teleop's default) it waits for Y with the gripper open, and the
  human moving the stick first means they go for the next object directly (back to GRASPING). It ends
  when the world's homing motion has finished.
- DONE: tasks without placing (deceptive grasping) end at the grasp; the lift is the human's and the world
  judges success. Opening the gripper again (a missed grasp) goes back to GRASPING.

Y with the gripper open asks for the sensing pose from any phase; a homing motion seen from any phase enters
ACTIVE_SENSING. The sensing pose is where the end effector is on the first tick (the world resets the arm
there) and again wherever a homing motion ends. Positions: metres, base frame.

``transition(state, observation, config) -> state`` is pure; the state is a frozen dataclass.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, replace

import numpy as np

from vosa.arrays import FloatArray

Vec3 = tuple[float, float, float]


class Phase(enum.Enum):
    OBJECT_SENSING = "object_sensing"
    GRASPING = "grasping"
    PLACING = "placing"
    ACTIVE_SENSING = "active_sensing"
    DONE = "done"


@dataclass(frozen=True)
class PhaseConfig:
    """The phase machine's parameters.

    placement_intents: ((x, y, z), ...) metres, base frame (empty for tasks without placing). has_placing:
    False for tasks that end at a grasp. auto_return: ask for the sensing pose on every release.
    placement_release_radius_m: a placement intent this close to the release point is used up.
    release_distance_3d: measure that distance in 3-D instead of horizontally. grasp_placement_lift_m: the
    authors' rule, None (off) by default: at grasp time every placement goal's z becomes the grasp height
    plus this offset (they used 0.08 m in pick and place, 0.257 m otherwise), so the robot carries the
    object over the intent instead of into it. sensing_exit_m: leaving the sensing pose by this much ends
    OBJECT_SENSING. home_tolerance_m: a requested return counts as done this close to the sensing pose when
    no homing motion was seen (a world that homes within one tick).
    """

    placement_intents: tuple[Vec3, ...] = ()
    has_placing: bool = True
    auto_return: bool = True
    placement_release_radius_m: float = 0.05
    release_distance_3d: bool = False
    grasp_placement_lift_m: float | None = None
    sensing_exit_m: float = 0.03
    home_tolerance_m: float = 0.02


@dataclass(frozen=True)
class PhaseObservation:
    """What the phase machine looks at each tick.

    ee_position: (x, y, z) metres, base frame. gripper_closed: the world's gripper state. homing: a homing
    motion is in progress. human_active: the human's stick is deflected this tick. home_pressed: Y was
    pressed this tick.
    """

    ee_position: Vec3
    gripper_closed: bool
    homing: bool = False
    human_active: bool = False
    home_pressed: bool = False


@dataclass(frozen=True)
class PhaseState:
    """The machine's state after a tick.

    phase: the current phase. changed: the phase changed this tick. request_home: ask the world for the
    sensing pose this tick (one tick only). gripper_closed: the gripper as last seen (None before the first
    tick). gripper_changed: it opened or closed this tick. sensing_position: the sensing pose's end-effector
    position. placement_used: one flag per placement intent. placement_height: the placement goals' z after
    the grasp-height rule (None when the rule is off or nothing is held). grasp_position, release_positions:
    where the gripper last closed, and every release so far. home_requested / homing_seen: a return is under
    way, and the world has reported its homing motion. grasps: how many times the gripper closed.
    """

    phase: Phase = Phase.OBJECT_SENSING
    changed: bool = False
    request_home: bool = False
    gripper_closed: bool | None = None
    gripper_changed: bool = False
    sensing_position: Vec3 | None = None
    placement_used: tuple[bool, ...] = ()
    placement_height: float | None = None
    grasp_position: Vec3 | None = None
    release_positions: tuple[Vec3, ...] = ()
    home_requested: bool = False
    homing_seen: bool = False
    grasps: int = 0


def initial_state(config: PhaseConfig) -> PhaseState:
    """The state before the first tick of an attempt: OBJECT_SENSING, no placement intent used."""
    return PhaseState(placement_used=(False,) * len(config.placement_intents))


def _dist(a: Vec3, b: Vec3, horizontal: bool = False) -> float:
    dz = 0.0 if horizontal else a[2] - b[2]
    return math.sqrt((a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 + dz * dz)


def placement_goals(state: PhaseState, config: PhaseConfig) -> tuple[FloatArray, tuple[int, ...]]:
    """The placement intents still free, as goals: ((P', 3) metres with the grasp-height rule applied,
    their indices into ``config.placement_intents``)."""
    indices = tuple(i for i, used in enumerate(state.placement_used) if not used)
    if not indices:
        return np.zeros((0, 3)), ()
    goals = np.array([config.placement_intents[i] for i in indices], dtype=float)
    if state.placement_height is not None:
        goals[:, 2] = state.placement_height
    return goals, indices


def _goal_position(i: int, state: PhaseState, config: PhaseConfig) -> Vec3:
    x, y, z = config.placement_intents[i]
    return (x, y, z if state.placement_height is None else state.placement_height)


def _grasp(state: PhaseState, obs: PhaseObservation, config: PhaseConfig) -> PhaseState:
    height = None if config.grasp_placement_lift_m is None else obs.ee_position[2] + config.grasp_placement_lift_m
    return replace(
        state,
        phase=Phase.PLACING if config.has_placing else Phase.DONE,
        grasp_position=obs.ee_position,
        placement_height=height,
        grasps=state.grasps + 1,
        home_requested=False,
        homing_seen=False,
    )


def _release(state: PhaseState, obs: PhaseObservation, config: PhaseConfig) -> PhaseState:
    used = tuple(
        flag
        or _dist(obs.ee_position, _goal_position(i, state, config), not config.release_distance_3d)
        <= config.placement_release_radius_m
        for i, flag in enumerate(state.placement_used)
    )
    return replace(
        state,
        phase=Phase.ACTIVE_SENSING,
        placement_used=used,
        placement_height=None,
        release_positions=(*state.release_positions, obs.ee_position),
        request_home=config.auto_return,
        home_requested=config.auto_return,
        homing_seen=False,
    )


def _go_home(state: PhaseState) -> PhaseState:
    return replace(state, phase=Phase.ACTIVE_SENSING, request_home=True, home_requested=True, homing_seen=False)


def _quiet(state: PhaseState, obs: PhaseObservation, config: PhaseConfig) -> bool:
    """True when ``obs`` changes nothing in ``state`` (most ticks): ``transition`` then returns it as it is."""
    if state.gripper_closed is None or obs.gripper_closed != state.gripper_closed:
        return False
    if state.changed or state.request_home or state.gripper_changed:
        return False
    phase = state.phase
    if phase is Phase.PLACING or phase is Phase.DONE:
        return True
    if phase is Phase.ACTIVE_SENSING and (state.home_requested or obs.homing):
        return obs.homing and state.homing_seen and state.home_requested
    if obs.homing or (obs.home_pressed and not obs.gripper_closed):
        return False
    if phase is Phase.OBJECT_SENSING:
        assert state.sensing_position is not None
        return _dist(obs.ee_position, state.sensing_position) <= config.sensing_exit_m
    if phase is Phase.ACTIVE_SENSING:
        return not obs.human_active
    return True


def transition(state: PhaseState, obs: PhaseObservation, config: PhaseConfig) -> PhaseState:
    """One tick of the phase machine (design 1.6): the state after seeing ``obs``. Pure."""
    # dataclasses.replace costs microseconds; on a quiet tick the state is returned untouched.
    if _quiet(state, obs, config):
        return state
    return _transition(state, obs, config)


def _transition(state: PhaseState, obs: PhaseObservation, config: PhaseConfig) -> PhaseState:
    """``transition`` without the quiet-tick shortcut (the reference the tests compare it with)."""
    previous_phase = state.phase
    first = state.gripper_closed is None
    closed_edge = not first and obs.gripper_closed and not state.gripper_closed
    opened_edge = not first and not obs.gripper_closed and bool(state.gripper_closed)
    sensing_position = obs.ee_position if first else state.sensing_position
    assert sensing_position is not None  # set on the first tick, never cleared
    s = replace(
        state,
        changed=False,
        request_home=False,
        gripper_closed=obs.gripper_closed,
        gripper_changed=closed_edge or opened_edge,
        sensing_position=sensing_position,
    )
    home_asked = obs.home_pressed and not obs.gripper_closed

    if s.phase is Phase.PLACING:
        if opened_edge:
            s = _release(s, obs, config)
    elif s.phase is Phase.DONE:
        if opened_edge:
            s = replace(s, phase=Phase.GRASPING)
    elif closed_edge:
        s = _grasp(s, obs, config)
    elif s.phase is Phase.ACTIVE_SENSING and (s.home_requested or obs.homing):
        if obs.homing:
            s = replace(s, home_requested=True, homing_seen=True)
        elif s.homing_seen or _dist(obs.ee_position, sensing_position) <= config.home_tolerance_m:
            # Where a homing motion ends is the sensing pose, whatever the world calls home.
            s = replace(s, phase=Phase.OBJECT_SENSING, home_requested=False, homing_seen=False,
                        sensing_position=obs.ee_position if s.homing_seen else sensing_position)
    elif home_asked:
        s = _go_home(s)
    elif obs.homing:
        # A homing motion we did not ask for (the experimenter, the world): follow it.
        s = replace(s, phase=Phase.ACTIVE_SENSING, home_requested=True, homing_seen=True)
    elif s.phase is Phase.OBJECT_SENSING:
        if _dist(obs.ee_position, sensing_position) > config.sensing_exit_m:
            s = replace(s, phase=Phase.GRASPING)
    elif s.phase is Phase.ACTIVE_SENSING and obs.human_active:
        # No return asked for (Teleop without Y): the user goes for the next object from where they are.
        s = replace(s, phase=Phase.GRASPING)
    return replace(s, changed=s.phase is not previous_phase)
