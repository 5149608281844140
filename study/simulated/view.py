"""What the simulated participant sees: a delayed view of the arm and the table, and its clock.

``DelayedView`` keeps the snapshots of the last moments (the end effector, the gripper, the return, the objects,
and what its own stick asked for at each tick). It acts on the newest snapshot at least its reaction time old
(``delayed``), judges the arm's velocity over ``VELOCITY_WINDOW_S`` (``velocity``) and extrapolates where the end
effector is now by its anticipation (``perceived_ee``).

Units: seconds on the world's clock; metres and m/s in the robot's base frame.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

VELOCITY_WINDOW_S = 0.2  # s over which it judges the arm's velocity
KEEP_EXTRA_S = 0.5  # s of snapshots kept beyond what the delay and the velocity estimate need


@dataclass
class Clock:
    """The attempt's clock as the operator knows it. now: s, the world's clock at the last observation or
    read. first: s, the first observation's time (None before it)."""

    now: float = 0.0
    first: float | None = None


@dataclass(frozen=True, eq=False)
class Snapshot:
    """What the operator saw at one tick, and what it was doing then."""

    time: float
    ee: np.ndarray
    gripper_closed: bool
    homing: bool
    objects: dict[str, np.ndarray]
    command: np.ndarray  # (3,) base-frame direction it was pushing at that tick (zero: hands off)


class DelayedView:
    """The snapshots it has seen (oldest first) and its reaction time ``reaction_time_s`` (s)."""

    def __init__(self, reaction_time_s: float) -> None:
        self.reaction_time_s = reaction_time_s
        self.history: deque[Snapshot] = deque()
        # The last velocity judged and the snapshot it was judged around: a tick judges the same delayed
        # snapshot several times, and only a new snapshot changes what ``before`` finds.
        self._velocity: tuple[Snapshot, np.ndarray] | None = None
        self._window_start: tuple[Snapshot, Snapshot | None] | None = None

    def add(self, snap: Snapshot) -> None:
        """See ``snap`` (this tick). A clock that went back (the world was reset) starts the view afresh; the
        same tick shown twice keeps the newer view; what the delay and the velocity no longer need is dropped."""
        t = snap.time
        self._velocity = self._window_start = None
        if self.history and t < self.history[-1].time - 1e-9:
            self.history.clear()
        if self.history and abs(t - self.history[-1].time) < 1e-9:
            self.history.pop()
        self.history.append(snap)
        horizon = self.reaction_time_s + VELOCITY_WINDOW_S + KEEP_EXTRA_S
        while len(self.history) > 2 and self.history[1].time < t - horizon:
            self.history.popleft()

    def tick_s(self) -> float:
        """s between the last two snapshots (at least 1 ms; 0.1 s before there are two)."""
        if len(self.history) >= 2:
            return max(1e-3, self.history[-1].time - self.history[-2].time)
        return 0.1

    def delayed(self, now: float) -> Snapshot | None:
        """The newest snapshot at least ``reaction_time_s`` older than ``now`` (the oldest one early on)."""
        if not self.history:
            return None
        cutoff = now - self.reaction_time_s + 1e-9
        chosen = self.history[0]
        for snap in self.history:
            if snap.time <= cutoff:
                chosen = snap
            else:
                break
        return chosen

    def before(self, t: float) -> Snapshot | None:
        """The newest snapshot at or before ``t`` (None if there is none)."""
        chosen = None
        for s in self.history:
            if s.time <= t + 1e-9:
                chosen = s
            else:
                break
        return chosen

    def window_start(self, snap: Snapshot) -> Snapshot | None:
        """The snapshot VELOCITY_WINDOW_S before ``snap`` (``before``), the start of the window its velocity is
        judged over; kept for the snapshot (the tick asks for it more than once)."""
        cached = self._window_start
        if cached is not None and cached[0] is snap:
            return cached[1]
        earlier = self.before(snap.time - VELOCITY_WINDOW_S)
        self._window_start = (snap, earlier)
        return earlier

    def velocity(self, snap: Snapshot) -> np.ndarray:
        """(3,) m/s: the arm's velocity around ``snap`` as the operator judges it (over VELOCITY_WINDOW_S).
        Read-only (it is shared by the tick's judgements)."""
        cached = self._velocity
        if cached is not None and cached[0] is snap:
            return cached[1]
        earlier = self.window_start(snap)
        if earlier is None or snap.time - earlier.time <= 1e-9:
            velocity = np.zeros(3)
        else:
            velocity = (snap.ee - earlier.ee) / (snap.time - earlier.time)
        velocity.setflags(write=False)
        self._velocity = (snap, velocity)
        return velocity

    def perceived_ee(self, snap: Snapshot, now: float, anticipation: float) -> np.ndarray:
        """Where it believes the end effector is at ``now``: ``snap`` extrapolated by ``anticipation`` (the
        fraction of its delay it anticipates the arm's motion over)."""
        # snap.ee + v * dt * anticipation element by element on floats: numpy's operations, in its order.
        dt = now - snap.time
        (x, y, z), (vx, vy, vz) = snap.ee.tolist(), self.velocity(snap).tolist()
        return np.array((x + vx * dt * anticipation, y + vy * dt * anticipation, z + vz * dt * anticipation))
