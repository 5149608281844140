"""The assistance policies: Teleop, SAG and VOSA, one tick at a time.

Each tick the policy runs the phase machine (``vosa.phases``), picks that phase's goals (objects while
sensing and grasping, free placement intents while placing, none otherwise), predicts the human's goal
(eq. 1-2, ``vosa.prediction``) and blends the human's and the robot's directions (eq. 3,
``vosa.arbitration``). The treatments differ only in where the object goals come from:

- ``teleop``: none; u = u_h times the speed. The phase machine still runs (diagnostics, the return home on Y).
- ``sag``: the protocol's oracle object list for the task, fixed at construction (complete, incomplete or
  stale: whatever the protocol says).
- ``vosa``: perception only. Whenever the trial loop passes a camera frame while the goals are objects,
  ``vosa.perception.perceive`` runs on it with the configured counter; a frozen result (camera too close)
  keeps the last unfrozen set. The goals are the perceived intents' positions, which include the
  perception config's ``intent_offset_m`` (the protocol's ``[perception]`` value; the authors' offset makes up
  for centroids on the objects' front faces).

Placement intents come from the protocol for sag and vosa alike.

    policy = make_policy("vosa", AssistanceConfig(), placement_intents=..., perception=..., counter=...)
    policy.reset()
    out = policy.step(AssistanceInput(time, ee_position, gripper_closed, homing, human, frame))

Units: metres, seconds, m/s, base frame. ``out.velocity`` never exceeds ``config.speed_m_s`` in norm.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from vosa.arbitration import (
    ALPHA_MAX,
    DEFAULT_ALPHA_FUNCTION,
    IDLE_THRESHOLD,
    SPEED_M_S,
    blend,
    cap_norm,
    make_alpha_function,
)
from vosa.intents import IntentSet
from vosa.joystick import GripperAction, HumanCommand
from vosa.phases import Phase, PhaseConfig, PhaseObservation, PhaseState, initial_state, placement_goals, transition
from vosa.prediction import W1, W2, predict

if TYPE_CHECKING:
    from vosa.camera import RGBDFrame

TREATMENTS = ("teleop", "sag", "vosa")
_OBJECT_PHASES = (Phase.OBJECT_SENSING, Phase.GRASPING)
_NO_GOALS = np.zeros((0, 3))
_NO_VALUES = np.zeros(0)


@dataclass(frozen=True)
class AssistanceConfig:
    """The assistance's parameters (the protocol's ``[assistance]`` values; defaults are the authors').

    speed_m_s: end-effector speed at full command, m/s (5 cm/s). w1, w2: eq. 2's weights. confidence_clip: eq. 2's
    clip bounds, (0, 1); the authors used (0, 0.8) in deceptive grasping. stop_radius_m: u_r,g is zero this close to
    g (0.02 m). alpha_function: "piecewise" | "linear" | "sigmoid"; alpha_params: that function's own parameters
    (``vosa.arbitration.ALPHA_FUNCTIONS``; a parameter not given takes its declared default). alpha_max: the robot's
    largest share while the human gives input (0.8). idle_takeover, idle_threshold: with the stick at rest and c >
    idle_threshold the robot drives on alone (alpha = 1). takeover_needs_input: only after the human has moved the
    stick since the last gripper action (off, the authors' behaviour: with eq. 2's u_h still zero, proximity alone
    can start the arm, e.g. toward the nearest placement intent right after a grasp). auto_return: the assisted
    treatments return to the sensing pose by themselves after each release; teleop_auto_return: the same for Teleop
    (off: Y does it).
    perception_rate_hz: how often VOSA wants a camera frame (the trial loop schedules them; 2 Hz, the
    authors'). grasp_placement_lift_m: the authors' placement-height rule (None: off; see
    ``vosa.phases.PhaseConfig``). placement_release_radius_m: a placement intent this close to a release is
    used up. sensing_exit_m: leaving the sensing pose by this much starts the grasping phase.
    sensing_radius_m: VOSA updates its intents only while the end effector is within this distance of the
    sensing pose (None: wherever perception itself does not freeze). Close to the objects a wrist camera sees
    them partially (their tops leave the image), which drags centroids down and sideways; the authors stopped
    updating once the arm had moved forward (end effector x > 0.45 m, about 0.15 m from their sensing pose).
    Off by default, which keeps G updating while the arm moves (new objects arriving, as in shelving).
    """

    speed_m_s: float = SPEED_M_S
    w1: float = W1
    w2: float = W2
    confidence_clip: tuple[float, float] = (0.0, 1.0)
    stop_radius_m: float = 0.02
    alpha_function: str = DEFAULT_ALPHA_FUNCTION
    alpha_params: Mapping[str, float] = field(default_factory=dict)
    alpha_max: float = ALPHA_MAX
    idle_takeover: bool = True
    idle_threshold: float = IDLE_THRESHOLD
    takeover_needs_input: bool = False
    auto_return: bool = True
    teleop_auto_return: bool = False
    perception_rate_hz: float = 2.0
    grasp_placement_lift_m: float | None = None
    placement_release_radius_m: float = 0.05
    sensing_exit_m: float = 0.03
    sensing_radius_m: float | None = None

    def __post_init__(self) -> None:
        def positive(name: str) -> None:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"AssistanceConfig.{name} must be a positive number, got {value!r}")

        for name in ("speed_m_s", "perception_rate_hz", "placement_release_radius_m"):
            positive(name)
        low, high = self.confidence_clip
        if not low < high:
            raise ValueError(f"AssistanceConfig.confidence_clip must be (low, high) with low < high, got {low, high}")
        if self.sensing_radius_m is not None:
            positive("sensing_radius_m")
        if self.stop_radius_m < 0 or self.sensing_exit_m < 0:
            raise ValueError("AssistanceConfig.stop_radius_m and sensing_exit_m must not be negative")
        # Fails here, at construction, on an unknown function or parameter rather than on the first tick.
        make_alpha_function(self.alpha_function, self.alpha_max, **dict(self.alpha_params))


@dataclass(frozen=True, eq=False)
class AssistanceInput:
    """One tick's input to a policy.

    time: seconds on the world's clock. ee_position: (3,) metres, base frame. gripper_closed: the world's
    gripper state. homing: the world is moving the arm to its sensing pose. human: this tick's
    ``HumanCommand``. frame: a camera frame when the trial loop rendered one this tick (VOSA uses it).
    """

    time: float
    ee_position: np.ndarray
    gripper_closed: bool
    homing: bool
    human: HumanCommand
    frame: RGBDFrame | None = None


@dataclass(frozen=True, eq=False)
class Diagnostics:
    """What the assistance did this tick (logged in the trajectory, shown live).

    phase: the phase's name ("object_sensing", "grasping", "placing", "active_sensing", "done"). alpha: the
    robot's share. predicted_index: row of the predicted goal in ``goals`` (None without goals).
    predicted_goal: (3,) metres or None. goals: (K, 3) metres, this tick's goals. confidences: (K,) c(g).
    u_h: (3,) the human's direction this tick. u_r: (3,) the robot's direction. u: (3,) the blended
    direction after the norm cap (velocity = u x speed). intents_changed: VOSA's perceived set changed this
    tick. intent_set: VOSA's latest perceived set (None for teleop/sag or before the first frame). note: a
    short remark ("homing", "intents frozen: ...", "idle takeover"). confidence: c of the predicted goal.
    u_h_memory: (3,) the last non-zero human direction, eq. 2's u_h. goal_kind: "objects", "placements" or
    "none". takeover: the idle-takeover rule set alpha. placement_used: one flag per placement intent.
    """

    phase: str
    alpha: float
    predicted_index: int | None
    predicted_goal: np.ndarray | None
    goals: np.ndarray
    confidences: np.ndarray
    u_h: np.ndarray
    u_r: np.ndarray
    u: np.ndarray
    intents_changed: bool = False
    intent_set: IntentSet | None = None
    note: str = ""
    confidence: float = 0.0
    u_h_memory: np.ndarray = field(default_factory=lambda: np.zeros(3))
    goal_kind: str = "none"
    takeover: bool = False
    placement_used: tuple[bool, ...] = ()


@dataclass(frozen=True, eq=False)
class AssistanceOutput:
    """One tick's command: velocity (3,) m/s in the base frame (norm <= speed), the gripper action (the
    human's), go_home (ask the world for the sensing pose), and the diagnostics."""

    velocity: np.ndarray
    gripper: GripperAction
    go_home: bool
    diagnostics: Diagnostics


def _as_goals(value: np.ndarray | None, name: str) -> np.ndarray:
    if value is None:
        return _NO_GOALS
    goals = np.asarray(value, dtype=float)
    if goals.size == 0:
        return _NO_GOALS
    if goals.ndim != 2 or goals.shape[1] != 3 or not np.all(np.isfinite(goals)):
        raise ValueError(f"{name} must be a finite (K, 3) array of positions in metres, got shape {goals.shape}")
    return goals


class AssistancePolicy:
    """One treatment's policy; build it with ``make_policy``. Keeps, between ticks, only the phase state, the
    last non-zero human direction and (VOSA) the last perceived intent set; ``reset()`` clears them."""

    treatment: str = ""
    needs_frames: bool = False
    assisted: bool = True

    def __init__(self, config: AssistanceConfig, placement_intents: np.ndarray | None, has_placing: bool) -> None:
        self.config = config
        placements = _as_goals(placement_intents, "placement_intents")
        self.placement_intents = placements
        auto_return = config.auto_return if self.assisted else config.teleop_auto_return
        self.phase_config = PhaseConfig(
            placement_intents=tuple((float(p[0]), float(p[1]), float(p[2])) for p in placements),
            has_placing=has_placing,
            auto_return=auto_return,
            placement_release_radius_m=config.placement_release_radius_m,
            grasp_placement_lift_m=config.grasp_placement_lift_m,
            sensing_exit_m=config.sensing_exit_m,
        )
        self._alpha = make_alpha_function(config.alpha_function, config.alpha_max, **dict(config.alpha_params))
        # The last placement goals built (_placement_goals): the phase's (used flags, height) and the goals.
        self._placements: tuple[tuple[tuple[bool, ...], float | None], np.ndarray] | None = None
        self.reset()

    def reset(self) -> None:
        """Start a new attempt: OBJECT_SENSING, no remembered input, no placement intent used."""
        self._phase: PhaseState = initial_state(self.phase_config)
        self._u_h_memory = np.zeros(3)

    def wants_frame(self, time: float, ee_position: np.ndarray | None = None) -> bool:
        """Whether a camera frame at ``time`` (seconds), taken with the end effector at ``ee_position`` (metres,
        when known), would be used; False for treatments without vision."""
        return False

    def _object_goals(self, inp: AssistanceInput) -> tuple[np.ndarray, IntentSet | None, bool, str]:
        """This tick's object goals (K, 3), the intent set behind them, whether it changed, and a note."""
        return _NO_GOALS, None, False, ""

    def step(self, inp: AssistanceInput) -> AssistanceOutput:
        """One control tick: phases, goals, prediction, arbitration. See the module docstring."""
        cfg = self.config
        human = inp.human
        u_h = np.asarray(human.direction, dtype=float)
        active = bool(u_h[0] or u_h[1] or u_h[2])
        ee = np.asarray(inp.ee_position, dtype=float)
        x, y, z = ee.tolist()  # the same floats as float(ee[i]), at a third of the cost
        self._phase = phase = transition(
            self._phase,
            PhaseObservation((x, y, z), bool(inp.gripper_closed), bool(inp.homing), active, bool(human.home)),
            self.phase_config,
        )
        if phase.gripper_changed:
            # The authors reset the remembered direction at every open/close: a new target begins.
            self._u_h_memory = np.zeros(3)
        if active:
            self._u_h_memory = u_h.copy()

        notes: list[str] = []
        if phase.phase in _OBJECT_PHASES:
            goals, intent_set, changed, note = self._object_goals(inp)
        else:
            # Frames that come while the goals are not objects (placing, homing) are not perceived.
            goals, intent_set, changed, note = _NO_GOALS, self._latest_intents(), False, ""
        if note:
            notes.append(note)
        goal_kind = "objects" if phase.phase in _OBJECT_PHASES and self.assisted else "none"
        if phase.phase is Phase.PLACING and self.assisted:
            goals = self._placement_goals(phase)
            goal_kind = "placements"
        if not self.assisted:
            goals = _NO_GOALS

        zero = np.zeros(3)
        if inp.homing or phase.request_home:
            notes.append("homing")
            diagnostics = Diagnostics(
                phase.phase.value, 0.0, None, None, _NO_GOALS, _NO_VALUES, u_h, zero, zero, changed, intent_set,
                "; ".join(notes), 0.0, self._u_h_memory, "none", False, phase.placement_used,
            )  # fmt: skip
            return AssistanceOutput(zero, human.gripper, phase.request_home, diagnostics)

        if not self.assisted:
            u = cap_norm(u_h)
            diagnostics = Diagnostics(
                phase.phase.value, 0.0, None, None, _NO_GOALS, _NO_VALUES, u_h, zero, u, changed, intent_set,
                "; ".join(notes), 0.0, self._u_h_memory, "none", False, phase.placement_used,
            )  # fmt: skip
            return AssistanceOutput(u * cfg.speed_m_s, human.gripper, False, diagnostics)

        pred = predict(goals, ee, self._u_h_memory, cfg.w1, cfg.w2, cfg.confidence_clip, cfg.stop_radius_m)
        has_goal = pred.index is not None
        threshold = cfg.idle_threshold
        if cfg.takeover_needs_input and not self._u_h_memory.any():
            threshold = math.inf  # nothing to hand over yet: an idle stick keeps the arm still
        b = blend(
            u_h, pred.u_r, pred.confidence if has_goal else None, self._alpha, cfg.idle_takeover, threshold,
            cfg.speed_m_s,
        )  # fmt: skip
        if b.takeover:
            notes.append("idle takeover")
        if not has_goal:
            notes.append("no goals")
        diagnostics = Diagnostics(
            phase.phase.value, b.alpha, pred.index, pred.goal, goals, pred.confidences, u_h, pred.u_r, b.u, changed,
            intent_set, "; ".join(notes), pred.confidence, self._u_h_memory, goal_kind, b.takeover,
            phase.placement_used,
        )  # fmt: skip
        return AssistanceOutput(b.velocity, human.gripper, False, diagnostics)

    def _placement_goals(self, phase: PhaseState) -> np.ndarray:
        """``placement_goals``' (P', 3) goals for ``phase``, read-only, built again only when a placement intent
        was used up or the grasp-height rule moved them (every placing tick asks)."""
        key = (phase.placement_used, phase.placement_height)
        if self._placements is None or self._placements[0] != key:
            goals, _ = placement_goals(phase, self.phase_config)
            goals.setflags(write=False)
            self._placements = (key, goals)
        return self._placements[1]

    def _latest_intents(self) -> IntentSet | None:
        return None


class TeleopPolicy(AssistancePolicy):
    """Direct teleoperation: u = u_h times the speed; the phase machine runs for the diagnostics and Y."""

    treatment = "teleop"
    assisted = False


class SagPolicy(AssistancePolicy):
    """Shared autonomy with known goals: the object goals are the oracle list given at construction."""

    treatment = "sag"

    def __init__(
        self, config: AssistanceConfig, oracle_goals: np.ndarray | None, placement_intents: np.ndarray | None,
        has_placing: bool,
    ) -> None:  # fmt: skip
        self.oracle_goals = _as_goals(oracle_goals, "oracle_goals")
        super().__init__(config, placement_intents, has_placing)

    def _object_goals(self, inp: AssistanceInput) -> tuple[np.ndarray, IntentSet | None, bool, str]:
        return self.oracle_goals, None, False, ""


class VosaPolicy(AssistancePolicy):
    """Vision-only shared autonomy: the object goals are the intents perceived in the camera frames."""

    treatment = "vosa"
    needs_frames = True

    def __init__(
        self, config: AssistanceConfig, placement_intents: np.ndarray | None, has_placing: bool,
        perception: Any = None, counter: Any = None,
    ) -> None:  # fmt: skip
        # Imported here so that teleop and sag (and the tree) work without the perception stack loaded.
        from vosa import perception as perception_module

        self._perceive = perception_module.perceive
        self.perception = perception_module.PerceptionConfig() if perception is None else perception
        if counter is None:
            from vosa.counting import make_counter

            counter = make_counter("geometric")
        self.counter = counter
        super().__init__(config, placement_intents, has_placing)

    def reset(self) -> None:
        super().reset()
        self._intents: IntentSet | None = None
        self._goals = _NO_GOALS
        self._last_frame_time = -math.inf

    def wants_frame(self, time: float, ee_position: np.ndarray | None = None) -> bool:
        """True while the goals are objects, the end effector (when given) is inside the sensing radius and at
        least 1 / perception_rate_hz has passed since the last frame."""
        if self._phase.phase not in _OBJECT_PHASES:
            return False
        if ee_position is not None and self._outside_sensing_radius(np.asarray(ee_position, dtype=float)):
            return False
        return time - self._last_frame_time >= 1.0 / self.config.perception_rate_hz - 1e-9

    def _outside_sensing_radius(self, ee: np.ndarray) -> float | None:
        """The distance (m) from the sensing pose when beyond ``sensing_radius_m``, else None."""
        radius, home = self.config.sensing_radius_m, self._phase.sensing_position
        if radius is None or home is None:
            return None
        d = math.dist(ee.tolist(), home)
        return d if d > radius else None

    def _latest_intents(self) -> IntentSet | None:
        return self._intents

    def _object_goals(self, inp: AssistanceInput) -> tuple[np.ndarray, IntentSet | None, bool, str]:
        changed = False
        outside = self._outside_sensing_radius(np.asarray(inp.ee_position, dtype=float))
        if outside is not None:
            note = (f"intents held: end effector {outside:.2f} m from the sensing pose "
                    f"(updates within {self.config.sensing_radius_m:g} m)")
            return self._goals, self._intents, False, note
        if inp.frame is not None:
            self._last_frame_time = inp.time
            result = self._perceive(inp.frame, self.perception, self.counter, self._intents)
            self._intents = result
            if not result.frozen:
                new_goals = result.positions
                changed = new_goals.shape != self._goals.shape or not np.array_equal(new_goals, self._goals)
                self._goals = new_goals
        note = ""
        if self._intents is not None and self._intents.frozen:
            note = f"intents frozen: {self._intents.reason}" if self._intents.reason else "intents frozen"
        return self._goals, self._intents, changed, note


def make_policy(
    treatment: str,
    config: AssistanceConfig | None = None,
    oracle_goals: np.ndarray | None = None,
    placement_intents: np.ndarray | None = None,
    has_placing: bool = True,
    perception: Any = None,
    counter: Any = None,
) -> AssistancePolicy:
    """The policy for ``treatment`` ("teleop", "sag", "vosa"); see docs/architecture.md.

    oracle_goals: (K, 3) metres, SAG's object list (ignored otherwise). placement_intents: (P, 3) metres,
    used by sag and vosa. has_placing: False for tasks that end at a grasp. perception, counter: VOSA's
    ``PerceptionConfig`` and object counter (defaults: ``PerceptionConfig()`` and the geometric counter).
    Raises ``ValueError`` on an unknown treatment or malformed goals.
    """
    config = AssistanceConfig() if config is None else config
    if treatment == "teleop":
        return TeleopPolicy(config, placement_intents, has_placing)
    if treatment == "sag":
        return SagPolicy(config, oracle_goals, placement_intents, has_placing)
    if treatment == "vosa":
        return VosaPolicy(config, placement_intents, has_placing, perception, counter)
    raise ValueError(f"unknown treatment {treatment!r}; expected one of: {', '.join(TREATMENTS)}")
