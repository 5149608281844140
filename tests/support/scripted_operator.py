"""A scripted operator for worlds: drives a scene's targets through the ``World`` interface alone.

It reads only the ``Observation`` and the scene file (the objects' known start positions and the roommate's
published schedule), never the simulator's ground truth, so it runs unchanged on any world. Used by the
world tests and the simulation benchmark to run whole attempts; it is not the simulated participant (that
one drives the joystick through the assistance policies).

Motion, with the gripper held level and pointing along +x (the authors' orientation): straight segments at
``speed_m_s`` (5 cm/s, the study's end-effector speed). To the pre-grasp point in front of the object (its
grasp height, ``APPROACH_STANDOFF_M`` plus its half depth short of it in x), forward until the object
stands between the fingers (the TCP at its centre), close, lift to the carrying height, across to above the
placement, down to the release height, open, then the world's return to the sensing pose (the authors'
back-off, then the joint move). Grasp-only targets are lifted ``lift_m`` + 3 cm.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from study.scenes import Scene
from study.worlds.base import GripperCommand, Observation, WorldCommand

# Clearances (m). The fingertips reach 2 cm beyond the TCP along +x: at the pre-grasp point they stand
# APPROACH_STANDOFF_M - 2 cm in front of the object's front face. A carried object's bottom clears the
# placement's surface by CARRY_CLEARANCE_M on the way and by RELEASE_CLEARANCE_M when let go.
APPROACH_STANDOFF_M = 0.06
CARRY_CLEARANCE_M = 0.03
RELEASE_CLEARANCE_M = 0.01


@dataclass
class _Step:
    kind: str  # "move" | "close" | "open" | "home" | "wait"
    goal: np.ndarray = field(default_factory=lambda: np.zeros(3))
    ticks: int = 0


class ScriptedOperator:
    """Produces one ``WorldCommand`` per tick from observations, pursuing ``scene.targets`` in order.

    speed_m_s: cruising speed; near a waypoint the speed falls off (proportional, ``gain`` 1/s) so that the
    TCP stops within ``tolerance_m``. ``done`` becomes True when every target has been handled.
    """

    def __init__(self, scene: Scene, speed_m_s: float = 0.05, gain: float = 2.0, tolerance_m: float = 0.002) -> None:
        self.scene = scene
        self.speed = speed_m_s
        self.gain = gain
        self.tolerance = tolerance_m
        self._target = 0
        self._plan: list[_Step] = []
        self._home_sent = False
        self.done = False

    def _object_xy(self, name: str, time: float) -> np.ndarray | None:
        """Where the scene says ``name`` stands at ``time`` (None: the roommate has not brought it yet)."""
        obj = self.scene.object(name)
        xy = obj.position.copy() if obj.present else None
        for ev in self.scene.roommate:
            if ev.object == name and ev.time_s <= time:
                xy = ev.position.copy()
        return xy

    def _plan_target(self, obs: Observation) -> bool:
        tgt = self.scene.targets[self._target]
        xy = self._object_xy(tgt.object, obs.time)
        # Wait for a later roommate move of this object too, so the grasp goes to where it will be.
        pending = [ev for ev in self.scene.roommate if ev.object == tgt.object and ev.time_s > obs.time]
        if xy is None or pending:
            self._plan = [_Step("wait", ticks=1)]
            return False
        obj = self.scene.object(tgt.object)
        th = self.scene.table.height
        grasp = np.array([xy[0], xy[1], th + obj.grasp_height])
        depth = float(obj.size[0]) / 2.0  # half the object's depth along x (upright, square or round)
        pre_grasp = grasp - np.array([APPROACH_STANDOFF_M + depth, 0.0, 0.0])
        plan = [
            _Step("move", pre_grasp),
            _Step("move", grasp),
            _Step("close"),
            _Step("wait", ticks=3),
        ]
        if tgt.placement:
            pl = self.scene.placement(tgt.placement)
            surface = self.scene.placement_surface(pl)
            release_z = surface + obj.grasp_height + RELEASE_CLEARANCE_M
            carry_z = surface + obj.grasp_height + CARRY_CLEARANCE_M
            plan += [
                _Step("move", np.array([xy[0], xy[1], carry_z])),
                _Step("move", np.array([pl.position[0], pl.position[1], carry_z])),
                _Step("move", np.array([pl.position[0], pl.position[1], release_z])),
                _Step("open"),
                _Step("wait", ticks=5),
                _Step("home"),
            ]
        else:
            plan += [_Step("move", grasp + np.array([0.0, 0.0, self.scene.success.lift_m + 0.03]))]
        self._plan = plan
        return True

    def command(self, obs: Observation) -> WorldCommand:
        """The command for this tick, given the latest observation."""
        while True:
            if self.done:
                return WorldCommand()
            if not self._plan:
                if self._target >= len(self.scene.targets):
                    self.done = True
                    continue
                if self._plan_target(obs):
                    self._target += 1
            step = self._plan[0]
            if step.kind == "move":
                d = step.goal - obs.ee_position
                dist = float(np.linalg.norm(d))
                if dist <= self.tolerance:
                    self._plan.pop(0)
                    continue
                speed = min(self.speed, self.gain * dist)
                return WorldCommand(velocity=d / dist * speed)
            if step.kind == "wait":
                step.ticks -= 1
                if step.ticks <= 0:
                    self._plan.pop(0)
                return WorldCommand()
            if step.kind in ("close", "open"):
                self._plan.pop(0)
                g = GripperCommand.CLOSE if step.kind == "close" else GripperCommand.OPEN
                return WorldCommand(gripper=g)
            # home: send go_home once, then wait until the world reports the motion finished.
            if not self._home_sent:
                self._home_sent = True
                return WorldCommand(go_home=True)
            if obs.homing:
                return WorldCommand()
            self._home_sent = False
            self._plan.pop(0)
