"""The scripted user: a deterministic user at the stick who knows the true target, for the demo and the tests.

Far simpler than ``SimulatedOperator`` (no delay, no noise, no grasp), it shows what the assistance does for
a user who pushes straight at the target: at full deflection in the x-y mode until it is above the target, B to
the z mode and toward the target's height; it lets go while the arm moves toward the target by itself (the user
hands control over) and takes the stick again when the arm stops or heads elsewhere. An ``InputDevice``: the
trial loop (``study.trial.run_attempt``) shows it each observation, from which it judges the arm's motion, and
it keeps track of the mode from its own presses of B (every attempt starts in the x-y mode).

Units: metres, m/s, base frame.
"""

from __future__ import annotations

import numpy as np

from study.inputs.base import InputDevice, xbox_state
from study.worlds.base import Observation
from study.worlds.task_judge import GroundTruth
from vosa.assistance import Diagnostics
from vosa.joystick import JoystickState

MOVING_FRACTION = 0.5  # the arm moves by itself when faster than this fraction of the nominal speed


class ScriptedUser(InputDevice):
    """A deterministic user at the Xbox 360 stick (SDL axes) who knows the true target.

    target: (3,) metres, base frame. speed_m_s: the arm's speed, to judge whether it moves by itself.
    trust_cos: the user lets go while the arm's velocity points within acos(trust_cos) of the target.
    reaction_ticks: ticks of own input before the user may let go. retry_ticks: after letting go and seeing
    the arm stop (no assistance, or the robot unsure), the user pushes this many ticks before letting go
    again. xy_tolerance_m: horizontal error under
    which the user switches to the z mode; back_to_xy: it switches back when the horizontal error exceeds
    this many times that (hysteresis: a user does not toggle modes on every centimetre of drift).
    """

    name = "scripted user"

    def __init__(
        self,
        target: np.ndarray,
        speed_m_s: float,
        trust_cos: float = 0.9,
        reaction_ticks: int = 3,
        retry_ticks: int = 30,
        xy_tolerance_m: float = 0.015,
        back_to_xy: float = 2.5,
    ) -> None:
        self.target = np.asarray(target, dtype=float)
        self.speed_m_s = speed_m_s
        self.trust_cos = trust_cos
        self.reaction_ticks = reaction_ticks
        self.retry_ticks = retry_ticks
        self.xy_tolerance_m = xy_tolerance_m
        self.back_to_xy = back_to_xy
        self._idle = False
        self._pushed = 0
        self._b_down = False
        self._mode_is_z = False
        self._seen: Observation | None = None
        self._velocity = np.zeros(3)

    def open(self) -> None:
        pass

    def close(self) -> None:
        pass

    def observe(self, observation: Observation, ground_truth: GroundTruth | None = None,
                diagnostics: Diagnostics | None = None) -> None:
        """See the end effector; its velocity (m/s) is judged from the previous observation."""
        last = self._seen
        if last is not None and observation.time > last.time:
            self._velocity = (observation.ee_position - last.ee_position) / (observation.time - last.time)
        self._seen = observation

    def read(self, now: float | None = None) -> JoystickState:
        """This tick's controller state, from the last observation (the stick at rest before the first)."""
        if self._seen is None:
            return xbox_state()
        state = self.act(np.asarray(self._seen.ee_position, dtype=float), self._velocity, self._mode_is_z)
        if any(state.buttons):  # B: the mapper toggles the mode on the press
            self._mode_is_z = not self._mode_is_z
        return state

    def act(self, ee: np.ndarray, velocity: np.ndarray, mode_is_z: bool) -> JoystickState:
        """This tick's raw controller state given the arm's position and last velocity (m/s)."""
        error = self.target - ee
        distance = float(np.linalg.norm(error))
        speed = float(np.linalg.norm(velocity))
        moving = speed > MOVING_FRACTION * self.speed_m_s and distance > 0
        if self._idle and not moving:
            # Let go and the arm stopped: it does not drive by itself here; push for a while before retrying.
            self._pushed = self.reaction_ticks - self.retry_ticks
        self._idle = False
        going_right = moving and float(velocity @ error) / (speed * distance) > self.trust_cos
        if going_right and self._pushed >= self.reaction_ticks:
            self._b_down = False
            self._idle = True
            return xbox_state()
        horizontal = float(np.hypot(error[0], error[1]))
        want_z = horizontal <= (self.back_to_xy * self.xy_tolerance_m if mode_is_z else self.xy_tolerance_m)
        if want_z != mode_is_z:
            # A switch costs a tick with the stick at rest, and B must be released before the next press.
            pressed = not self._b_down
            self._b_down = pressed
            return xbox_state(pressed={"B"} if pressed else set())
        self._b_down = False
        self._pushed += 1
        if mode_is_z:
            return xbox_state((0.0, -1.0 if error[2] > 0 else 1.0))
        # SDL: stick up (y -1) drives +x, stick left (x -1) drives +y (vosa.joystick's default layout).
        return xbox_state((-error[1] / horizontal, -error[0] / horizontal))
