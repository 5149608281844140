"""Trust and fights: when the simulated participant lets the robot drive, and how it fights a robot that pulls.

``Trust.move`` is how every motion toward a target is driven, under its belief in the robot:

* hands off (a let-go probe, or from the start of the attempt: ``watching``) while the arm keeps moving toward
  its target by itself (within its hand-over cone, ``OperatorParams.handover_cos``): the robot drives alone
  (idle takeover under SAG / VOSA); when the arm stops or heads elsewhere it takes the stick back;
* pushing, it now and then lets go to see what the robot does (a probe, at ``PROBE_RATE_HZ`` x its belief);
  probes that worked raise its belief, failed ones lower it (``BELIEF_RATE``);
* when the arm moves away from where it pushes and from its target (the robot pulling toward a wrong goal), it
  fights (docs/simulated-participants.md section 3.1): it feels the pull, its trust drops, it keeps the stick
  deflected while wary, counter-steers and pushes away harder the longer it is dragged, leans against a
  lasting sideways drag, and keeps its stick from pointing at the objects it saw the robot drawn to. Taking the
  stick back from a robot it had let drive the wrong way is a fight too; every fight starts in ``start_fight``;
* getting out of trouble (section 3.2, population fields, 0: off): no progress for ``stall_patience_s``, it
  pushes through (full deflection, no tap-and-look, no let-go); hands off, the arm driving for another object
  within ``wrong_object_notice_m``, it takes the stick; taking the stick back from a robot that drove alone and
  stopped (or pushing through its stall), it first holds the stick still for ``resume_hold_s`` to see where the
  arm is (out of the loop; not after a fight, nor when the arm never moved).

Units: seconds on the world's clock; base-frame unit directions; the felt pull as a fraction of full speed.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator

import numpy as np

from study.simulated.population import OperatorParams
from study.simulated.stick import Stick, mode_axes, unit
from study.simulated.view import VELOCITY_WINDOW_S, Clock, DelayedView, Snapshot
from vosa.arrays import any_nonzero, norm
from vosa.joystick import ControlMode, JoystickState

# Fixed constants of the model (not per participant); each is documented in docs/simulated-participants.md.
PROBE_RATE_HZ = 0.5  # let-go trials per second of pushing at belief 1
BELIEF_RATE = 0.3  # how far one probe's outcome moves the belief toward 0 or 1
PROBE_SUCCESS_S = 0.8  # s the robot must carry on alone toward the target for a probe to count as a success
MOVING_FRACTION = 0.4  # the arm "moves" when faster than this fraction of the nominal speed
FIGHT_COS = math.cos(math.radians(35.0))  # the arm deviates from its push by more than this: a pull
FIGHT_MEMORY_S = 3.0  # s after a fight it keeps its hands on the stick (no let-go trials, no pause on B), at belief 1
PULL_FELT = 0.25  # felt pull (unitless, fraction of full speed) it notices as the robot steering on its own
PULL_BELIEF_DROP = 0.15  # fraction of its belief lost at the onset of each pull it has to fight
COUNTER_GAIN_MIN = 0.5  # counter-steer gain against the felt pull at skill 0 ...
COUNTER_GAIN_MAX = 1.5  # ... and at skill 1
BACKOFF_S = 2.0  # s of being dragged after which it pushes away twice as hard (backing off to regain control)
ATTRACTOR_COS = math.cos(math.radians(30.0))  # a pull this close to an object's direction: it pulls to that object
AVOID_MIN = 0.1  # how far (cosine) its stick keeps from pointing at an object the robot was drawn to, skill 0 ...
AVOID_MAX = 0.5  # ... and skill 1
DRAG_S = 0.5  # s a sideways pull must last before it leans against it (shorter: the arm lagging a turn)
WATCH_START_S = 3.0  # s it waits, hands off from the start of an attempt, for the robot to start moving
RECENT_PUSH_S = 0.1  # s before the velocity window whose pushes still explain the arm's motion (the arm lags)
STALL_STEP_M = 0.003  # m closer to where it is going than ever before in this motion: progress (less: noise)
NEW_MOTION_M = 0.02  # m farther from where it is going than its best: a new motion (the next leg), not a stall

_HORIZONTAL = np.array([1.0, 1.0, 0.0])  # keeps the x-y part of a base-frame vector
_HORIZONTAL.setflags(write=False)
_ZERO = np.zeros(3)
_ZERO.setflags(write=False)


class Trust:
    """Its belief in the robot and what it does with its hands because of it, for one attempt.

    params: the participant. speed_m_s: the arm's nominal speed it expects. clock, view, stick, counts, rng: the
    attempt's clock, delayed view, controller, counters and noise stream. watching: it starts the attempt with
    its hands off to watch the robot (its let-go propensity, drawn per attempt).

    State: ``belief`` ([0, 1], starts at its trust), ``released`` (hands off by choice) since ``release_time``,
    ``watching`` (hands off from the start), ``probe_open`` (a let-go probe not judged yet; it went well since
    ``probe_good_since``), ``driven_alone_s`` (s the arm has moved within its hand-over cone since it let go),
    ``fighting`` (this fight began at ``fight_since``; the last fight tick was
    ``last_fight``), ``pull`` (the felt pull, smoothed, last updated from the snapshot at ``pull_time``),
    ``attractors`` (objects it saw the robot pull toward, in the order it noticed them), ``drag_since`` (a
    sideways drag felt since then; inf: none), ``evading`` (this tick it moves away from something beside the
    gripper, even toward an attractor), ``passed_over`` (the attractors it does not steer around this tick: they
    lie beyond its object and it has seen steering around them fail, study.simulated.recovery.LINE_UP_TRIES).
    """

    def __init__(self, params: OperatorParams, speed_m_s: float, clock: Clock, view: DelayedView, stick: Stick,
                 counts: dict[str, int], rng: np.random.Generator, watching: bool) -> None:
        self.params = params
        self.speed_m_s = speed_m_s
        self.clock = clock
        self.view = view
        self.stick = stick
        self.counts = counts
        self.rng = rng
        self.belief = params.trust
        self.released = False
        self.release_time = -math.inf  # set at the first observation when it starts hands off
        self.watching = watching
        self.probe_open = False
        self.probe_good_since: float | None = None
        self.driven_alone_s = 0.0
        self.fighting = False
        self.fight_since = 0.0
        self.last_fight = -math.inf
        self.pull = np.zeros(3)  # felt pull, smoothed: the arm's motion / nominal speed minus its own push
        self.pull_time = -math.inf  # time of the snapshot the felt pull was last updated from
        # Objects it has seen the robot pull toward (this attempt), in the order it noticed them (a set would
        # iterate in a per-process hash order, and the turning below depends on the order).
        self.attractors: dict[str, None] = {}
        # (snapshot, mode, attractors, their names and directions) of the last avoid_attractors
        # (_attractor_directions).
        self._directions: tuple[Snapshot, ControlMode, int, list[tuple[str, np.ndarray]]] | None = None
        self.drag_since = math.inf  # since when it has felt a sideways drag (inf: not now)
        self.evading = False
        self.passed_over: frozenset[str] = frozenset()
        # Noticing that nothing progresses (stall_patience_s): the closest it has come in this motion, since when.
        self.best_remaining = math.inf
        self.progress_time = -math.inf
        self.pushing_through = False

    def wary(self) -> bool:
        """Whether it fought the robot recently: FIGHT_MEMORY_S x (2 - belief), longer the less it trusts it."""
        return self.clock.now - self.last_fight < FIGHT_MEMORY_S * (2.0 - self.belief)

    def let_go(self, t: float) -> None:
        """It takes its hands off the stick at ``t`` (s) to see what the robot does: a probe."""
        self.released, self.probe_open = True, True
        self.release_time, self.probe_good_since = t, None
        self.driven_alone_s = 0.0

    def start_watching(self, t: float) -> None:
        """At the attempt's first observation (``t``, s): hands off from the start, when it watches."""
        if self.watching:
            self.counts["watch_starts"] += 1
            self.let_go(t)

    def start_fight(self, *, pulled: bool) -> None:
        """This tick it fights the robot: a fight tick, and at the onset of a fight an episode (the fight runs
        from now). pulled: it felt the robot pull against its push, and its trust drops at the onset
        (PULL_BELIEF_DROP); False: it takes the stick back from a robot it had let drive (a failed probe has
        lowered its belief already)."""
        self.counts["fight_ticks"] += 1
        if not self.fighting:
            self.counts["fight_episodes"] += 1
            self.fight_since = self.clock.now
            if pulled:
                self.belief -= PULL_BELIEF_DROP * self.belief  # trust drops after a pull
        self.fighting = True
        self.last_fight = self.clock.now

    def take_over(self, *, fight: bool = True) -> None:
        """It had let the robot drive and takes the stick back: a probe still open failed (its belief moves
        BELIEF_RATE toward 0). fight: against the robot's motion (the arm heading elsewhere, or about to hit
        something), counted as a fight."""
        if self.probe_open:
            self.belief -= BELIEF_RATE * self.belief
            self.probe_open = False
        self.released = False
        self.watching = False
        if fight:
            self.start_fight(pulled=False)

    def felt_pull(self, snap: Snapshot, v: np.ndarray) -> np.ndarray:
        """(3,) unitless: the pull it feels, the arm's motion (as a fraction of the nominal speed) minus what
        its own stick asked for, smoothed over its reaction time.

        Its push is the direction it gave at the observed tick or the one before (the arm lags a change of
        direction by a tick), whichever explains the motion better; hands off, all the motion is the robot's.
        """
        if snap.time <= self.pull_time + 1e-9:
            return self.pull
        u = v / self.speed_m_s
        residual = u - snap.command
        earlier = self.view.window_start(snap)
        if earlier is not None:
            other = u - earlier.command
            if float(other.dot(other)) < float(residual.dot(residual)):
                residual = other
        dt = snap.time - self.pull_time if math.isfinite(self.pull_time) else 0.1
        rho = math.exp(-max(dt, 1e-3) / max(self.params.reaction_time_s, 0.05))
        self.pull = rho * self.pull + (1.0 - rho) * residual
        self.pull_time = snap.time
        return self.pull

    def counter_steer(self, want: np.ndarray, pull: np.ndarray, mode: ControlMode) -> np.ndarray:
        """The stick direction (base frame, in ``mode``'s axes) that makes the arm's motion head along ``want``
        despite the felt ``pull``: want - k pull, k growing with skill and, to back off, with how long it has
        been dragged (pushing away from where the robot pulls also lowers the robot's confidence, eq. 2)."""
        mask = mode_axes(mode)
        k = COUNTER_GAIN_MIN + (COUNTER_GAIN_MAX - COUNTER_GAIN_MIN) * self.params.skill
        dragged = self.clock.now - self.fight_since if self.fighting else 0.0
        k *= 1.0 + min(1.0, dragged / BACKOFF_S)
        against = unit((want - k * pull) * mask)
        return self.keep_heading(self.avoid_attractors(against if any_nonzero(against) else want, mode), want)

    def keep_heading(self, stick: np.ndarray, want: np.ndarray) -> np.ndarray:
        """``stick`` turned back toward ``want`` (both unit, base frame) until its component along ``want`` is
        at least ``steer_forward_ratio`` times its component across it: it leans against the pull while it
        keeps going (a person steering through a narrow path corrects sideways without stopping; section
        3.2). 0: the stick as it is."""
        ratio = self.params.steer_forward_ratio
        if ratio <= 0.0:
            return stick
        along = float(stick.dot(want))
        across = stick - along * want
        width = norm(across)
        if along >= ratio * width:
            return stick
        return unit(ratio * width * want + across)

    def note_attractor(self, snap: Snapshot, pull: np.ndarray, own: str | None) -> None:
        """Which object the robot pulls toward: the one (other than ``own``, its own target; None: no target
        now) whose direction from the tool lies within ATTRACTOR_COS of the felt pull. A person sees the arm
        veer toward that object."""
        n = norm(pull)
        if n < PULL_FELT or own is None:
            return
        best, best_cos = None, ATTRACTOR_COS
        for name, pos in snap.objects.items():
            if name == own or name in self.attractors:
                continue
            cos = float(unit(pos - snap.ee).dot(pull)) / n
            if cos > best_cos:
                best, best_cos = name, cos
        if best is not None:
            self.attractors[best] = None

    def avoid_attractors(self, stick: np.ndarray, mode: ControlMode) -> np.ndarray:
        """Its stick direction turned so that it does not point toward any object it has seen the robot drawn
        to (pushing toward one raises the robot's confidence in it, eq. 2): the component along each such
        object's direction (within the mode's axes) is kept at or below -avoid, avoid growing with skill.
        Two passes over the (few) objects; when the objects surround it, the last direction stands. The
        attractors in ``passed_over`` are left out."""
        if not self.attractors or not self.view.history or self.evading:
            return stick
        avoid = AVOID_MIN + (AVOID_MAX - AVOID_MIN) * self.params.skill
        away = self._attractor_directions(self.view.history[-1], mode)
        out = stick
        for _ in range(2):
            for name, a in away:
                if name in self.passed_over:
                    continue
                excess = float(out.dot(a)) + avoid
                if excess > 0.0:
                    turned = unit(out - excess * a)
                    if any_nonzero(turned):
                        out = turned
        # Never turned so far that it pushes away from where it has to go.
        return out if float(out.dot(stick)) > 0.0 or not any_nonzero(stick) else stick

    def _attractor_directions(self, snap: Snapshot, mode: ControlMode) -> list[tuple[str, np.ndarray]]:
        """Each attractor on the table in ``snap``: its name and the unit direction (within ``mode``'s axes) from
        the tool to it, in the order it noticed them (zero ones left out). Kept for the snapshot: a tick that
        pushes and counter-steers turns against the same directions twice, and only a new snapshot, mode or
        attractor changes them."""
        cached = self._directions
        if cached is not None and cached[0] is snap and cached[1] is mode and cached[2] == len(self.attractors):
            return cached[3]
        mask = mode_axes(mode)
        away = []
        for name in self.attractors:
            pos = snap.objects.get(name)
            if pos is not None:
                a = unit((pos - snap.ee) * mask)
                if any_nonzero(a):
                    away.append((name, a))
        self._directions = (snap, mode, len(self.attractors), away)
        return away

    def move(self, direction: np.ndarray, mode: ControlMode, remaining_m: float, target: np.ndarray,
             snap: Snapshot, stage_since: float, own: str | None) -> JoystickState:
        """Drive ``direction`` (base frame) in ``mode``, switching mode first if needed, under its trust
        in the robot: hands off while the arm heads to ``target`` by itself, counter-steer when it is pulled away.
        remaining_m: how far it believes it still has to go along ``direction``. stage_since: s, when the
        current stage began (it settles into a stage before it probes). own: its target object (None: none).
        """
        stick, now = self.stick, self.clock.now
        wary = self.wary()
        self.pushing_through = self._stalled(remaining_m, stage_since)
        if mode is not stick.mode:
            stick.mode = mode
            self.released = False
            self.probe_open = False
            if wary:
                # Having just fought the robot, it keeps the stick deflected through the switch (letting go
                # would hand the robot control): B and the stick in the new mode together, no pause.
                return stick.push_and_press(self.counter_steer(unit(direction), self.pull, mode), mode,
                                            stick.layout.button_b)
            stick.hold_until = now + self.params.switch_hold_s
            return stick.press(button=stick.layout.button_b)
        want = unit(direction)
        v = self.view.velocity(snap)
        speed = norm(v)
        to_target = unit(target - snap.ee)
        moving = speed > MOVING_FRACTION * self.speed_m_s
        heading_cos = float(v.dot(to_target)) / speed if moving else -1.0
        pull = self.felt_pull(snap, v)
        if wary:  # nothing since it was judged above has changed its fights or its belief
            self.note_attractor(snap, pull, own)
        if self.released:
            if self.pushing_through or self._heads_elsewhere(snap, v, speed, target, own):
                # Nothing has come of letting it drive, or it drives for something else: it takes the stick.
                fight = moving and not self.pushing_through
                self.take_over(fight=fight)
                return self._approach(want, mode, remaining_m) if fight else self._resume(want, mode, remaining_m)
            return self._while_released(moving, heading_cos, want, mode, remaining_m)
        if self._pulled(snap, v, speed, moving, heading_cos):
            self.start_fight(pulled=True)
            return stick.push(self.counter_steer(want, pull, mode), mode)
        self.fighting = False
        if wary and norm(pull) > PULL_FELT and float(pull.dot(to_target)) < 0.0:
            # The arm goes where it pushes, but only because it keeps leaning against the pull it still feels.
            return stick.push(self.counter_steer(want, pull, mode), mode)
        sideways = (pull - float(pull.dot(want)) * want) * mode_axes(mode)
        if norm(sideways) <= PULL_FELT:
            self.drag_since = math.inf
        elif not math.isfinite(self.drag_since):
            self.drag_since = now
        elif now - self.drag_since >= DRAG_S:
            # Dragged sideways off its line for a while (the robot's pull, not the arm catching up with a turn
            # of the stick): it leans against the drag.
            return stick.push(self.counter_steer(want, sideways, mode), mode)
        dt = self.view.tick_s()
        settled = (now - stage_since > self.params.reaction_time_s and not wary
                   and not self.pushing_through)
        # One who keeps control never probes (its chance drawn all the same: its noise stays the person's).
        if (settled and self.rng.random() < 1.0 - math.exp(-PROBE_RATE_HZ * self.belief * dt)
                and not self.params.keeps_control):
            self.counts["probes"] += 1
            self.let_go(now)
            return stick.neutral()
        return self._approach(want, mode, remaining_m)

    def _stalled(self, remaining_m: float, stage_since: float) -> bool:
        """Whether it has seen no progress for ``stall_patience_s`` (0: it never looks): ``remaining_m`` (m, how
        far it still has to go) came no STALL_STEP_M closer than its best in this motion for that long. A new
        stage, or a leg NEW_MOTION_M longer than its best (the next leg of the approach), starts afresh.
        People notice that nothing has changed for a while and change what they do (see section 3.2)."""
        patience, now = self.params.stall_patience_s, self.clock.now
        if patience <= 0.0:
            return False
        if (stage_since > self.progress_time or remaining_m < self.best_remaining - STALL_STEP_M
                or remaining_m > self.best_remaining + NEW_MOTION_M):
            self.best_remaining = remaining_m
            self.progress_time = now
            return False
        return now - self.progress_time > patience

    def pause_broken(self, snap: Snapshot, target: np.ndarray, own: str | None) -> bool:
        """Its hand off the stick for a pause (after B, a look, a glance): whether what it sees makes it take the
        stick again at once, the arm driving on its own for another object than ``own`` within
        ``pause_notice_m`` (the judgement of ``_heads_elsewhere``; 0: it sits its pauses out)."""
        notice = self.params.pause_notice_m
        if notice <= 0.0:
            return False
        v = self.view.velocity(snap)
        return self._heads_elsewhere(snap, v, norm(v), target, own, notice)

    def _heads_elsewhere(self, snap: Snapshot, v: np.ndarray, speed: float, target: np.ndarray,
                         own: str | None, notice: float | None = None) -> bool:
        """Hands off, with the gripper open: whether the arm drives for another object than ``own``, one within
        ``notice`` (m; default ``wrong_object_notice_m``; horizontally) whose direction from the tool lies closer
        to the arm's motion than its ``target``'s, and within ATTRACTOR_COS of it (0: it never judges this)."""
        if notice is None:
            notice = self.params.wrong_object_notice_m
        if notice <= 0.0 or snap.gripper_closed or speed <= MOVING_FRACTION * self.speed_m_s:
            return False
        flat = _HORIZONTAL
        heading = unit(v * flat)
        target_offset = (target - snap.ee) * flat
        to_target = float(unit(target_offset).dot(heading))
        reach = min(notice, norm(target_offset))
        for name, pos in snap.objects.items():
            offset = (pos - snap.ee) * flat
            distance = norm(offset)
            if name == own or distance < 1e-9 or distance > reach:
                continue
            cos = float(offset.dot(heading)) / distance
            if cos > max(to_target, ATTRACTOR_COS):
                return True
        return False

    def _pulled(self, snap: Snapshot, v: np.ndarray, speed: float, moving: bool, heading_cos: float) -> bool:
        """Whether the robot pulls: the arm goes elsewhere than it pushed (then, or just before: the arm lags a
        change of direction), and not toward its target. One who keeps control has no hand-over cone: any
        motion it did not push for is a pull, toward its target or not, its hands on the stick or off."""
        keeps_control = self.params.keeps_control
        if keeps_control and moving and not any(any_nonzero(c) for c in (snap.command, *self._recent(snap))):
            return True  # the arm drives while its hands were off: the robot took over
        if not (moving and any_nonzero(snap.command)):
            return False
        if not (keeps_control or heading_cos < self.params.handover_cos):
            return False  # the arm heads within its hand-over cone: whatever it pushed, not a pull
        return all(float(v.dot(c)) / speed < FIGHT_COS for c in self._pushed(snap) if any_nonzero(c))

    def _recent(self, snap: Snapshot) -> list[np.ndarray]:
        """What it pushed over the window the velocity is judged on (and the tick before it), oldest first: a
        motion that blends a turn of its own stick is not a pull."""
        return [h.command for h in self.view.history
                if snap.time - VELOCITY_WINDOW_S - RECENT_PUSH_S - 1e-9 <= h.time <= snap.time + 1e-9]

    def _pushed(self, snap: Snapshot) -> Iterator[np.ndarray]:
        """The pushes it knows as its own at ``snap``, in the order it checks them against the arm's motion: the
        push then, the recent ones, their blend, and (keeping control) the blend of each two successive ones.
        A generator: the first that explains the motion ends the check, most ticks the push then."""
        yield snap.command
        recent = self._recent(snap)
        yield from recent
        if not recent:
            yield snap.command
            return
        # np.sum(recent, axis=0)'s additions in its order (from +0), without stacking the list into an array.
        total = _ZERO
        for c in recent:
            total = total + c
        yield unit(total)
        if self.params.keeps_control:
            # With no hand-over cone to forgive it, it knows the blend of two successive pushes as its own too.
            for a, b in itertools.pairwise(recent):
                yield unit(a + b)

    def _while_released(self, moving: bool, heading_cos: float, want: np.ndarray, mode: ControlMode,
                        remaining_m: float) -> JoystickState:
        now = self.clock.now
        # Until the delayed view shows the time since letting go, it cannot judge the robot alone yet.
        if now - self.release_time < self.params.reaction_time_s + VELOCITY_WINDOW_S:
            return self.stick.neutral()
        if self.watching and not moving and now - self.release_time < WATCH_START_S:
            return self.stick.neutral()  # hands off from the start: it gives the robot a moment to get going
        self.watching = False
        if moving and heading_cos >= self.params.handover_cos:
            self.counts["handover_ticks"] += 1
            self.driven_alone_s += self.view.tick_s()
            if self.probe_open:
                if self.probe_good_since is None:
                    self.probe_good_since = now
                elif now - self.probe_good_since >= PROBE_SUCCESS_S:
                    self.counts["probe_successes"] += 1
                    self.belief += BELIEF_RATE * (1.0 - self.belief)
                    self.probe_open = False
            return self.stick.neutral()
        # The arm stopped, or drove off the wrong way while it trusted it (that is a fight too).
        self.take_over(fight=moving)
        return self._approach(want, mode, remaining_m) if moving else self._resume(want, mode, remaining_m)

    def _resume(self, want: np.ndarray, mode: ControlMode, remaining_m: float) -> JoystickState:
        """It has taken the stick back from a robot that stopped by itself (not a fight). Having watched it drive
        alone for at least its reaction time since it let go, it is out of the loop: it holds the stick still
        for ``resume_hold_s`` to see where the arm is before it pushes (a pause like the look after a tap,
        which ``pause_broken`` ends too); 0, or an arm that never moved (a Teleop attempt started hands off):
        it pushes at once."""
        hold = self.params.resume_hold_s
        driven = self.driven_alone_s
        self.driven_alone_s = 0.0
        if hold <= 0.0 or driven < self.params.reaction_time_s:
            return self._approach(want, mode, remaining_m)
        self.counts["resume_pauses"] += 1
        self.stick.hold_until = self.clock.now + hold
        return self.stick.neutral()

    def _approach(self, want: np.ndarray, mode: ControlMode, remaining_m: float) -> JoystickState:
        """Push toward the target; near it, tap the stick and look."""
        reach_per_delay = self.speed_m_s * self.params.reaction_time_s
        wary = self.wary()
        if remaining_m < reach_per_delay and not wary and not self.pushing_through:
            # Fine positioning: one tap, then a reaction time's look at where it went (not while the robot pulls:
            # a hand off the stick would give it control); in a lapse it keeps the tap's push on instead.
            tap = self.stick.push(self.avoid_attractors(want, mode), mode)
            if not self.stick.lapse():
                self.stick.hold_until = self.clock.now + self.params.look_s
            return tap
        elif not wary and self.params.glance_hz > 0.0 and \
                self.rng.random() < 1.0 - math.exp(-self.params.glance_hz * self.view.tick_s()):
            # Far from the target, it stops now and then to look where the arm is (intermittent control).
            self.stick.hold_until = self.clock.now + self.params.look_s
            return self.stick.neutral()
        return self.stick.push(self.avoid_attractors(want, mode), mode)
