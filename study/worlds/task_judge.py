"""The task judge: success and failure of an attempt from the objects' states alone (no simulator).

``TaskJudge.judge`` reads the scene's rules and one snapshot of every object's state (``ObjectState``) and
says whether the attempt succeeded, failed (with the reason) or runs on. The simulation world calls it
every control tick with its privileged object states; it is pure, so tests run it on made-up states. What it
found for an object it keeps for that very state object while the state's arrays are read-only (the world's
states are, and an object standing still keeps its state from tick to tick), so a still object costs nothing.

Rules (the same for every world):
- success, ``all_on_placements`` / ``all_on_slots``: each named object resting, not held, upright within
  ``PLACED_TILT_DEG``, on a placement of its own (its centre within the placement's radius in x-y, its
  bottom within ``PLACED_TOLERANCE_M`` of the fixture's top);
- success, ``grasp_and_lift``: the object held and its centre ``lift_m`` above where it stood at the start;
- failure: an object tipped over (more than ``TIP_LIMIT_DEG`` from upright, not held), an object outside
  the scene's workspace box, or the time limit.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

import numpy as np

from study.scenes import Scene
from study.worlds.base import TaskState, TaskStatus
from vosa.arrays import norm

_T = TypeVar("_T")

TIP_LIMIT_DEG = 45.0
PLACED_TOLERANCE_M = 0.015
PLACED_TILT_DEG = 20.0


@dataclass(frozen=True, eq=False)
class ObjectState:
    """Privileged state of one object: position (3,) m (centre, base frame), orientation (4,) xyzw, tilt from
    upright in degrees, present (on the table; False until the roommate brings it), held by the gripper. The
    simulation's states have read-only arrays: one state serves every tick its object stands still."""

    name: str
    kind: str
    position: np.ndarray
    orientation: np.ndarray
    tilt_deg: float
    present: bool
    held: bool


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """The simulator's truth (tests, the oracle counter, the simulated operator): objects by name."""

    time: float
    objects: dict[str, ObjectState]
    held: str | None

    def positions(self, present_only: bool = True) -> dict[str, np.ndarray]:
        return {n: s.position for n, s in self.objects.items() if s.present or not present_only}


def tilt_from_quaternion(q: np.ndarray | tuple[float, ...]) -> float:
    """Degrees between a body's z axis, for orientation ``q`` (x, y, z, w), and the world's z axis."""
    x, y, z, w = (float(v) for v in q)
    n = x * x + y * y + z * z + w * w
    # The rotation matrix's (2, 2) entry: the body z axis's world z component.
    r22 = 1.0 - 2.0 * (x * x + y * y) / n
    return math.degrees(math.acos(max(-1.0, min(1.0, r22))))


class TaskJudge:
    """Decides one attempt in ``scene``; ``start_positions``: each object's centre (3,) m where it stood
    when the attempt began (or when the roommate last put it down), for the lift rule."""

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        # What the rules read of the scene every tick, looked up once: each placement's surface height (m),
        # each object's height (m), the workspace box's corners (m, as floats).
        self._surfaces = [scene.placement_surface(pl) for pl in scene.placements]
        self._heights = {o.name: o.height for o in scene.objects}
        self._workspace_min = tuple(float(v) for v in scene.workspace_min)
        self._workspace_max = tuple(float(v) for v in scene.workspace_max)
        # Per object: its last read-only state and what it gave (``_remembered``).
        self._placed: dict[str, tuple[ObjectState, list[int]]] = {}
        self._failed: dict[str, tuple[ObjectState, TaskStatus | None]] = {}

    def on_placement(self, state: ObjectState, placement_index: int) -> bool:
        """Whether ``state``'s object rests on placement ``placement_index`` (see the module docstring)."""
        if state.held or not state.tilt_deg <= PLACED_TILT_DEG:
            return False
        pl = self.scene.placements[placement_index]
        h = self._heights[state.name]
        resting = abs(state.position[2] - (self._surfaces[placement_index] + h / 2.0)) <= PLACED_TOLERANCE_M
        return bool(resting and norm(state.position[:2] - pl.position[:2]) <= pl.radius)

    def _remembered(self, memo: dict[str, tuple[ObjectState, _T]], state: ObjectState,
                    verdict: Callable[[ObjectState], _T]) -> _T:
        """``verdict(state)``, kept for the same ``state`` while it is that very object and its arrays are read-only
        (the world's states, reused while an object does not move; a state that could change is not kept)."""
        known = memo.get(state.name)
        if known is not None and known[0] is state:
            return known[1]
        out = verdict(state)
        if not (state.position.flags.writeable or state.orientation.flags.writeable):
            memo[state.name] = (state, out)
        return out

    def _placements_of(self, state: ObjectState) -> list[int]:
        """The placements (indices) ``state``'s object rests on."""
        return self._remembered(self._placed, state, lambda st: [
            i for i in range(len(self.scene.placements)) if self.on_placement(st, i)])

    def _failure_of(self, state: ObjectState) -> TaskStatus | None:
        """The failure ``state`` alone makes (out of the workspace, tipped), or None."""
        return self._remembered(self._failed, state, self._failure)

    def _failure(self, st: ObjectState) -> TaskStatus | None:
        if not st.present:
            return None
        lo, hi = self._workspace_min, self._workspace_max
        x, y, z = st.position.tolist()
        if x < lo[0] or y < lo[1] or z < lo[2] or x > hi[0] or y > hi[1] or z > hi[2]:
            where = ", ".join(f"{v:.2f}" for v in st.position)
            return TaskStatus(TaskState.FAILURE, f"out of workspace: {st.name} at ({where}) m")
        if not st.held and st.tilt_deg > TIP_LIMIT_DEG:
            return TaskStatus(TaskState.FAILURE, f"tipped: {st.name} {st.tilt_deg:.0f} deg")
        return None

    def succeeded(self, states: dict[str, ObjectState], start_positions: dict[str, np.ndarray]) -> bool:
        rule = self.scene.success
        if rule.rule == "grasp_and_lift":
            name = rule.objects[0]
            st = states[name]
            return st.held and st.position[2] >= start_positions[name][2] + rule.lift_m
        names = list(rule.objects)
        if not all(states[n].present for n in names):
            return False
        n_pl = len(self.scene.placements)
        ok = {n: self._placements_of(states[n]) for n in names}
        if not all(ok.values()):  # an object on no placement: no matching can succeed
            return False
        # Each object on its own placement: a matching of distinct placements (a handful at most).
        return any(
            all(assign[k] in ok[n] for k, n in enumerate(names))
            for assign in itertools.permutations(range(n_pl), len(names))
        )

    def judge(
        self,
        states: dict[str, ObjectState],
        start_positions: dict[str, np.ndarray],
        time_s: float,
        time_limit_s: float,
    ) -> TaskStatus:
        """Success, failure with its reason, or running, at simulated time ``time_s`` (seconds)."""
        if self.succeeded(states, start_positions):
            return TaskStatus(TaskState.SUCCESS)
        for st in states.values():
            failure = self._failure_of(st)
            if failure is not None:
                return failure
        if time_s >= time_limit_s - 1e-9:
            return TaskStatus(TaskState.FAILURE, f"time limit {time_limit_s:g} s reached")
        return TaskStatus(TaskState.RUNNING)
