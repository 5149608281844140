"""The simulated participant's hands: an operator that drives the joystick like a person.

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

It composes the parts of the package, each the one place for its question:

* who it is: ``study.simulated.population`` (``OperatorParams``, drawn from a ``Population``);
* what it was told: ``study.simulated.plan`` (the sub-goals);
* what it sees: ``study.simulated.view`` (the delayed view, acting on observations ``reaction_time_s`` old);
* its hand on the controller: ``study.simulated.stick``;
* when it lets the robot drive and how it fights it: ``study.simulated.trust``;
* where it is in the plan and how it moves on: ``study.simulated.stages``, with the stages' behaviour in
  ``study.simulated.grasp`` (GRASP, CLOSING, OPENING_RETRY) and ``study.simulated.carry`` (LIFT, PLACE,
  OPENING, RETURN);
* what it does when something goes wrong: ``study.simulated.recovery``;
* what the attempt felt like: ``study.simulated.experience``.

The gripper is held level and points forward along base +x (the authors' orientation; its fingers close along y);
its geometry is the world's, given to the operator. Behaviour and constants: docs/simulated-participants.md.

Units: metres, seconds, m/s, radians; positions in the robot's base frame (x forward, y left, z up).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np

from study.inputs.base import InputDevice
from study.simulated import carry, grasp
from study.simulated.experience import AttemptExperience, Experience
from study.simulated.plan import ObjectTruth, SubGoal, object_positions
from study.simulated.population import OperatorParams, stable_seed
from study.simulated.stages import Hold, Motion, Progress, Stage
from study.simulated.stick import Stick
from study.simulated.trust import Trust
from study.simulated.view import Clock, DelayedView, Snapshot
from study.worlds.base import Observation
from study.worlds.gripper import GripperGeometry
from vosa.arrays import any_nonzero
from vosa.assistance import Diagnostics
from vosa.joystick import XBOX360_LAYOUT, ControlMode, JoystickLayout, JoystickState

Handler = Callable[["SimulatedOperator", SubGoal, Snapshot], JoystickState]

# What it does in each stage (a new stage: its member of Stage, its handler here).
HANDLERS: dict[Stage, Handler] = {
    Stage.GRASP: grasp.grasp,
    Stage.CLOSING: grasp.closing,
    Stage.LIFT: carry.lift,
    Stage.OPENING_RETRY: grasp.opening_retry,
    Stage.PLACE: carry.place,
    Stage.OPENING: carry.opening,
    Stage.RETURN: carry.return_home,
}


class SimulatedOperator(InputDevice):
    """A simulated participant at the joystick (see the module docstring for the behaviour).

    params: the participant (``draw_params``). seed: the participant's noise stream base (any int; combine
    it with the attempt's key in ``begin_attempt``). layout: the controller layout whose stick frame it
    inverts (SDL axes, signs). speed_m_s: the arm's nominal end-effector speed it has learned to expect (the
    protocol's, 5 cm/s by default). gripper: the world's gripper (``study.worlds.gripper``; no default, so a
    new gripper cannot leave it with the old one): its open gap between the pads (with an object's half width,
    the room either side of it), its fingers' outer faces (what it keeps off its neighbours) and how far the
    fingertips reach beyond the tool point along the tool axis (base +x, the held orientation: what it keeps
    in front of an object's face while it lines up).

    Per attempt: ``begin_attempt(plan, key)``, then each tick ``observe(...)`` and ``read(now)``; at the end
    ``experience()``. ``open`` / ``close`` follow the InputDevice contract and keep the plan.
    """

    name = "simulated operator"

    def __init__(
        self,
        params: OperatorParams,
        seed: int,
        gripper: GripperGeometry,
        layout: JoystickLayout = XBOX360_LAYOUT,
        speed_m_s: float = 0.05,
    ) -> None:
        self.params = params
        self.gripper = gripper
        self.seed = int(seed)
        self.layout = layout
        self.speed_m_s = float(speed_m_s)
        self._open = False
        self.begin_attempt([], 0)

    # --- lifecycle -------------------------------------------------------------------------------------

    def begin_attempt(self, plan: Sequence[SubGoal], key: object, table_height_m: float = 0.0) -> None:
        """Start an attempt of ``plan``; ``key`` (e.g. "task/treatment/attempt") seeds this attempt's noise,
        so the same participant repeats the same attempt identically and differs between attempts.
        table_height_m: m, the table top (objects stand on it: an object's top is judged from its centre)."""
        plan = list(plan)
        self.table_h = float(table_height_m)
        self.rng = np.random.default_rng(stable_seed("operator-noise", self.seed, key))
        self.clock = Clock()
        self.view = DelayedView(self.params.reaction_time_s)
        self.record = Experience(len(plan))
        self.counts = self.record.counts
        # Its lapses draw from their own stream, made only when it has them: off, nothing changes.
        lapsing = self.params.lapse_probability > 0.0
        lapse_rng = np.random.default_rng(stable_seed("operator-lapse", self.seed, key)) if lapsing else None
        self.stick = Stick(self.layout, self.clock, self.counts, self.rng, self.params.direction_noise_rad,
                           lapse_probability=self.params.lapse_probability,
                           lapse_median_s=self.params.lapse_median_s, lapse_rng=lapse_rng)
        # Whether it starts this attempt hands off to watch (its own stream: the noise stays as it was); one who
        # keeps control never does.
        watch = np.random.default_rng(stable_seed("operator-let-go", self.seed, key)).random()
        watching = bool(plan) and watch < self.params.let_go_propensity and not self.params.keeps_control
        self.trust = Trust(self.params, self.speed_m_s, self.clock, self.view, self.stick, self.counts, self.rng,
                           watching=watching)
        self.progress = Progress(plan, Stage.GRASP if plan else Stage.DONE)
        self.motion = Motion()
        self.hold = Hold()
        self.new_approach()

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
        self.clock.now = t
        if self.clock.first is None:
            self.clock.first = t
            self.trust.start_watching(t)
        objects = object_positions(ground_truth)
        self.view.add(
            Snapshot(
                time=t,
                ee=np.asarray(observation.ee_position, dtype=float).copy(),
                gripper_closed=bool(observation.gripper_closed),
                homing=bool(observation.homing),
                objects=objects,
                command=self.stick.last_command.copy(),
            )
        )
        if diagnostics is not None:
            self.record.record_diagnostics(diagnostics, lambda: self._true_target(objects))

    def _true_target(self, objects: Mapping[str, np.ndarray]) -> tuple[np.ndarray, bool] | None:
        """Where it truly wants the robot to go now, and whether only the horizontal position counts: the
        object to grasp (3-D), or the placement (horizontal: intents mark where the object sits, the tool is
        above it by the held offset)."""
        progress = self.progress
        if progress.index >= len(progress.plan):
            return None
        goal = progress.goal
        if progress.stage in (Stage.GRASP, Stage.CLOSING, Stage.OPENING_RETRY):
            pos = objects.get(goal.object_name)
            return None if pos is None else (pos + goal.grasp_offset, False)
        if progress.stage in (Stage.LIFT, Stage.PLACE) and goal.place_at is not None:
            return np.asarray(goal.place_at, dtype=float), True
        return None

    def perceived_ee(self, snap: Snapshot) -> np.ndarray:
        """Where it believes the end effector is now: the delayed view, extrapolated by its anticipation."""
        return self.view.perceived_ee(snap, self.clock.now, self.params.anticipation)

    # --- decisions ---------------------------------------------------------------------------------------

    def read(self, now: float | None = None) -> JoystickState:
        """This tick's controller state, decided on observations ``reaction_time_s`` old."""
        if now is not None:
            self.clock.now = float(now)
        dt = self.view.tick_s()
        self.counts["ticks"] += 1
        self.stick.advance_noise(dt)
        state = self._decide()
        if any_nonzero(self.stick.last_command):
            self.record.input_integral_s += dt
        return state

    def _decide(self) -> JoystickState:
        stick, now = self.stick, self.clock.now
        self.trust.evading = False
        self.trust.passed_over = frozenset()
        if stick.pending_release:
            stick.pending_release = False
            if self.trust.wary() and any_nonzero(stick.last_command):
                # Fighting, it releases the button but not the stick: a zero-input tick would hand the robot
                # control (idle takeover).
                return stick.hold()
            return stick.neutral()
        snap = self.view.delayed(now)
        if snap is None or self.progress.stage is Stage.DONE:
            return stick.neutral()
        if self.clock.first is not None and now - self.clock.first < self.params.reaction_time_s:
            return stick.neutral()  # the attempt has just started: it has not taken in the scene yet
        if now < stick.hold_until:
            if not self._pause_broken(snap):
                return stick.neutral()
            # It sees the arm making for something else while its hand is off: it takes the stick again.
            stick.hold_until = now
        if now < stick.overshoot_until and any_nonzero(stick.overshoot_dir):
            return stick.push(stick.overshoot_dir, stick.mode)
        return HANDLERS[self.progress.stage](self, self.progress.goal, snap)

    def _pause_broken(self, snap: Snapshot) -> bool:
        """Whether, in a pause of its hand off the stick, it sees the arm drive for another object than its
        target (``Trust.pause_broken``; never while it places or returns: no object is its target then)."""
        name = self.progress.goal.object_name if self.progress.stage is Stage.GRASP else None
        pos = snap.objects.get(name) if name is not None else None
        return pos is not None and self.trust.pause_broken(snap, pos, name)

    def move(self, direction: np.ndarray, mode: ControlMode, remaining_m: float, target: np.ndarray,
             snap: Snapshot) -> JoystickState:
        """Drive ``direction`` (base frame) in ``mode`` toward ``target`` under its trust in the robot
        (``Trust.move``); remaining_m: how far it believes it still has to go along ``direction``."""
        return self.trust.move(direction, mode, remaining_m, target, snap, self.progress.since,
                               self.progress.goal.object_name)

    def new_approach(self) -> None:
        """A fresh judgement of where the target is (its perception error for this approach)."""
        self.motion.judgement = self.rng.normal(0.0, self.params.judgement_sd_m, 3)

    # --- results -----------------------------------------------------------------------------------------

    @property
    def finished(self) -> bool:
        """True once every sub-goal of the plan is done."""
        return self.progress.stage is Stage.DONE

    def experience(self) -> AttemptExperience:
        """The attempt so far as the operator lived it (the questionnaire model's input)."""
        first = self.clock.first
        duration = 0.0 if first is None else max(0.0, self.clock.now - first)
        return self.record.experience(duration, self.trust.belief)
