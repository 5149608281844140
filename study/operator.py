"""The simulated participant's hands: an operator model that drives the joystick like a person.

``SimulatedOperator`` is an ``InputDevice``: it produces the Xbox 360 controller's raw ``JoystickState``
(left stick axes, LT / RT triggers, B and Y buttons), so the real ``vosa.joystick`` mapping, its modes, dead
zone and gripper edges are exercised exactly as with a person. To decide what to do it watches the table:
``observe(observation, ground_truth, diagnostics)`` is called once per tick before ``read`` (``study.trial.
run_attempt`` does so for any device that has it, with ``world.ground_truth()`` and the last tick's diagnostics).

What it sees is what a person at the table sees: the true object positions (the simulator's privileged
ground truth stands for the person's eyes), the end effector and the gripper, and the arm's actual motion
(velocity estimated from successive end-effector positions). It never uses alpha or the predicted goal to
steer; ``diagnostics`` are only recorded for the questionnaire model (``study.responses``), as the stand-in
for "the robot went where I wanted", which a person judges from the motion.

Behaviour, per sub-goal of the task's plan (which object, then which placement), with the gripper held level and
pointing forward along base +x (the authors' orientation; its fingers close along y, the fingertips 2 cm beyond
the tool point):

* reach: in the x-y mode (stick up/down -> x, left/right -> y) to a line-up point in front of the object, its
  fingertips ``STANDOFF_M`` short of the nearest front face in its lane (its own, or a neighbour's standing
  beside the lane: the two decoys in deceptive grasping), level with the object in y; B to the z mode (stick
  up/down -> z; switching cost: a pause of ``switch_pause_s``) to the object's grasp height; B back to the x-y
  mode and forward along x, one axis at a time (straight on, or a sideways nudge once off its lane by its
  tolerance, a tolerance that narrows as the fingertips near the face), until the object stands between the
  pads; close (LT); a finger against the object's side instead (it sees it pushing the object): back out along
  -x and line up again. It keeps the open gripper's outer faces off anything standing beside it (a sideways
  move away, before anything else);
* carry: lift in the z mode to a carry height (the held object's bottom clear of the placement and of
  anything on the way), B to the x-y mode, move over the placement (a pedestal, or a shelf slot entered from
  the front), B to the z mode, lower until the object rests (or stops going down: contact), open (RT);
* return: wait for the robot's own return to the sensing pose (the authors' back-off, then the joint move); if
  it does not start within a moment, press Y (what a participant learns to do under Teleop; it is blind to the
  treatment, so it only reacts).

A person's limits: it acts on observations ``reaction_time_s`` old (and does nothing in the first reaction time of
an attempt) and anticipates the arm's motion in proportion to ``skill``; its stick direction carries an
autocorrelated angular error (``direction_noise_rad``); near the target it taps the stick and waits a reaction
time to look; it sometimes overshoots; its judgement of where the object is has a per-approach error shrinking
with skill. A correction it starts in one mode it finishes (to half its tolerance) before switching: a switch
costs.

Trust: with probability ``let_go_propensity`` it starts an attempt with its hands off to watch what the robot
does (the familiarisation task "let go when it is on its way" teaches it); it gives the robot ``WATCH_START_S``
to get going. While pushing, it now and then lets go to see what the robot does (a probe, at a rate that grows
with its current belief in the robot). While it has let go and the arm keeps moving toward its target (cosine of
the arm's velocity with the target direction above ``handover_cos``, lower for more trusting people), it keeps
its hands off: the robot drives alone (idle takeover under SAG / VOSA). When the arm stops, heads elsewhere or is
about to push a finger into something, it takes over again. Probes that worked raise its belief, failed ones
lower it. When the arm moves away from where it is pushing and away from its target (the robot pulling toward a
wrong goal), it fights, with what a person learns within seconds against such a robot (docs/simulated-
participants.md section 3.1): it feels the pull (the arm's motion minus its own push), its trust drops, it keeps
the stick deflected (no zero-input tick that idle takeover would hand to the robot), it counter-steers within the
current mode's axes and pushes away harder the longer it is dragged (which lowers the robot's confidence), it
leans against a lasting sideways drag, it keeps its stick from pointing at the objects it saw the robot drawn to
(unless that is the way away from something it is about to hit), and it settles for the pads anywhere across the
middle of the object's height. It counts the ticks and episodes of fighting. When the roommate moves its target
object, it re-plans the approach.

Parameters are drawn per participant (``draw_params``) from documented distributions with
``numpy.random.default_rng`` seeded by a stable hash of (pilot seed, participant code): the same code and seed
are the same person, different codes different people. Their distributions are in ``PARAMETER_DISTRIBUTIONS``
and docs/simulated-participants.md. Nothing here is fitted to the paper's results.

Units: metres, seconds, m/s, radians; positions in the robot's base frame (x forward, y left, z up).
"""

from __future__ import annotations

import enum
import hashlib
import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from study.inputs.base import N_AXES, N_BUTTONS, TRIGGER_PRESSED, TRIGGER_RELEASED, InputDevice
from study.scenes import Scene
from study.worlds.base import Observation
from study.worlds.task_judge import GroundTruth
from vosa.assistance import Diagnostics
from vosa.joystick import XBOX360_LAYOUT, ControlMode, JoystickLayout, JoystickState

# ---------------------------------------------------------------------------------------------------------
# Seeds and parameters
# ---------------------------------------------------------------------------------------------------------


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
    the robot does (what the familiarisation task "let go when it is on its way" teaches); drawn last.
    """

    reaction_time_s: float
    direction_noise_rad: float
    trust: float
    skill: float
    switch_pause_s: float
    let_go_propensity: float = 0.0

    # Derived quantities; each formula is documented in docs/simulated-participants.md.
    @property
    def tolerance_xy_m(self) -> float:
        """m: horizontal error it accepts as "around the object" / "above the placement"."""
        return 0.006 + 0.008 * (1.0 - self.skill)

    @property
    def tolerance_z_m(self) -> float:
        """m: vertical error it accepts at the grasp height and at the placement."""
        return 0.008 + 0.008 * (1.0 - self.skill)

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


# The let-go propensity's beta (mean, concentration = a + b); docs/simulated-participants.md says why these.
LET_GO_MEAN = 0.3
LET_GO_CONCENTRATION = 4.0


@dataclass(frozen=True)
class Population:
    """The distributions ``draw_params`` draws each participant's ``OperatorParams`` from.

    Lognormals are given by their median and the standard deviation of the log (reaction_*: s; noise_*: deg;
    switch_extra_*: s, the pause after B beyond the reaction time); the betas by their mean in (0, 1) and
    concentration a + b > 0 (a = mean x concentration, b = (1 - mean) x concentration). The defaults are the
    population of docs/simulated-participants.md; ``let_go_*`` is the beta of the let-go propensity (the chance
    of starting an attempt hands off, to watch the robot). A field's name is the factor name a sweep file varies
    (``population.<field>``), so a new field is a new factor.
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

    @staticmethod
    def field_range(name: str) -> tuple[float, float, bool, bool]:
        """(low, high, low_open, high_open) of a field's allowed values, from its name's suffix."""
        if name.endswith("_mean"):
            return 0.0, 1.0, True, True
        if name.endswith("_log_sd"):
            return 0.0, 5.0, False, False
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


def _beta(rng: np.random.Generator, mean: float, concentration: float) -> float:
    return float(rng.beta(mean * concentration, (1.0 - mean) * concentration))


PARAMETER_DISTRIBUTIONS: dict[str, str] = {
    "reaction_time_s": "lognormal, median 0.30 s, log-sd 0.25, clipped to [0.15, 0.80] s",
    "direction_noise_rad": "lognormal, median 10 deg, log-sd 0.35, clipped to [3, 30] deg",
    "trust": "beta(4, 2) (mean 0.67)",
    "skill": "beta(5, 3) (mean 0.63)",
    "switch_pause_s": "reaction_time_s + lognormal extra, median 0.25 s, log-sd 0.40, clipped to [0.05, 1.5] s",
    "let_go_propensity": "beta with mean LET_GO_MEAN (0.3) and concentration LET_GO_CONCENTRATION (4): beta(1.2, 2.8)",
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
    reaction = float(np.clip(pop.reaction_median_s * math.exp(pop.reaction_log_sd * rng.standard_normal()),
                             0.15, 0.80))
    noise_deg = float(np.clip(pop.noise_median_deg * math.exp(pop.noise_log_sd * rng.standard_normal()), 3.0, 30.0))
    trust = _beta(rng, pop.trust_mean, pop.trust_concentration)
    skill = _beta(rng, pop.skill_mean, pop.skill_concentration)
    extra = float(np.clip(pop.switch_extra_median_s * math.exp(pop.switch_extra_log_sd * rng.standard_normal()),
                          0.05, 1.5))
    # Drawn after every other parameter, so adding it left everyone's other parameters as they were.
    let_go = _beta(rng, pop.let_go_mean, pop.let_go_concentration)
    return OperatorParams(
        reaction_time_s=reaction,
        direction_noise_rad=math.radians(noise_deg),
        trust=trust,
        skill=skill,
        switch_pause_s=reaction + extra,
        let_go_propensity=let_go,
    )


# ---------------------------------------------------------------------------------------------------------
# The plan and what the operator sees
# ---------------------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class SubGoal:
    """One step of the task as the participant was told it.

    object_name: the object to grasp (a key of the ground truth's object positions).
    place_at: (3,) m, base frame, where the object's reference point (the ground truth's position of it)
    should be when it is released; None for a grasp-and-lift step (deceptive grasping).
    grasp_offset: (3,) m, where the tool centre point should be relative to the object's reference point
    to have the fingers around it (default: at it).
    lift_m: m, how far it lifts the object after closing (before carrying, or as the end of a
    grasp-and-lift step: the task's own lift criterion plus a margin).
    place_radius_m: m, how far from ``place_at`` (horizontally) the object may stand and still be on its
    placement (what a person sees of the pedestal or slot).
    half_width_m: m, half the object's narrower horizontal extent (what a person sees of its size): with the
    open gripper's pad gap, the room either side of it between the pads; 0 when unknown.
    half_height_m: m, half the object's height: how far the pads' centre line may be from its middle and still
    cross it (it settles for part of that while fighting the robot); 0 when unknown (its own tolerance only).
    """

    object_name: str
    place_at: np.ndarray | None = None
    grasp_offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    lift_m: float = 0.08
    place_radius_m: float = 0.03
    half_width_m: float = 0.0
    half_height_m: float = 0.0


# What the operator accepts as the world's truth: the simulator's, or a test world's name -> position (3,) m.
ObjectTruth = GroundTruth | Mapping[str, npt.ArrayLike | None]


def object_positions(ground_truth: ObjectTruth | None) -> dict[str, np.ndarray]:
    """Object name -> (3,) position, metres, base frame, from a world's privileged ground truth.

    Accepts the simulator's ``GroundTruth`` or a plain mapping name -> position (a test world's); None (a world
    without ground truth) gives none. Objects not on the table yet (a roommate's later drinks) are absent.
    """
    if ground_truth is None:
        return {}
    positions = ground_truth.positions(present_only=True) if isinstance(ground_truth, GroundTruth) else ground_truth
    return {str(name): np.asarray(pos, dtype=float).reshape(3) for name, pos in positions.items() if pos is not None}


def plan_from_scene(scene: Scene, lift_margin_m: float = 0.03) -> list[SubGoal]:
    """The sub-goals a participant is told for ``scene`` (a ``study.scenes.Scene``), in its ``targets`` order.

    Object positions are the world's ground truth, the object's centre (``PyBulletWorld.ground_truth``), so
    the grasp offset is the scene's grasp height above the object's bottom minus half its height, and an
    object is placed when its centre rests on the placement's fixture top (plus half its height) at the
    placement's x-y. A grasp-and-lift task lifts ``lift_margin_m`` beyond the success rule's lift.
    """
    rule_lift = scene.success.lift_m
    plan: list[SubGoal] = []
    for target in scene.targets:
        obj = scene.object(target.object)
        offset = np.array([0.0, 0.0, float(obj.grasp_height) - obj.height / 2.0])
        place_at = None
        lift = 0.08
        radius = 0.03
        if target.placement:
            placement = scene.placement(target.placement)
            surface = float(scene.placement_surface(placement))
            place_at = np.array([placement.position[0], placement.position[1], surface + obj.height / 2.0])
            radius = float(placement.radius)
        else:
            lift = rule_lift + lift_margin_m
        half_width = float(min(obj.size[0], obj.size[1])) / 2.0
        plan.append(SubGoal(obj.name, place_at, offset, lift, radius, half_width, obj.height / 2.0))
    return plan


@dataclass(frozen=True, eq=False)
class _Snapshot:
    """What the operator saw at one tick, and what it was doing then."""

    time: float
    ee: np.ndarray
    gripper_closed: bool
    homing: bool
    objects: dict[str, np.ndarray]
    command: np.ndarray  # (3,) base-frame direction it was pushing at that tick (zero: hands off)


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


_COUNTERS = tuple(
    k for k in AttemptExperience.__dataclass_fields__ if k not in ("duration_s", "input_integral_s", "belief_end")
)


class _Stage(enum.Enum):
    GRASP = "grasp"
    CLOSING = "closing"
    LIFT = "lift"
    OPENING_RETRY = "opening-retry"
    PLACE = "place"
    OPENING = "opening"
    RETURN = "return"
    DONE = "done"


# Fixed constants of the model (not per participant); each is documented in docs/simulated-participants.md.
PROBE_RATE_HZ = 0.5  # let-go trials per second of pushing at belief 1
BELIEF_RATE = 0.3  # how far one probe's outcome moves the belief toward 0 or 1
PROBE_SUCCESS_S = 0.8  # s the robot must carry on alone toward the target for a probe to count as a success
MOVING_FRACTION = 0.4  # the arm "moves" when faster than this fraction of the nominal speed
FIGHT_COS = math.cos(math.radians(35.0))  # the arm deviates from its push by more than this: a pull
NOISE_TIME_CONSTANT_S = 0.5  # correlation time of the angular stick error
REPLAN_DISTANCE_M = 0.03  # its target moved this much: re-plan the approach
CLEARANCE_M = 0.04  # height above an object or placement it goes up to before moving horizontally
PATH_MARGIN_M = 0.09  # objects this close (horizontally) to the path it is about to sweep must be cleared
PLACED_FRACTION = 0.8  # of a placement's radius: a released object this close is placed; farther, it redoes it
PLACED_Z_M = 0.025  # m: and at the placement's height within this (lower: it fell off)
SATISFICE_S = 30.0  # s into a sub-goal at which its tolerances have doubled
SATISFICE_MAX = 2.5  # the loosest it gets, times its own tolerances
ALIGN_M = 0.015  # m: lined up closer than this, its fingers (or the held object) may go below the target's top
RISE_DISTANCE_M = 0.04  # this far (horizontally) from the target and not above it: go up before moving over
FIGHT_MEMORY_S = 3.0  # s after a fight it keeps its hands on the stick (no let-go trials, no pause on B), at belief 1
PULL_FELT = 0.25  # felt pull (unitless, fraction of full speed) it notices as the robot steering on its own
PULL_BELIEF_DROP = 0.15  # fraction of its belief lost at the onset of each pull it has to fight
COUNTER_GAIN_MIN = 0.5  # counter-steer gain against the felt pull at skill 0 ...
COUNTER_GAIN_MAX = 1.5  # ... and at skill 1
BACKOFF_S = 2.0  # s of being dragged after which it pushes away twice as hard (backing off to regain control)
DRIFT_LIMIT = 2.5  # horizontal drift (times its x-y tolerance) in the z mode that sends it back to the x-y mode
ATTRACTOR_COS = math.cos(math.radians(30.0))  # a pull this close to an object's direction: it pulls to that object
AVOID_MIN = 0.1  # how far (cosine) its stick keeps from pointing at an object the robot was drawn to, skill 0 ...
AVOID_MAX = 0.5  # ... and skill 1
AHEAD_RADIUS_M = 0.06  # m: an object behind its path (moving away from it) is cleared only when this close
MIN_ROOM_M = 0.003  # m: the least room beside an object between the pads it judges it can work with
STANDOFF_M = 0.03  # m its fingertips stay in front of the nearest front face in its lane while it lines up
LANE_FUNNEL = 0.5  # m of sideways error it lets stand per m its fingertips still are from the object's face
FINGER_ON_FACE_M = 0.006  # m a pad overlaps an object's face before it sees a finger pushing on it, not past it
ENTRY_M = 0.003  # m: fingertips this close to (or past) the object's front face are entering it
GRASP_DEPTH_TOL_M = 0.012  # m: the tool point this close to the object's centre along x is deep enough to close
LANE_MARGIN_M = 0.02  # m beyond the open gripper's outer faces within which a neighbour stands beside its lane
LANE_SLACK_M = 0.02  # m: this far off its lane beside a neighbour, it goes back to the line-up point to correct
FINGER_THICKNESS_M = 0.012  # m: each finger's thickness outside the pads (what it sees of the gripper's width)
FIGHT_HEIGHT_FRACTION = 0.5  # of an object's half height: the height error it accepts for a grasp while fighting
NEIGHBOUR_HALF_WIDTH_M = 0.04  # m: the half width it allows for another object (it sees it, not its size)
KEEP_OFF_M = 0.008  # m: the gripper's outer face this close to something beside it: it moves away from it
DRAG_S = 0.5  # s a sideways pull must last before it leans against it (shorter: the arm lagging a turn)
WATCH_START_S = 3.0  # s it waits, hands off from the start of an attempt, for the robot to start moving
RETURN_WAIT_S = 1.0  # s after the release it waits for the robot's own return before pressing Y
STALL_S = 0.5  # s pushing down with the object not going lower: it rests on something
VELOCITY_WINDOW_S = 0.2  # s over which it judges the arm's velocity
GOAL_MATCH_M = 0.06  # the robot's predicted goal this close to its true target counts as "the right one"


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-12 else np.zeros_like(v)


class SimulatedOperator(InputDevice):
    """A simulated participant at the joystick (see the module docstring for the behaviour).

    params: the participant (``draw_params``). seed: the participant's noise stream base (any int; combine
    it with the attempt's key in ``begin_attempt``). layout: the controller layout whose stick frame it
    inverts (SDL axes, signs). speed_m_s: the arm's nominal end-effector speed it has learned to expect (the
    protocol's, 5 cm/s by default). finger_reach_m: how far the fingertips reach beyond the tool point along the
    tool axis (base +x, the held orientation; m): what it keeps in front of an object's face while it lines up.
    finger_gap_m: the open gripper's gap between the
    pads (m; 0.085 for the 2F-85-like gripper): with an object's half width, the room either side of it.

    Per attempt: ``begin_attempt(plan, key)``, then each tick ``observe(...)`` and ``read(now)``; at the end
    ``experience()``. ``open`` / ``close`` follow the InputDevice contract and keep the plan.
    """

    name = "simulated operator"

    def __init__(
        self,
        params: OperatorParams,
        seed: int,
        layout: JoystickLayout = XBOX360_LAYOUT,
        speed_m_s: float = 0.05,
        finger_reach_m: float = 0.02,
        finger_gap_m: float = 0.085,
    ) -> None:
        self.params = params
        self.finger_reach_m = float(finger_reach_m)
        self.finger_gap_m = float(finger_gap_m)
        self.seed = int(seed)
        self.layout = layout
        self.speed_m_s = float(speed_m_s)
        self._plan: list[SubGoal] = []
        self._open = False
        self.begin_attempt([], 0)

    # --- lifecycle -------------------------------------------------------------------------------------

    def begin_attempt(self, plan: Sequence[SubGoal], key: object, table_height_m: float = 0.0) -> None:
        """Start an attempt of ``plan``; ``key`` (e.g. "task/treatment/attempt") seeds this attempt's noise,
        so the same participant repeats the same attempt identically and differs between attempts.
        table_height_m: m, the table top (objects stand on it: an object's top is judged from its centre)."""
        self._plan = list(plan)
        self._table_h = float(table_height_m)
        self._rng = np.random.default_rng(stable_seed("operator-noise", self.seed, key))
        self._history: deque[_Snapshot] = deque()
        self._stage = _Stage.GRASP if self._plan else _Stage.DONE
        self._index = 0
        self._subgoal_since: float | None = None
        self._mode = ControlMode.XY  # the mapper starts every attempt in the x-y mode (JoystickMapper.reset)
        self._now = 0.0
        self._t_first: float | None = None
        self._hold_until = -math.inf  # neutral stick until then (switch pause, waiting to look)
        self._pending_release = False  # a button / trigger was pressed last read: release it now
        self._overshoot_until = -math.inf
        self._overshoot_dir = np.zeros(3)
        self._noise_angle = 0.0
        self._belief = self.params.trust
        self._released = False  # hands off the stick by choice (handing over / probing)
        self._release_time = -math.inf  # set at the first observation when it starts hands off
        # Whether it starts this attempt hands off to watch (its own stream: the noise stays as it was).
        watch = np.random.default_rng(stable_seed("operator-let-go", self.seed, key)).random()
        self._watching = bool(self._plan) and watch < self.params.let_go_propensity
        self._probe_open = False
        self._probe_good_since: float | None = None
        self._fighting = False
        self._fight_since = 0.0
        self._last_fight = -math.inf
        self._pull = np.zeros(3)  # felt pull, smoothed: the arm's motion / nominal speed minus its own push
        self._pull_time = -math.inf  # time of the snapshot the felt pull was last updated from
        # Objects it has seen the robot pull toward (this attempt), in the order it noticed them (a set would
        # iterate in a per-process hash order, and the turning below depends on the order).
        self._attractors: dict[str, None] = {}
        self._rising = False
        self._last_command = np.zeros(3)
        self._last_axes = (0.0, 0.0)  # the stick deflection of the last read (held through button presses)
        self._planned_object: np.ndarray | None = None
        self._judgement = np.zeros(3)
        self._grasp_ee_z = 0.0
        self._grasp_object_z = 0.0
        self._hold_offset = np.zeros(3)
        self._stage_since = 0.0
        self._open_time = 0.0
        self._return_seen = False
        self._last_home_press = -math.inf
        self._stall_z = math.inf
        self._stall_since = 0.0
        self._xy_stage = True
        self._lined_up = False  # in front of its object, level with it and in its lane: going forward
        self._backing = False  # a finger was against the object: backing out
        self._evading = False  # this tick it moves away from something beside the gripper
        self._squaring = False  # going forward, it is correcting a sideways error
        self._drag_since = math.inf  # since when it has felt a sideways drag (inf: not now)
        self._counts: dict[str, int] = dict.fromkeys(_COUNTERS, 0)
        self._counts["subgoals_total"] = len(self._plan)
        self._input_integral_s = 0.0
        self._new_approach()

    def open(self) -> None:
        self._open = True

    def close(self) -> None:
        self._open = False

    # --- perception --------------------------------------------------------------------------------------

    def observe(
        self, observation: Observation, ground_truth: ObjectTruth | None = None,
        diagnostics: Diagnostics | None = None
    ) -> None:
        """Record what the operator sees this tick (before ``read``).

        observation: the world's observation (end effector, gripper, homing, time). ground_truth: the world's
        true object positions (see ``object_positions``). diagnostics: the assistance policy's diagnostics for
        the last tick, or None; used only for the questionnaire's record, never to steer.
        """
        t = float(observation.time)
        if self._history and t < self._history[-1].time - 1e-9:
            # A new clock (the world was reset) without begin_attempt: start seeing afresh.
            self._history.clear()
        if self._history and abs(t - self._history[-1].time) < 1e-9:
            self._history.pop()  # the same tick shown twice: keep the newer view
        self._now = t
        if self._t_first is None:
            self._t_first = t
            if self._watching:
                self._counts["watch_starts"] += 1
                self._released, self._probe_open = True, True
                self._release_time, self._probe_good_since = t, None
        objects = object_positions(ground_truth)
        self._history.append(
            _Snapshot(
                time=t,
                ee=np.asarray(observation.ee_position, dtype=float).copy(),
                gripper_closed=bool(observation.gripper_closed),
                homing=bool(observation.homing),
                objects=objects,
                command=self._last_command.copy(),
            )
        )
        # Keep what the delay and the velocity estimate need, and no more.
        horizon = self.params.reaction_time_s + VELOCITY_WINDOW_S + 0.5
        while len(self._history) > 2 and self._history[1].time < t - horizon:
            self._history.popleft()
        if diagnostics is not None:
            self._record_diagnostics(diagnostics, objects)

    def _record_diagnostics(self, diagnostics: Diagnostics, objects: Mapping[str, np.ndarray]) -> None:
        if diagnostics.alpha <= 0.05:
            return
        self._counts["assisted_ticks"] += 1
        goal = diagnostics.predicted_goal
        target = self._true_target(objects)
        if goal is None or target is None:
            return
        point, horizontal = target
        diff = np.asarray(goal, dtype=float) - point
        if float(np.linalg.norm(diff[:2] if horizontal else diff)) < GOAL_MATCH_M:
            self._counts["goal_match_ticks"] += 1

    def _true_target(self, objects: Mapping[str, np.ndarray]) -> tuple[np.ndarray, bool] | None:
        """Where it truly wants the robot to go now, and whether only the horizontal position counts: the
        object to grasp (3-D), or the placement (horizontal: intents mark where the object sits, the tool is
        above it by the held offset)."""
        if self._index >= len(self._plan):
            return None
        goal = self._plan[self._index]
        if self._stage in (_Stage.GRASP, _Stage.CLOSING, _Stage.OPENING_RETRY):
            pos = objects.get(goal.object_name)
            return None if pos is None else (pos + goal.grasp_offset, False)
        if self._stage in (_Stage.LIFT, _Stage.PLACE) and goal.place_at is not None:
            return np.asarray(goal.place_at, dtype=float), True
        return None

    def _delayed(self) -> _Snapshot | None:
        """The newest snapshot at least ``reaction_time_s`` old (the oldest one early in the attempt)."""
        if not self._history:
            return None
        cutoff = self._now - self.params.reaction_time_s + 1e-9
        chosen = self._history[0]
        for snap in self._history:
            if snap.time <= cutoff:
                chosen = snap
            else:
                break
        return chosen

    def _snapshot_before(self, t: float) -> _Snapshot | None:
        """The newest snapshot at or before ``t`` (None if there is none)."""
        chosen = None
        for s in self._history:
            if s.time <= t + 1e-9:
                chosen = s
            else:
                break
        return chosen

    def _velocity(self, snap: _Snapshot) -> np.ndarray:
        """(3,) m/s: the arm's velocity around ``snap`` as the operator judges it (over VELOCITY_WINDOW_S)."""
        earlier = self._snapshot_before(snap.time - VELOCITY_WINDOW_S)
        if earlier is None or snap.time - earlier.time <= 1e-9:
            return np.zeros(3)
        velocity: np.ndarray = (snap.ee - earlier.ee) / (snap.time - earlier.time)
        return velocity

    # --- output -----------------------------------------------------------------------------------------

    def _state(self, stick: tuple[float, float] = (0.0, 0.0), *, lt: bool = False, rt: bool = False,
               buttons: Sequence[int] = ()) -> JoystickState:
        n_axes = max(N_AXES, self.layout.min_axes)
        n_buttons = max(N_BUTTONS, self.layout.min_buttons)
        axes = [0.0] * n_axes
        axes[self.layout.axis_stick_x] = float(np.clip(stick[0], -1.0, 1.0))
        axes[self.layout.axis_stick_y] = float(np.clip(stick[1], -1.0, 1.0))
        axes[self.layout.axis_left_trigger] = TRIGGER_PRESSED if lt else TRIGGER_RELEASED
        axes[self.layout.axis_right_trigger] = TRIGGER_PRESSED if rt else TRIGGER_RELEASED
        pressed = [False] * n_buttons
        for b in buttons:
            pressed[b] = True
        return JoystickState(axes=tuple(axes), buttons=tuple(pressed), time=self._now, connected=True)

    def _neutral(self) -> JoystickState:
        self._last_command = np.zeros(3)
        return self._state()

    def _press(self, *, lt: bool = False, rt: bool = False, button: int | None = None) -> JoystickState:
        """A momentary press: this read pressed, the next one released (so the mapper sees an edge)."""
        self._pending_release = True
        if lt and self._wary() and np.any(self._last_command):
            # Closing while the robot pulls elsewhere: the thumb stays on the stick as the finger pulls LT.
            self._counts["gripper_presses"] += 1
            self._counts["active_ticks"] += 1
            return self._state(self._last_axes, lt=True)
        self._last_command = np.zeros(3)
        if button is not None:
            if button == self.layout.button_b:
                self._counts["mode_switches"] += 1
            elif button == self.layout.button_y:
                self._counts["home_presses"] += 1
            return self._state(buttons=(button,))
        self._counts["gripper_presses"] += 1
        return self._state(lt=lt, rt=rt)

    def _stick_for(self, direction: np.ndarray, mode: ControlMode, deflection: float = 1.0) -> JoystickState:
        """The stick deflection that drives base-frame ``direction`` in ``mode``, with its angular error."""
        lay = self.layout
        if mode is ControlMode.XY:
            # stick_direction: x = x_sign * stick_y, y = y_sign * stick_x
            sx, sy = direction[1] * lay.y_sign, direction[0] * lay.x_sign
        else:
            sx, sy = 0.0, direction[2] * lay.z_sign
        vec = np.array([sx, sy])
        norm = float(np.linalg.norm(vec))
        if norm < 1e-9:
            return self._neutral()
        vec /= norm
        c, s = math.cos(self._noise_angle), math.sin(self._noise_angle)
        vec = np.array([c * vec[0] - s * vec[1], s * vec[0] + c * vec[1]]) * deflection
        self._last_command = self._base_direction(vec, mode)
        self._last_axes = (float(vec[0]), float(vec[1]))
        self._counts["active_ticks"] += 1
        return self._state(self._last_axes)

    def _base_direction(self, stick: np.ndarray, mode: ControlMode) -> np.ndarray:
        """The base-frame unit direction the layout makes of ``stick`` (its own expectation of the motion)."""
        lay = self.layout
        if mode is ControlMode.XY:
            v = np.array([lay.x_sign * stick[1], lay.y_sign * stick[0], 0.0])
        else:
            v = np.array([0.0, 0.0, lay.z_sign * stick[1]])
        return _unit(v)

    # --- decisions ---------------------------------------------------------------------------------------

    def _new_approach(self) -> None:
        """A fresh judgement of where the target is (its perception error for this approach)."""
        self._judgement = self._rng.normal(0.0, self.params.judgement_sd_m, 3)

    def _advance_noise(self, dt: float) -> None:
        rho = math.exp(-max(dt, 1e-3) / NOISE_TIME_CONSTANT_S)
        sd = self.params.direction_noise_rad
        self._noise_angle = rho * self._noise_angle + math.sqrt(1.0 - rho * rho) * sd * float(
            self._rng.standard_normal()
        )

    def read(self, now: float | None = None) -> JoystickState:
        """This tick's controller state, decided on observations ``reaction_time_s`` old."""
        if now is not None:
            self._now = float(now)
        dt = 0.1
        if len(self._history) >= 2:
            dt = max(1e-3, self._history[-1].time - self._history[-2].time)
        self._counts["ticks"] += 1
        self._advance_noise(dt)
        state = self._decide()
        if np.any(self._last_command):
            self._input_integral_s += dt
        return state

    def _decide(self) -> JoystickState:
        self._evading = False
        if self._pending_release:
            self._pending_release = False
            if self._wary() and np.any(self._last_command):
                # Fighting, it releases the button but not the stick: a zero-input tick would hand the robot
                # control (idle takeover).
                self._counts["active_ticks"] += 1
                return self._state(self._last_axes)
            return self._neutral()
        snap = self._delayed()
        if snap is None or self._stage is _Stage.DONE:
            return self._neutral()
        if self._t_first is not None and self._now - self._t_first < self.params.reaction_time_s:
            return self._neutral()  # the attempt has just started: it has not taken in the scene yet
        if self._now < self._hold_until:
            return self._neutral()
        if self._now < self._overshoot_until and np.any(self._overshoot_dir):
            return self._stick_for(self._overshoot_dir, self._mode)
        goal = self._plan[self._index]
        handler = {
            _Stage.GRASP: self._grasp,
            _Stage.CLOSING: self._closing,
            _Stage.LIFT: self._lift,
            _Stage.OPENING_RETRY: self._opening_retry,
            _Stage.PLACE: self._place,
            _Stage.OPENING: self._opening,
            _Stage.RETURN: self._return,
        }[self._stage]
        return handler(goal, snap)

    def _set_stage(self, stage: _Stage) -> None:
        self._stage = stage
        self._stage_since = self._now
        self._released = False
        self._watching = False
        self._probe_open = False
        self._fighting = False
        self._xy_stage = True
        self._lined_up = False
        self._backing = False
        self._stall_z = math.inf
        self._new_approach()

    def _perceived_ee(self, snap: _Snapshot) -> np.ndarray:
        """Where it believes the end effector is now: the delayed view, extrapolated by its anticipation."""
        v = self._velocity(snap)
        return snap.ee + v * (self._now - snap.time) * self.params.anticipation

    def _check_replan(self, pos: np.ndarray) -> None:
        if self._planned_object is None:
            self._planned_object = pos.copy()
            return
        if float(np.linalg.norm(pos - self._planned_object)) > REPLAN_DISTANCE_M:
            self._counts["replans"] += 1
            self._planned_object = pos.copy()
            self._released = False
            self._probe_open = False
            self._xy_stage = True
            self._new_approach()

    def _grasp(self, goal: SubGoal, snap: _Snapshot) -> JoystickState:
        """The level grasp from the front: line up in front of the object (and of anything beside its lane) in
        the x-y mode, bring the fingers to its grasp height in the z mode, then forward in the x-y mode until
        it stands between the pads, and close. A finger against its side (not between the pads): back off."""
        pos = snap.objects.get(goal.object_name)
        if pos is None:
            return self._neutral()  # not on the table (yet): wait for the roommate
        self._check_replan(pos)
        if snap.gripper_closed:
            # Closed on nothing from an earlier try or a leftover: open before approaching.
            self._stage = _Stage.OPENING_RETRY
            self._stage_since = self._now
            return self._press(rt=True)
        target = pos + goal.grasp_offset + self._judgement
        ee = self._perceived_ee(snap)
        err = target - ee
        ex, ey, ez = float(err[0]), float(err[1]), float(err[2])
        tol_xy, tol_z = self._tolerances()
        if self._wary():
            # Fighting the robot, it settles for the pads anywhere across the middle part of the object.
            tol_z = max(tol_z, FIGHT_HEIGHT_FRACTION * goal.half_height_m)
        half = goal.half_width_m
        room = max(MIN_ROOM_M, self.finger_gap_m / 2.0 - half)  # m either side of the object between the pads
        tol_y = max(MIN_ROOM_M, min(tol_xy, room))
        face_x = float(pos[0]) - half
        tips_x = float(ee[0]) + self.finger_reach_m
        inside = tips_x > face_x - ENTRY_M and float(ee[0]) < float(pos[0]) + half
        away = self._keep_off(snap, ee, goal.object_name)
        if away is not None:
            # The gripper is about to brush against something beside it: away from it first, whatever else.
            if self._released:
                self._take_over()
            self._lined_up = False
            self._evading = True  # away from what it is about to hit, even toward an object the robot pulls to
            aside = np.array([0.0, away, 0.0])
            return self._move(aside, ControlMode.XY, KEEP_OFF_M, ee + KEEP_OFF_M * aside, snap)
        seen_ey = float(target[1] - snap.ee[1])  # what it sees now, not where it expects the tool to be
        if inside and (self._backing or abs(seen_ey) > room + FINGER_ON_FACE_M):
            # A finger is against the object, not beside it: back out until the fingertips are clear of its face.
            self._backing = tips_x > face_x - STANDOFF_M / 2.0
            if self._released:
                self._take_over()  # the robot is pushing a finger into it: stop it
            self._lined_up = False
            out = np.array([face_x - STANDOFF_M - self.finger_reach_m, ee[1], ee[2]])
            return self._move(np.array([-1.0, 0.0, 0.0]), ControlMode.XY, float(ee[0]) - out[0], out, snap)
        self._backing = False
        if inside:
            if abs(ex) < min(tol_xy, GRASP_DEPTH_TOL_M) and abs(ey) < room and abs(ez) < tol_z:
                self._stage = _Stage.CLOSING
                self._stage_since = self._now
                self._grasp_ee_z = float(snap.ee[2])
                self._grasp_object_z = float(pos[2])
                return self._press(lt=True)
            if abs(ez) >= tol_z and (self._mode is ControlMode.Z or abs(ex) < min(tol_xy, GRASP_DEPTH_TOL_M)):
                return self._move(np.array([0.0, 0.0, ez]), ControlMode.Z, abs(ez), target, snap)
            return self._forward(ex, ey, tol_y, target, snap)
        # In front of it. Lined up (y and height) it goes forward, squaring up sideways as it goes; the farther
        # its fingertips are from the face, the more sideways error it lets stand (a funnel: every sideways push
        # is one the robot can pull on, and it has the rest of the way to correct it).
        tol_lane = tol_y + LANE_FUNNEL * max(0.0, face_x - ENTRY_M - tips_x)
        if self._lined_up and (abs(ey) > max(tol_lane, room) or abs(ez) > 2.0 * tol_z):
            self._lined_up = False
        if not self._lined_up and abs(ey) < tol_lane and abs(ez) < tol_z:
            self._lined_up = True
        if self._lined_up:
            return self._forward(ex, ey, tol_lane, target, snap)
        line_x = self._line_up_x(snap, goal, pos)
        # A correction it starts beyond its tolerance it carries on to half of it (it aims at the middle); both
        # off, it finishes what the current mode does (a switch costs), unless the other drifted far.
        y_off = abs(ey) >= (0.5 * tol_y if self._mode is ControlMode.XY else tol_y)
        z_off = abs(ez) >= (0.5 * tol_z if self._mode is ControlMode.Z else tol_z)
        if y_off and (not z_off or self._mode is ControlMode.XY or abs(ey) > DRIFT_LIMIT * tol_y):
            if float(ee[0]) <= line_x + tol_xy:
                aim = np.array([line_x, target[1], ee[2]])
                d = aim - ee
                return self._move(np.array([d[0], d[1], 0.0]), ControlMode.XY, float(np.linalg.norm(d[:2])), target,
                                  snap)
            if abs(ey) > LANE_SLACK_M and line_x < face_x - STANDOFF_M - self.finger_reach_m - 1e-9:
                # Far off its lane and level with what stands beside it: back to the line-up point.
                aim = np.array([line_x, target[1], ee[2]])
                d = aim - ee
                return self._move(np.array([d[0], d[1], 0.0]), ControlMode.XY, float(np.linalg.norm(d[:2])), target,
                                  snap)
            # Past the line-up point, fingertips still in front of the face: sideways in place.
            return self._move(np.array([0.0, ey, 0.0]), ControlMode.XY, abs(ey), target, snap)
        return self._move(np.array([0.0, 0.0, ez]), ControlMode.Z, abs(ez), target, snap)

    def _forward(self, ex: float, ey: float, tol_y: float, target: np.ndarray, snap: _Snapshot) -> JoystickState:
        """In the x-y mode, one axis at a time as a person nudges a stick: straight on along x, or, once off to
        one side by its tolerance, sideways until it is within half of it (ex, ey: m, target minus tool)."""
        if abs(ey) >= (0.5 if self._squaring else 1.0) * tol_y:
            self._squaring = True
            return self._move(np.array([0.0, ey, 0.0]), ControlMode.XY, abs(ey), target, snap)
        self._squaring = False
        return self._move(np.array([ex, 0.0, 0.0]), ControlMode.XY, abs(ex), target, snap)

    def _keep_off(self, snap: _Snapshot, ee: np.ndarray, exclude: str) -> float | None:
        """The sign (+1: toward +y) of the sideways move that takes the open gripper's outer faces away from an
        object (other than ``exclude``) they are within KEEP_OFF_M of, beside it along x; None when clear.
        It sees the objects' positions and allows NEIGHBOUR_HALF_WIDTH_M for their size."""
        outer = self.finger_gap_m / 2.0 + FINGER_THICKNESS_M
        tips_x = float(ee[0]) + self.finger_reach_m
        worst, sign = KEEP_OFF_M, None
        for name, other in snap.objects.items():
            if name == exclude or not np.all(np.isfinite(other)):
                continue
            ox = float(other[0])
            beside = tips_x > ox - NEIGHBOUR_HALF_WIDTH_M and float(ee[0]) < ox + NEIGHBOUR_HALF_WIDTH_M
            below_top = float(ee[2]) < 2.0 * float(other[2]) - self._table_h
            dy = float(ee[1] - other[1])
            gap = abs(dy) - outer - NEIGHBOUR_HALF_WIDTH_M
            if beside and below_top and abs(dy) > outer and gap < worst:
                worst, sign = gap, (1.0 if dy >= 0.0 else -1.0)
        return sign

    def _line_up_x(self, snap: _Snapshot, goal: SubGoal, pos: np.ndarray) -> float:
        """m, base x: where it lines its fingertips up, STANDOFF_M in front of the nearest front face of the object
        and of anything standing beside the lane the open gripper sweeps to it (within LANE_MARGIN_M of it)."""
        lane = self.finger_gap_m / 2.0 + FINGER_THICKNESS_M + LANE_MARGIN_M
        front = float(pos[0]) - goal.half_width_m
        for name, other in snap.objects.items():
            if name == goal.object_name or not np.all(np.isfinite(other)):
                continue
            if abs(float(other[1] - pos[1])) < lane + NEIGHBOUR_HALF_WIDTH_M and float(other[0]) < float(pos[0]):
                front = min(front, float(other[0]) - NEIGHBOUR_HALF_WIDTH_M)
        return front - STANDOFF_M - self.finger_reach_m

    def _closing(self, goal: SubGoal, snap: _Snapshot) -> JoystickState:
        if snap.gripper_closed and snap.time >= self._stage_since - 1e-9:
            self._set_stage(_Stage.LIFT)
            self._grasp_ee_z = float(snap.ee[2])
            pos = snap.objects.get(goal.object_name)
            if pos is not None:
                self._grasp_object_z = float(pos[2])
                self._hold_offset = snap.ee - pos
            return self._neutral()
        if self._now - self._stage_since > 1.5 + self.params.reaction_time_s:
            return self._press(lt=True)  # the close did not take: press again
        return self._neutral()

    def _lift(self, goal: SubGoal, snap: _Snapshot) -> JoystickState:
        pos = snap.objects.get(goal.object_name)
        if not snap.gripper_closed:
            self._set_stage(_Stage.GRASP)  # the gripper opened (the robot's doing): start over
            return self._neutral()
        rise = float(snap.ee[2]) - self._grasp_ee_z
        if pos is not None and rise > 0.03:
            came_along = float(pos[2]) - self._grasp_object_z
            if came_along < 0.5 * rise:
                self._counts["regrasps"] += 1
                self._stage = _Stage.OPENING_RETRY
                self._stage_since = self._now
                return self._press(rt=True)
        if pos is not None:
            self._hold_offset = snap.ee - pos
        if goal.place_at is None:
            if rise >= goal.lift_m:
                self._finish_subgoal()
                return self._neutral()
            return self._move(np.array([0.0, 0.0, 1.0]), ControlMode.Z, goal.lift_m - rise,
                              snap.ee + np.array([0.0, 0.0, goal.lift_m - rise]), snap)
        place_ee = np.asarray(goal.place_at, dtype=float) + self._hold_offset
        clear = self._clear_height(snap, snap.ee, place_ee, exclude=goal.object_name, below_tool=self._below_tool())
        carry_z = max(self._grasp_ee_z + goal.lift_m, float(place_ee[2]) + CLEARANCE_M, clear)
        if float(snap.ee[2]) >= carry_z - self.params.tolerance_z_m:
            self._set_stage(_Stage.PLACE)
            return self._neutral()
        ee = self._perceived_ee(snap)
        return self._move(np.array([0.0, 0.0, 1.0]), ControlMode.Z, carry_z - ee[2], place_ee, snap)

    def _opening_retry(self, goal: SubGoal, snap: _Snapshot) -> JoystickState:
        if not snap.gripper_closed and snap.time >= self._stage_since - 1e-9:
            self._set_stage(_Stage.GRASP)
            return self._neutral()
        if self._now - self._stage_since > 1.5 + self.params.reaction_time_s:
            self._stage_since = self._now
            return self._press(rt=True)
        return self._neutral()

    def _place(self, goal: SubGoal, snap: _Snapshot) -> JoystickState:
        pos = snap.objects.get(goal.object_name)
        if not snap.gripper_closed or pos is None:
            self._set_stage(_Stage.GRASP)
            return self._neutral()
        if float(np.linalg.norm(snap.ee - pos - self._hold_offset)) > 0.05:
            # It slipped out of the hand: open and pick it up again.
            self._counts["regrasps"] += 1
            self._stage = _Stage.OPENING_RETRY
            self._stage_since = self._now
            return self._press(rt=True)
        place = np.asarray(goal.place_at, dtype=float)
        target = place + self._judgement
        ee = self._perceived_ee(snap)
        obj = ee - self._hold_offset  # where it believes the object is now
        err = target - obj
        exy, ez = float(np.linalg.norm(err[:2])), float(err[2])
        tol_xy, tol_z = self._tolerances()
        resting = self._resting(snap, pos, exy < 2.0 * tol_xy and ez < 0.03)
        if exy < tol_xy and (abs(ez) < tol_z or resting):
            self._stage = _Stage.OPENING
            self._stage_since = self._now
            return self._press(rt=True)
        self._update_xy_stage(exy, tol_xy, abs(ez) < tol_z)
        tool_target = target + self._hold_offset
        clear = self._clear_height(snap, ee, tool_target, exclude=goal.object_name, below_tool=self._below_tool())
        # The held object must not come down on the fixture's edge nor sweep into anything on the way.
        bottom_above_surface = float(ee[2] - tool_target[2])
        danger = exy > RISE_DISTANCE_M or (exy > max(ALIGN_M, tol_xy) and bottom_above_surface > -0.02)
        trigger = max(tool_target[2] + 0.01 if danger else -math.inf,
                      clear - 0.02 if exy > RISE_DISTANCE_M else -math.inf)
        up_to = max(tool_target[2] + CLEARANCE_M, clear)
        above = np.array([tool_target[0], tool_target[1], max(float(ee[2]), up_to)])
        if self._needs_rise(float(ee[2]), trigger, up_to):
            if self._released:
                self._take_over()
            return self._move(np.array([0.0, 0.0, 1.0]), ControlMode.Z, up_to - ee[2], above, snap)
        if self._xy_stage:
            return self._move(np.array([err[0], err[1], 0.0]), ControlMode.XY, exy, above, snap)
        return self._move(np.array([0.0, 0.0, ez]), ControlMode.Z, abs(ez), tool_target, snap)

    def _update_xy_stage(self, exy: float, tol_xy: float, z_done: bool) -> None:
        """Lined up above the target ends the x-y stage; once in z, a larger drift brings it back, and so does
        a small one once the height is right (it then has to line up before it can close or open).

        At the judged arrival it sometimes holds the stick a moment too long (an overshoot)."""
        if self._xy_stage:
            self._xy_stage = exy >= tol_xy
            arrived = not self._xy_stage and bool(np.any(self._last_command[:2]))
            if arrived and self._rng.random() < self.params.overshoot_probability:
                self._overshoot_dir = self._last_command.copy()
                self._overshoot_until = self._now + float(self._rng.uniform(0.1, 0.3))
        elif exy > DRIFT_LIMIT * tol_xy or (z_done and exy >= tol_xy):
            self._xy_stage = True

    def _needs_rise(self, z: float, trigger_z: float, up_to_z: float) -> bool:
        """Whether it must first go up before moving sideways (z: the tool's height, m): once below
        ``trigger_z`` (-inf: no need), until ``up_to_z`` (hysteresis)."""
        if self._rising:
            self._rising = z < up_to_z - self.params.tolerance_z_m
        else:
            self._rising = z < trigger_z
        if self._rising:
            self._xy_stage = True
        return self._rising

    def _take_over(self) -> None:
        """It had let the robot drive and now takes control back against it: a correction, counted as a fight."""
        if self._probe_open:
            self._belief -= BELIEF_RATE * self._belief
            self._probe_open = False
        self._released = False
        self._watching = False
        self._counts["fight_episodes"] += 1
        self._counts["fight_ticks"] += 1
        self._fighting = True
        self._fight_since = self._now
        self._last_fight = self._now

    def _below_tool(self) -> float:
        """m: how far the held object's bottom hangs below the tool (it stood on the table when grasped)."""
        half_height = max(0.0, self._grasp_object_z - self._table_h)
        return float(self._hold_offset[2]) + half_height

    def _clear_height(self, snap: _Snapshot, start: np.ndarray, end: np.ndarray, exclude: str,
                      below_tool: float) -> float:
        """m: the tool height at which what hangs ``below_tool`` under it passes CLEARANCE_M above every
        object (other than ``exclude``) near the straight horizontal path from ``start`` to ``end``.
        An upright object's top is judged from its centre: twice its height above the table."""
        a, b = np.asarray(start, dtype=float)[:2], np.asarray(end, dtype=float)[:2]
        ab = b - a
        length2 = float(ab @ ab)
        best = -math.inf
        for name, pos in snap.objects.items():
            if name == exclude or not np.all(np.isfinite(pos)):
                continue
            raw = 0.0 if length2 < 1e-12 else float((pos[:2] - a) @ ab / length2)
            t = min(max(raw, 0.0), 1.0)
            gap = float(np.linalg.norm(pos[:2] - (a + t * ab)))
            # Moving away from something behind it sweeps nothing into it, unless it is right beside it.
            if raw <= 0.0 and length2 >= 1e-12 and gap >= AHEAD_RADIUS_M:
                continue
            if gap < PATH_MARGIN_M:
                top = 2.0 * float(pos[2]) - self._table_h
                best = max(best, top + CLEARANCE_M + below_tool)
        return best

    def _resting(self, snap: _Snapshot, pos: np.ndarray, near: bool) -> bool:
        """True once the held object has stopped going down for STALL_S while it pushed down near the target."""
        if not near or self._mode is not ControlMode.Z:
            self._stall_z, self._stall_since = math.inf, self._now
            return False
        z = float(pos[2])
        if z < self._stall_z - 0.003:
            self._stall_z, self._stall_since = z, self._now
            return False
        return self._now - self._stall_since > STALL_S + self.params.reaction_time_s

    def _opening(self, goal: SubGoal, snap: _Snapshot) -> JoystickState:
        if not snap.gripper_closed and snap.time >= self._stage_since - 1e-9:
            self._set_stage(_Stage.RETURN)
            self._open_time = self._now
            self._return_seen = False
            return self._neutral()
        if self._now - self._stage_since > 1.5 + self.params.reaction_time_s:
            self._stage_since = self._now
            return self._press(rt=True)
        return self._neutral()

    def _return(self, goal: SubGoal, snap: _Snapshot) -> JoystickState:
        if snap.homing and snap.time >= self._open_time - 1e-9:
            self._return_seen = True
            return self._neutral()
        if self._return_seen:
            pos = snap.objects.get(goal.object_name)
            if goal.place_at is not None and pos is not None and not self._placed(goal, pos):
                # Back at the sensing pose it sees the object did not end up where it should: do it again.
                self._counts["regrasps"] += 1
                self._set_stage(_Stage.GRASP)
                return self._neutral()
            self._finish_subgoal()
            return self._neutral()
        waited = self._now - max(self._open_time, self._last_home_press)
        if waited > RETURN_WAIT_S + self.params.reaction_time_s:
            self._last_home_press = self._now
            return self._press(button=self.layout.button_y)
        return self._neutral()

    def _placed(self, goal: SubGoal, pos: np.ndarray) -> bool:
        """Whether the released object rests where it wanted it: within PLACED_FRACTION of the placement's
        radius horizontally (a margin: it judges by eye) and at its height (within PLACED_Z_M; a fallen
        object is lower)."""
        place = np.asarray(goal.place_at, dtype=float)
        near = float(np.linalg.norm(pos[:2] - place[:2])) <= PLACED_FRACTION * goal.place_radius_m
        return bool(near and abs(pos[2] - place[2]) <= PLACED_Z_M)

    def _tolerances(self) -> tuple[float, float]:
        """m: the x-y and z errors it accepts now. The longer a sub-goal drags on, the less exacting it gets
        (satisficing): x (1 + elapsed / SATISFICE_S), at most SATISFICE_MAX times its own tolerances."""
        if self._subgoal_since is None:
            self._subgoal_since = self._now
        factor = min(SATISFICE_MAX, 1.0 + (self._now - self._subgoal_since) / SATISFICE_S)
        return self.params.tolerance_xy_m * factor, self.params.tolerance_z_m * factor

    def _finish_subgoal(self) -> None:
        self._counts["subgoals_done"] += 1
        self._index += 1
        self._subgoal_since = None
        self._planned_object = None
        if self._index >= len(self._plan):
            self._set_stage(_Stage.DONE)
        else:
            self._set_stage(_Stage.GRASP)

    def _wary(self) -> bool:
        """Whether it fought the robot recently: FIGHT_MEMORY_S x (2 - belief), longer the less it trusts it."""
        return self._now - self._last_fight < FIGHT_MEMORY_S * (2.0 - self._belief)

    def _felt_pull(self, snap: _Snapshot, v: np.ndarray) -> np.ndarray:
        """(3,) unitless: the pull it feels, the arm's motion (as a fraction of the nominal speed) minus what
        its own stick asked for, smoothed over its reaction time.

        Its push is the direction it gave at the observed tick or the one before (the arm lags a change of
        direction by a tick), whichever explains the motion better; hands off, all the motion is the robot's.
        """
        if snap.time <= self._pull_time + 1e-9:
            return self._pull
        u = v / self.speed_m_s
        residual = u - snap.command
        earlier = self._snapshot_before(snap.time - VELOCITY_WINDOW_S)
        if earlier is not None:
            other = u - earlier.command
            if float(other @ other) < float(residual @ residual):
                residual = other
        dt = snap.time - self._pull_time if math.isfinite(self._pull_time) else 0.1
        rho = math.exp(-max(dt, 1e-3) / max(self.params.reaction_time_s, 0.05))
        self._pull = rho * self._pull + (1.0 - rho) * residual
        self._pull_time = snap.time
        return self._pull

    def _counter_steer(self, want: np.ndarray, pull: np.ndarray, mode: ControlMode) -> np.ndarray:
        """The stick direction (base frame, in ``mode``'s axes) that makes the arm's motion head along ``want``
        despite the felt ``pull``: want - k pull, k growing with skill and, to back off, with how long it has
        been dragged (pushing away from where the robot pulls also lowers the robot's confidence, eq. 2)."""
        mask = np.array([1.0, 1.0, 0.0]) if mode is ControlMode.XY else np.array([0.0, 0.0, 1.0])
        k = COUNTER_GAIN_MIN + (COUNTER_GAIN_MAX - COUNTER_GAIN_MIN) * self.params.skill
        dragged = self._now - self._fight_since if self._fighting else 0.0
        k *= 1.0 + min(1.0, dragged / BACKOFF_S)
        against = _unit((want - k * pull) * mask)
        return self._avoid_attractors(against if np.any(against) else want, mode)

    def _note_attractor(self, snap: _Snapshot, pull: np.ndarray) -> None:
        """Which object the robot pulls toward: the one (other than its own target) whose direction from the
        tool lies within ATTRACTOR_COS of the felt pull. A person sees the arm veer toward that object."""
        n = float(np.linalg.norm(pull))
        if n < PULL_FELT or self._index >= len(self._plan):
            return
        own = self._plan[self._index].object_name
        best, best_cos = None, ATTRACTOR_COS
        for name, pos in snap.objects.items():
            if name == own or name in self._attractors:
                continue
            cos = float(_unit(pos - snap.ee) @ pull) / n
            if cos > best_cos:
                best, best_cos = name, cos
        if best is not None:
            self._attractors[best] = None

    def _avoid_attractors(self, stick: np.ndarray, mode: ControlMode) -> np.ndarray:
        """Its stick direction turned so that it does not point toward any object it has seen the robot drawn
        to (pushing toward one raises the robot's confidence in it, eq. 2): the component along each such
        object's direction (within the mode's axes) is kept at or below -avoid, avoid growing with skill.
        Two passes over the (few) objects; when the objects surround it, the last direction stands."""
        if not self._attractors or not self._history or self._evading:
            return stick
        snap = self._history[-1]
        mask = np.array([1.0, 1.0, 0.0]) if mode is ControlMode.XY else np.array([0.0, 0.0, 1.0])
        avoid = AVOID_MIN + (AVOID_MAX - AVOID_MIN) * self.params.skill
        out = stick
        for _ in range(2):
            for name in self._attractors:
                pos = snap.objects.get(name)
                if pos is None:
                    continue
                a = _unit((pos - snap.ee) * mask)
                excess = float(out @ a) + avoid
                if np.any(a) and excess > 0.0:
                    turned = _unit(out - excess * a)
                    if np.any(turned):
                        out = turned
        # Never turned so far that it pushes away from where it has to go.
        return out if float(out @ stick) > 0.0 or not np.any(stick) else stick

    def _move(self, direction: np.ndarray, mode: ControlMode, remaining_m: float, target: np.ndarray,
              snap: _Snapshot) -> JoystickState:
        """Drive ``direction`` (base frame) in ``mode``, switching mode first if needed, under its trust
        in the robot: hands off while the arm heads to ``target`` by itself, counter-steer when it is pulled away.
        remaining_m: how far it believes it still has to go along ``direction``.
        """
        wary = self._wary()
        if mode is not self._mode:
            self._mode = mode
            self._released = False
            self._probe_open = False
            if wary:
                # Having just fought the robot, it keeps the stick deflected through the switch (letting go
                # would hand the robot control): B and the stick in the new mode together, no pause.
                state = self._stick_for(self._counter_steer(_unit(direction), self._pull, mode), mode)
                self._pending_release = True
                self._counts["mode_switches"] += 1
                buttons = list(state.buttons)
                buttons[self.layout.button_b] = True
                return JoystickState(axes=state.axes, buttons=tuple(buttons), time=state.time)
            self._hold_until = self._now + self.params.switch_pause_s
            return self._press(button=self.layout.button_b)
        want = _unit(direction)
        v = self._velocity(snap)
        speed = float(np.linalg.norm(v))
        to_target = _unit(target - snap.ee)
        moving = speed > MOVING_FRACTION * self.speed_m_s
        heading_cos = float(v @ to_target) / speed if moving else -1.0
        pull = self._felt_pull(snap, v)
        if self._wary():
            self._note_attractor(snap, pull)
        if self._released:
            return self._while_released(moving, heading_cos, want, mode, remaining_m)
        pulled = False
        if moving and np.any(snap.command):
            # The arm goes elsewhere than it pushed (then, or just before: the arm lags a change of direction),
            # and not toward its target: the robot pulls.
            # What it pushed over the window the velocity is judged on (and the tick before it): a motion that
            # blends a turn of its own stick is not a pull.
            recent = [h.command for h in self._history
                      if snap.time - VELOCITY_WINDOW_S - 0.1 - 1e-9 <= h.time <= snap.time + 1e-9]
            pushed = [snap.command, *recent, _unit(np.sum(recent, axis=0)) if recent else snap.command]
            off = all(float(v @ c) / speed < FIGHT_COS for c in pushed if np.any(c))
            pulled = off and heading_cos < self.params.handover_cos
        if pulled:
            self._counts["fight_ticks"] += 1
            if not self._fighting:
                self._counts["fight_episodes"] += 1
                self._fight_since = self._now
                self._belief -= PULL_BELIEF_DROP * self._belief  # trust drops after a pull
            self._fighting = True
            self._last_fight = self._now
            return self._stick_for(self._counter_steer(want, pull, mode), mode)
        self._fighting = False
        if wary and float(np.linalg.norm(pull)) > PULL_FELT and float(pull @ to_target) < 0.0:
            # The arm goes where it pushes, but only because it keeps leaning against the pull it still feels.
            return self._stick_for(self._counter_steer(want, pull, mode), mode)
        mask = np.array([1.0, 1.0, 0.0]) if mode is ControlMode.XY else np.array([0.0, 0.0, 1.0])
        sideways = (pull - float(pull @ want) * want) * mask
        if float(np.linalg.norm(sideways)) <= PULL_FELT:
            self._drag_since = math.inf
        elif not math.isfinite(self._drag_since):
            self._drag_since = self._now
        elif self._now - self._drag_since >= DRAG_S:
            # Dragged sideways off its line for a while (the robot's pull, not the arm catching up with a turn
            # of the stick): it leans against the drag.
            return self._stick_for(self._counter_steer(want, sideways, mode), mode)
        dt = max(1e-3, self._history[-1].time - self._history[-2].time) if len(self._history) >= 2 else 0.1
        settled = self._now - self._stage_since > self.params.reaction_time_s and not wary
        if settled and self._rng.random() < 1.0 - math.exp(-PROBE_RATE_HZ * self._belief * dt):
            self._counts["probes"] += 1
            self._released, self._probe_open = True, True
            self._release_time, self._probe_good_since = self._now, None
            return self._neutral()
        return self._approach(want, mode, remaining_m)

    def _while_released(self, moving: bool, heading_cos: float, want: np.ndarray, mode: ControlMode,
                        remaining_m: float) -> JoystickState:
        # Until the delayed view shows the time since letting go, it cannot judge the robot alone yet.
        if self._now - self._release_time < self.params.reaction_time_s + VELOCITY_WINDOW_S:
            return self._neutral()
        if self._watching and not moving and self._now - self._release_time < WATCH_START_S:
            return self._neutral()  # hands off from the start: it gives the robot a moment to get going
        self._watching = False
        if moving and heading_cos >= self.params.handover_cos:
            self._counts["handover_ticks"] += 1
            if self._probe_open:
                if self._probe_good_since is None:
                    self._probe_good_since = self._now
                elif self._now - self._probe_good_since >= PROBE_SUCCESS_S:
                    self._counts["probe_successes"] += 1
                    self._belief += BELIEF_RATE * (1.0 - self._belief)
                    self._probe_open = False
            return self._neutral()
        if self._probe_open:
            self._belief -= BELIEF_RATE * self._belief
            self._probe_open = False
        self._released = False
        if moving:
            # The robot drove off the wrong way while it trusted it: that is a fight too.
            self._counts["fight_ticks"] += 1
            self._counts["fight_episodes"] += 1
            self._fighting = True
            self._fight_since = self._now
            self._last_fight = self._now
        return self._approach(want, mode, remaining_m)

    def _approach(self, want: np.ndarray, mode: ControlMode, remaining_m: float) -> JoystickState:
        """Push toward the target; near it, tap the stick and look."""
        reach_per_delay = self.speed_m_s * self.params.reaction_time_s
        wary = self._wary()
        if remaining_m < reach_per_delay and not wary:
            # Fine positioning: one tap, then a reaction time's look at where it went (not while the robot pulls:
            # a hand off the stick would give it control).
            self._hold_until = self._now + self.params.reaction_time_s
        return self._stick_for(self._avoid_attractors(want, mode), mode)

    # --- results -----------------------------------------------------------------------------------------

    @property
    def finished(self) -> bool:
        """True once every sub-goal of the plan is done."""
        return self._stage is _Stage.DONE

    def experience(self) -> AttemptExperience:
        """The attempt so far as the operator lived it (the questionnaire model's input)."""
        duration = 0.0 if self._t_first is None else max(0.0, self._now - self._t_first)
        return AttemptExperience(duration_s=duration, input_integral_s=self._input_integral_s,
                                 belief_end=self._belief, **self._counts)
