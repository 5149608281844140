"""One attempt's control loop (design 3.3, 3.4): input -> observe -> policy -> command -> log.

Each tick::

    state = device.read(obs.time)              # raw controller state (world clock)
    human = mapper.map(state)                  # vosa.joystick: modes, dead zone, triggers
    out = policy.step(AssistanceInput(...))    # blend human and robot; phases; perception when a frame came
    on_sample({...})                           # the trajectory row (time, ee, u_h, u_r, u, alpha, goal, c(g), phase)
    obs = world.step(WorldCommand(...), want_frame)
    status = world.status()                    # success / failure(reason) / running; then the time limit

Safety: any exception raised inside the loop (by the device, the policy, the logger, the display or the world)
calls ``world.stop()`` (zero velocity) before anything else happens, and is then re-raised; a Ctrl-C
(KeyboardInterrupt) stops the arm the same way and ends the attempt as ``interrupted``; so does a disconnected
input device ("input device disconnected") and a world that cannot go on (``WorldInterrupted``: an arm fault,
the emergency stop, a lost link or camera; its one line is the reason): none of these is the participant's
failure. The arm is stopped at every end of an attempt.

Timing: the loop never sleeps. A simulated world advances its clock by one control period per ``step`` and
runs as fast as it can; a real-time world's ``step`` waits for the next tick of the wall clock
(study/worlds/base.py). All times here are the world's clock (seconds since its reset).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from study.inputs.base import InputDevice
from study.worlds.base import Observation, TaskState, TaskStatus, World, WorldCommand, WorldInterrupted
from vosa.assistance import AssistanceInput, AssistanceOutput, AssistancePolicy, Diagnostics
from vosa.intents import IntentSet
from vosa.joystick import GripperAction, HumanCommand, JoystickMapper

if TYPE_CHECKING:
    from rich.console import Console
    from rich.text import Text

    from study.scenes import Scene

DISCONNECTED = "input device disconnected"
INTERRUPTED = "interrupted (Ctrl-C)"
# The authors summed ||u_h|| over 10 Hz ticks; 10 x the time integral is the same number at any rate.
AUTHORS_RATE_HZ = 10.0

# should_stop: None to go on, or (outcome, reason) to end the attempt now (outcome "failure" or "aborted").
StopCheck = Callable[[], "tuple[str, str] | None"]


# The assistance's phases in the experimenter's words (the names are the phase machine's, vosa.phases).
PHASE_WORDS = {
    "object_sensing": "looking at the objects",
    "grasping": "reaching to grasp",
    "placing": "carrying to a place",
    "active_sensing": "looking again after a release",
    "done": "done",
}
MODE_WORDS = {"xy": "x-y", "z": "z"}


def phase_words(phase: str) -> str:
    """The phase in plain words ("-" before the first tick; an unknown name as it is)."""
    return PHASE_WORDS.get(phase, phase.replace("_", " ")) if phase else "-"


@dataclass(frozen=True)
class LiveStatus:
    """One tick's live status. elapsed_s / time_limit_s: seconds on the world's clock; input_magnitude: the
    authors' units; alpha, predicted_goal ((3,) m, base frame, or None): the experimenter's diagnostics only.
    mode: the joystick mode ("xy" or "z"); gripper_closed: the gripper's state; instructions: the task's.
    takeover: the idle-takeover rule set alpha (the stick at rest near a confident goal: alpha = 1, above
    ``alpha_max``, the robot driving alone)."""

    label: str
    phase: str
    elapsed_s: float
    time_limit_s: float
    input_magnitude: float
    alpha: float
    predicted_goal: np.ndarray | None
    message: str = ""
    mode: str = "xy"
    gripper_closed: bool = False
    instructions: str = ""
    takeover: bool = False


class StatusDisplay(Protocol):
    """A live status sink; ``update`` is called every tick and must throttle itself; ``close`` ends it (the
    session calls it after each attempt)."""

    def update(self, status: LiveStatus) -> None: ...

    def message(self, text: str) -> None: ...

    def close(self) -> None: ...


@dataclass
class AttemptResult:
    """One attempt's outcome and measures (design 3.4).

    outcome: "success" | "failure" | "aborted" | "interrupted"; reason: why it was not a success.
    completion_time_s: seconds on the world's clock from the start (the reset, right after the experimenter's
    go) to the tick the task succeeded, or to the end for any other outcome. input_magnitude: 10 x integral of
    ||u_h|| dt (the authors' per-10-Hz-tick sum; units of 0.1 s at full deflection); input_integral_s: the
    integral itself, seconds. mode_switches: B presses; gripper_actions: close/open commands by the human.
    ticks: control ticks run. tick_wall_s: wall-clock seconds each tick took (device, policy, logging, world).
    started_at / ended_at: wall-clock Unix times in seconds (``time.time()``).
    """

    outcome: str
    reason: str
    completion_time_s: float
    input_magnitude: float
    input_integral_s: float
    mode_switches: int
    gripper_actions: int
    ticks: int
    started_at: float
    ended_at: float
    tick_wall_s: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)

    @property
    def success(self) -> bool:
        return self.outcome == "success"

    def measures(self) -> dict[str, float | int | str]:
        """The measures ``StudyStore.finish_attempt`` stores."""
        return {
            "completion_time_s": self.completion_time_s,
            "input_magnitude": self.input_magnitude,
            "input_integral_s": self.input_integral_s,
            "mode_switches": self.mode_switches,
            "gripper_actions": self.gripper_actions,
            "ticks": self.ticks,
            "ended_at": self.ended_at,
        }


def _vec(value: np.ndarray | None) -> tuple[float, float, float] | None:
    if value is None:
        return None
    # tolist() of a float (3,) array is the fastest exact copy (the row is built every tick).
    v = value if value.shape == (3,) and value.dtype == np.float64 else np.asarray(value, dtype=float).reshape(3)
    x, y, z = v.tolist()
    return (x, y, z)


def sample_row(obs: Observation, human: HumanCommand, out: AssistanceOutput) -> dict[str, Any]:
    """The trajectory row of one tick (design 3.4), in ``StudyStore.trajectory_writer``'s keys.

    time: seconds, world clock. ee_position: (x, y, z) metres, base frame. u_h, u_r, u: unitless directions
    (u is the blend before scaling by the speed: velocity = u x speed_m_s). alpha: the arbitration weight.
    predicted_index / predicted_goal: the predicted goal's row in ``goals`` and its position (metres), None
    when there are no goals. confidences: c(g) for every goal, in the order of ``goals`` ((K, 3) metres).
    phase: the assistance phase's name. mode: the joystick mode ("xy" / "z"). gripper_closed, homing: flags.
    Values are copied into plain tuples, lists and floats here, so the writer thread never sees arrays the
    policy might reuse.
    """
    d = out.diagnostics
    return {
        "time": float(obs.time),
        "ee_position": _vec(obs.ee_position),
        "u_h": _vec(d.u_h),
        "u_r": _vec(d.u_r),
        "u": _vec(d.u),
        "alpha": float(d.alpha),
        "predicted_index": d.predicted_index,
        "predicted_goal": _vec(d.predicted_goal),
        "confidences": d.confidences.tolist(),
        "phase": d.phase,
        "goals": d.goals.tolist(),
        "mode": human.mode.value,
        "gripper_closed": bool(obs.gripper_closed),
        "homing": bool(obs.homing),
    }


def run_attempt(
    world: World,
    device: InputDevice,
    policy: AssistancePolicy,
    scene: Scene,
    *,
    control_rate_hz: float,
    perception_rate_hz: float,
    time_limit_s: float,
    on_sample: Callable[[dict[str, Any]], None],
    on_intents: Callable[[float, IntentSet], None],
    display: StatusDisplay | None = None,
    should_stop: StopCheck | None = None,
    mapper: JoystickMapper | None = None,
    seed: int | None = None,
    label: str = "",
    instructions: str = "",
) -> AttemptResult:
    """Run one attempt of ``scene`` to success, failure, abort or interruption, and return its measures.

    The world is reset to ``scene`` (with ``seed`` and ``time_limit_s``) and the policy reset first; the clock
    starts there.
    control_rate_hz: ticks per second of the world's clock (the world's own period rules its step; this only
    sets the perception schedule). perception_rate_hz: camera frames per second requested while
    ``policy.needs_frames`` (at or above the control rate: every tick), and only when the policy's
    ``wants_frame(time)`` agrees. time_limit_s: seconds on the world's
    clock before the attempt fails with "time limit". on_sample(row): called every tick with ``sample_row``.
    on_intents(time_s, intent_set): called when the perceived intent set changes. display: the live status
    (``label`` and ``instructions`` are passed on to it).
    should_stop: polled every tick; (outcome, reason) ends the attempt. mapper: the joystick mapping (default:
    ``JoystickMapper()`` with the authors' Xbox 360 layout); it is reset here. The device must already be open.
    Before every ``read`` the device's ``observe`` is given the last observation, ``world.ground_truth()``
    and the previous tick's policy diagnostics (None on the first tick).
    """

    if mapper is None:
        mapper = JoystickMapper()
    mapper.reset()
    frames = _FrameSchedule(control_rate_hz, perception_rate_hz)
    started_at = time.time()
    tally = _Tally()
    outcome, reason = "", ""
    completion = 0.0
    t0 = 0.0
    obs: Observation | None = None
    try:
        policy.reset()
        # The protocol owns the time limit: the world is given it, so a scene file's own default can never end
        # an attempt early.
        obs = world.reset(scene, seed=seed, time_limit_s=time_limit_s)
        t0 = obs.time
        frames.next_frame_at = t0
        diagnostics: Diagnostics | None = None
        while True:
            tick_start = time.perf_counter()
            # A simulated operator sees what a person at the table sees (the arm and the objects) first.
            device.observe(obs, world.ground_truth(), diagnostics)
            state = device.read(obs.time)
            if not state.connected:
                world.stop()
                outcome, reason = "interrupted", DISCONNECTED
                completion = obs.time - t0
                if display is not None:
                    display.message(f"{DISCONNECTED}: the arm is stopped")
                break
            human = mapper.map(state, gripper_closed=obs.gripper_closed)
            tally.count_input(human)
            out = policy.step(
                AssistanceInput(
                    time=obs.time,
                    ee_position=obs.ee_position,
                    gripper_closed=obs.gripper_closed,
                    homing=obs.homing,
                    human=human,
                    frame=obs.frame,
                )
            )
            diagnostics = out.diagnostics
            on_sample(sample_row(obs, human, out))
            if diagnostics.intents_changed and diagnostics.intent_set is not None:
                on_intents(obs.time, diagnostics.intent_set)
            want_frame = frames.wants(policy, obs.time)
            command = WorldCommand(
                velocity=np.asarray(out.velocity, dtype=float), gripper=out.gripper, go_home=bool(out.go_home)
            )
            previous_time = obs.time
            obs = world.step(command, want_frame=want_frame)
            tally.ticks += 1
            # u_h acts for the whole tick it was read in: a left Riemann sum over the world's clock.
            tally.integral += human.magnitude * max(0.0, obs.time - previous_time)
            elapsed = obs.time - t0
            ending = _ending(world.status(), elapsed, time_limit_s, should_stop)
            if ending is not None:
                (outcome, reason), completion = ending, elapsed
            if display is not None:
                display.update(
                    LiveStatus(label, diagnostics.phase, elapsed, time_limit_s, AUTHORS_RATE_HZ * tally.integral,
                               float(diagnostics.alpha), diagnostics.predicted_goal, mode=human.mode.value,
                               gripper_closed=bool(obs.gripper_closed), instructions=instructions,
                               takeover=bool(diagnostics.takeover))
                )
            tally.tick_wall.append(time.perf_counter() - tick_start)
            if outcome:
                break
    except (KeyboardInterrupt, WorldInterrupted) as exc:
        # Neither is the participant's doing: Ctrl-C, or a world that cannot go on (its one line is the reason).
        world.stop()
        outcome, reason = "interrupted", str(exc) if isinstance(exc, WorldInterrupted) else INTERRUPTED
        completion = 0.0 if obs is None else obs.time - t0
    except BaseException:
        world.stop()
        raise
    world.stop()
    return tally.result(outcome, reason, completion, started_at)


@dataclass
class _Tally:
    """What an attempt counts while it runs: the integral of ||u_h|| dt (s, world clock), B presses, the
    human's gripper commands, control ticks, and each tick's wall-clock seconds."""

    integral: float = 0.0
    mode_switches: int = 0
    gripper_actions: int = 0
    ticks: int = 0
    tick_wall: list[float] = field(default_factory=list)

    def count_input(self, human: HumanCommand) -> None:
        """Count this tick's mode switch and gripper command, if any."""
        self.mode_switches += bool(human.mode_switched)
        self.gripper_actions += human.gripper is not GripperAction.NONE

    def result(self, outcome: str, reason: str, completion_s: float, started_at: float) -> AttemptResult:
        """The attempt's result with these counts; ``ended_at`` is now (Unix time, s)."""
        return AttemptResult(
            outcome=outcome,
            reason=reason,
            completion_time_s=float(completion_s),
            input_magnitude=AUTHORS_RATE_HZ * self.integral,
            input_integral_s=self.integral,
            mode_switches=self.mode_switches,
            gripper_actions=self.gripper_actions,
            ticks=self.ticks,
            started_at=started_at,
            ended_at=time.time(),
            tick_wall_s=np.asarray(self.tick_wall),
        )


class _FrameSchedule:
    """When the policy is given a camera frame: at ``perception_rate_hz`` on the world's clock (every tick at
    or above the control rate), and only while the policy needs frames and wants this one."""

    def __init__(self, control_rate_hz: float, perception_rate_hz: float) -> None:
        self.period = 1.0 / control_rate_hz
        every_tick = perception_rate_hz >= control_rate_hz
        self.frame_period = 0.0 if every_tick else 1.0 / perception_rate_hz
        self.next_frame_at = 0.0  # the world's clock at the reset: the first tick may have a frame

    def wants(self, policy: AssistancePolicy, now_s: float) -> bool:
        """Whether the world should render a frame with the step that follows the tick at ``now_s``."""
        # The policy may decline a frame it would not use (VOSA renders none while placing).
        due = policy.needs_frames and now_s + self.period >= self.next_frame_at - 1e-9
        if due and policy.wants_frame(now_s + self.period):
            self.next_frame_at = now_s + self.period + self.frame_period
            return True
        return False


def _ending(status: TaskStatus, elapsed_s: float, time_limit_s: float,
            should_stop: StopCheck | None) -> tuple[str, str] | None:
    """(outcome, reason) when the attempt ends after this tick: the world's success or failure, the time limit,
    or the caller's stop; None to go on."""
    if status.state is TaskState.SUCCESS:
        return "success", ""
    if status.state is TaskState.FAILURE:
        return "failure", status.reason or "failure"
    if elapsed_s >= time_limit_s - 1e-9:
        return "failure", f"time limit ({time_limit_s:g} s)"
    if should_stop is not None:
        return should_stop()
    return None


class DisplayGroup:
    """Several live displays fed as one (the experimenter's line and the participant's screen)."""

    def __init__(self, *displays: StatusDisplay) -> None:
        self.displays = displays

    def update(self, status: LiveStatus) -> None:
        for display in self.displays:
            display.update(status)

    def message(self, text: str) -> None:
        for display in self.displays:
            display.message(text)

    def close(self) -> None:
        for display in self.displays:
            display.close()


# Why alpha reads 1.00 although alpha_max caps it below 1: the hands-off (idle) takeover (vosa.arbitration).
TAKEOVER_WORDS = " (hands off: the robot drives alone)"


class RichStatusDisplay:
    """The experimenter's live status line (rich Live): the phase in plain words, elapsed / limit, the mode, the
    gripper, the input so far, alpha and the predicted goal.

    Redraws at most ``refresh_hz`` times a second of wall time, so a fast simulated loop is not slowed by it.
    """

    def __init__(self, console: Console, refresh_hz: float = 5.0) -> None:
        from rich.live import Live

        self._console = console
        self._live = Live(console=console, auto_refresh=False, transient=False)
        self._min_interval = 1.0 / refresh_hz
        self._last = -math.inf
        self._started = False
        self._status: LiveStatus | None = None

    def _render(self, s: LiveStatus) -> Text:
        from rich.text import Text

        goal = "none" if s.predicted_goal is None else "(" + ", ".join(f"{v:.2f}" for v in s.predicted_goal) + ") m"
        # Text, not a str: rich's number highlighting would recolour every figure on each redraw.
        # The label is the protocol's task name: styled as a whole, never read as markup.
        return Text.assemble(
            (s.label, "bold"),
            f"  {s.elapsed_s:5.1f} / {s.time_limit_s:g} s  mode {MODE_WORDS.get(s.mode, s.mode)}  "
            f"gripper {'closed' if s.gripper_closed else 'open'}  phase: {phase_words(s.phase)}  "
            f"input {s.input_magnitude:6.1f}  alpha {s.alpha:.2f}{TAKEOVER_WORDS if s.takeover else ''}  goal {goal}",
        )

    def update(self, status: LiveStatus) -> None:
        self._status = status
        now = time.monotonic()
        if now - self._last < self._min_interval:
            return
        self._last = now
        if not self._started:
            self._live.start()
            self._started = True
        self._live.update(self._render(status), refresh=True)

    def message(self, text: str) -> None:
        from rich.text import Text

        self._console.print(Text(text, style="bold yellow"), highlight=False)

    def close(self) -> None:
        """Draw the final status and end the live region."""
        if self._started:
            if self._status is not None:
                self._live.update(self._render(self._status), refresh=True)
            self._live.stop()
            self._started = False
