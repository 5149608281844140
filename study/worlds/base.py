"""The world interface: one small contract for the simulation and the real robot.

The trial loop talks only to this interface and cannot tell the worlds apart::

    obs = world.reset(scene, seed=7, time_limit_s=300.0)   # the task's scene, arm at the sensing pose
    while world.status().state is TaskState.RUNNING:
        obs = world.step(WorldCommand(velocity=v, gripper=GripperCommand.CLOSE), want_frame=True)
    world.stop()                               # always, also on exceptions and Ctrl-C

Units: metres, seconds, metres per second; positions and velocities in the robot's base frame (z up).
``step`` applies the command for one control period (1 / control_rate_hz seconds) and returns the
observation at its end: the simulation advances its physics by that much simulated time; the hardware
sends the twist and waits for the next tick of the wall clock. ``Observation.time`` is the world's clock.
"""

from __future__ import annotations

import abc
import enum
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from vosa.camera import RGBDFrame
from vosa.joystick import GripperAction

if TYPE_CHECKING:
    # study.scenes imports study.worlds.gen3, which imports this package: names for the annotations only.
    from study.scenes import Scene
    from study.worlds.task_judge import GroundTruth

# The gripper command of a tick is the same open / close / nothing the human and the policies speak.
GripperCommand = GripperAction


class TaskState(enum.Enum):
    RUNNING = "running"
    SUCCESS = "success"
    FAILURE = "failure"


@dataclass(frozen=True)
class TaskStatus:
    """The task's outcome so far; ``reason`` explains a failure (e.g. "tipped: soup_can 62 deg")."""

    state: TaskState
    reason: str = ""


@dataclass(frozen=True)
class WorldCommand:
    """One tick's command.

    velocity: (3,) m/s, end-effector linear velocity in the base frame (orientation is held by the world);
    the world caps its norm at its speed limit. gripper: open / close / nothing. go_home: start the motion
    to the sensing pose (the caller decides when that is allowed); while homing, ``velocity`` is ignored
    until ``Observation.homing`` is False again.
    """

    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    gripper: GripperAction = GripperAction.NONE
    go_home: bool = False


@dataclass(frozen=True, eq=False)
class Observation:
    """What the world shows the trial loop after a tick.

    time: seconds on the world's clock since reset. ee_position: (3,) metres, tool centre point in the base
    frame. ee_orientation: (4,) quaternion x, y, z, w. gripper_closed: the last gripper command was close.
    homing: a go-home motion is in progress. frame: the wrist camera's RGB-D frame when one was asked for.
    joint_positions: (7,) radians.
    """

    time: float
    ee_position: np.ndarray
    ee_orientation: np.ndarray
    gripper_closed: bool
    homing: bool = False
    frame: RGBDFrame | None = None
    joint_positions: np.ndarray = field(default_factory=lambda: np.zeros(7))


class WorldInterrupted(Exception):
    """The attempt cannot go on for a reason that is not the participant's: the arm faulted, its emergency stop was
    pressed, another session took control, the link to the arm or the camera was lost.

    Raised by a world's ``reset`` or ``step`` after it stopped the arm. The trial loop ends the attempt as
    ``interrupted`` (kept, and repeated when the session resumes); ``str(exc)`` is one line for the experimenter
    saying what happened and what to do.
    """


class World(abc.ABC):
    """A robot arm with a wrist camera on a table (simulated or real)."""

    control_rate_hz: float

    @abc.abstractmethod
    def reset(self, scene: Scene, *, seed: int | None = None, time_limit_s: float | None = None) -> Observation:
        """Lay out ``scene``, put the arm at its sensing pose, restart the clock (``Observation.time`` 0 s).

        seed: the attempt's random seed (sensor noise in simulation; None: the world's own). time_limit_s: the
        attempt's limit in seconds on the world's clock, from the protocol; a world that ends attempts itself
        (the simulation) must not end one before it, a world that does not (the robot) may ignore it, since the
        trial loop enforces the limit too. None: the world's own default (the scene's ``time_limit_s``).
        """

    @abc.abstractmethod
    def step(self, command: WorldCommand, want_frame: bool = False) -> Observation:
        """Apply ``command`` for one control period; render a camera frame only when ``want_frame``."""

    @abc.abstractmethod
    def status(self) -> TaskStatus:
        """Success, failure (with reason) or still running, for the scene given to ``reset``."""

    @abc.abstractmethod
    def stop(self) -> None:
        """Zero velocity now. Idempotent; safe to call from any exit path, before anything else."""

    def ground_truth(self) -> GroundTruth | None:
        """The objects' true poses when the world knows them (the simulation), else None (the real robot, which
        sees the table only through its camera). The trial loop hands it to ``InputDevice.observe``."""
        return None

    def close(self) -> None:
        """Release the world's resources (physics server, robot session). Calls ``stop`` first."""
        self.stop()

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
