"""The simulated Gen3 7-DoF behind the fake Kortex API (test code, not part of the real API).

Tests register robots by IP (``add_robot``), inject a clock, and read back ``robot.calls``: every request the
production code sent, in order, as ``(time_s, method, payload_dict)``. The arm's kinematics is the Gen3 7-DoF
Denavit-Hartenberg table from Kinova's user guide (independent of the URDF chain in ``study/worlds/gen3.py``).
Twists in the base frame move the tool point by damped least squares on the geometric Jacobian; a saved action
moves the joints at ``action_speed_deg_s`` and ends with ACTION_END; ``Stop`` or a twist during an action aborts
it with ACTION_ABORT. Notifications reach the subscribers on another thread after ``notification_delay_s``, as
the real router delivers them. Faults (``inject_fault``) make motion requests fail until ``ClearFaults``.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from kortex_api.Exceptions.KServerException import KServerException

# Kinova's factory named joint-angle actions (degrees).
NAMED_ACTIONS_DEG = {
    "Home": (0.0, 15.0, 180.0, 230.0, 0.0, 55.0, 90.0),
    "Retract": (0.0, 340.0, 180.0, 214.0, 0.0, 310.0, 90.0),
    "Packaging": (0.0, 330.0, 180.0, 212.0, 0.0, 245.0, 90.0),
    "Zero": (0.0,) * 7,
}

# Gen3 7-DoF DH table (Kinova user guide): (alpha rad, a m, d m, theta offset rad); base frame flipped about x.
_PI = math.pi
DH = (
    (_PI / 2, 0.0, -(0.1564 + 0.1284), 0.0),
    (_PI / 2, 0.0, -(0.0054 + 0.0064), _PI),
    (_PI / 2, 0.0, -(0.2104 + 0.2104), _PI),
    (_PI / 2, 0.0, -(0.0064 + 0.0064), _PI),
    (_PI / 2, 0.0, -(0.2084 + 0.1059), _PI),
    (_PI / 2, 0.0, 0.0, _PI),
    (_PI, 0.0, -(0.1059 + 0.0615), _PI),
)
_BASE = np.diag([1.0, -1.0, -1.0, 1.0])


def _dh(alpha: float, a: float, d: float, theta: float) -> np.ndarray:
    ca, sa, ct, st = math.cos(alpha), math.sin(alpha), math.cos(theta), math.sin(theta)
    return np.array([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0, sa, ca, d], [0, 0, 0, 1]])


def dh_frames(q: np.ndarray) -> list[np.ndarray]:
    """base_T_frame_i for i = 0 (before joint 1) .. 7 (the flange)."""
    t = _BASE.copy()
    frames = [t]
    for (alpha, a, d, offset), qi in zip(DH, q, strict=True):
        t = t @ _dh(alpha, a, d, float(qi) + offset)
        frames.append(t)
    return frames


def dh_forward_kinematics(q: np.ndarray) -> np.ndarray:
    """base_T_flange for joint angles q (7,) radians."""
    return dh_frames(q)[-1]


def pose_matrix(x: float, y: float, z: float, tx: float, ty: float, tz: float) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = Rotation.from_euler("xyz", [tx, ty, tz], degrees=True).as_matrix()
    t[:3, 3] = (x, y, z)
    return t


class FakeGen3:
    """One simulated arm (see the module docstring). Angles are stored in radians, reported in degrees."""

    def __init__(
        self,
        ip: str = "192.168.1.10",
        username: str = "admin",
        password: str = "admin",
        clock: Callable[[], float] = time.monotonic,
        q_deg: tuple[float, ...] = NAMED_ACTIONS_DEG["Retract"],
        tool_transform: tuple[float, ...] = (0.0, 0.0, 0.12, 0.0, 0.0, 0.0),
        serial: str = "FAKE-GEN3-0001",
        firmware_version: int = 0x00020502,
        action_speed_deg_s: float = 30.0,
        gripper_speed_per_s: float = 2.0,
    ) -> None:
        self.ip, self.username, self.password = ip, username, password
        self.clock = clock
        self.q = np.radians(np.array(q_deg, dtype=float))
        self.tool = pose_matrix(*tool_transform)
        self.tool_transform = tool_transform
        self.serial, self.firmware_version = serial, firmware_version
        self.action_speed = math.radians(action_speed_deg_s)
        self.gripper_speed = gripper_speed_per_s
        self.gripper = 0.0
        self.gripper_target = 0.0
        self.linear = np.zeros(3)
        self.angular_deg = np.zeros(3)
        self.action: tuple[int, np.ndarray] | None = None
        self.arm_state = "ARMSTATE_SERVOING_READY"
        self.servoing_mode = 2
        self.sessions_open = 0
        self.sessions_closed = 0
        self.session_info: dict[str, Any] | None = None
        self.subscribers: dict[int, Callable[[Any], None]] = {}
        self.calls: list[tuple[float, str, dict[str, Any]]] = []
        self.fail: dict[str, Exception] = {}
        self.feedback_delay_s = 0.0
        self._t = clock()
        self._lock = threading.RLock()
        self._pending: list[Any] = []
        self._next_id = 100
        self.notification_delay_s = 0.005
        self._outbox: queue.Queue[tuple[float, Any]] = queue.Queue()
        self._courier: threading.Thread | None = None

    # -- bookkeeping --------------------------------------------------------------------------------------
    def record(self, method: str, payload: dict[str, Any] | None = None) -> None:
        with self._lock:
            self.advance()
            self.calls.append((self.clock(), method, payload or {}))
            failure = self.fail.pop(method, None)
        self.flush_notifications()
        if failure is not None:
            raise failure

    def names(self) -> list[str]:
        return [c[1] for c in self.calls]

    def require_session(self) -> None:
        if self.session_info is None:
            raise KServerException(1, 12, "no active session")

    def tool_pose(self) -> np.ndarray:
        return dh_forward_kinematics(self.q) @ self.tool

    def inject_fault(self) -> None:
        with self._lock:
            self.advance()
            self.arm_state = "ARMSTATE_IN_FAULT"
            self.linear[:] = 0.0
            self.angular_deg[:] = 0.0
            if self.action is not None:
                self._end_action("ACTION_ABORT", abort_details=22)
        self.flush_notifications()

    # -- motion ---------------------------------------------------------------------------------------------
    def advance(self) -> None:
        """Integrate the motion from the last call to now (substeps of at most 20 ms)."""
        with self._lock:
            now = self.clock()
            dt_total = max(0.0, now - self._t)
            self._t = now
            steps = max(1, math.ceil(dt_total / 0.02)) if dt_total > 0 else 0
            for _ in range(steps):
                self._substep(dt_total / steps)

    def _substep(self, dt: float) -> None:
        g = self.gripper_target - self.gripper
        self.gripper += math.copysign(min(abs(g), self.gripper_speed * dt), g)
        if self.action is not None:
            _, target = self.action
            err = (target - self.q + math.pi) % (2 * math.pi) - math.pi
            step = np.clip(err, -self.action_speed * dt, self.action_speed * dt)
            self.q = self.q + step
            if np.all(np.abs(err - step) < 1e-6):
                self.q = target.copy()
                self._end_action("ACTION_END")
            return
        if not np.any(self.linear) and not np.any(self.angular_deg):
            return
        frames = dh_frames(self.q)
        p = (frames[-1] @ self.tool)[:3, 3]
        stacked = np.stack(frames[:7])
        z, o = stacked[:, :3, 2], stacked[:, :3, 3]
        jac = np.vstack([np.cross(z, p - o).T, z.T])
        twist = np.concatenate([self.linear, np.radians(self.angular_deg)])
        damping = 1e-4
        qdot = jac.T @ np.linalg.solve(jac @ jac.T + damping * np.eye(6), twist)
        self.q = self.q + qdot * dt

    def start_action(self, identifier: int, name: str) -> None:
        if self.arm_state == "ARMSTATE_IN_FAULT":
            raise KServerException(3, 22, "robot in fault")
        self.linear[:] = 0.0
        self.angular_deg[:] = 0.0
        self.action = (identifier, np.radians(np.array(NAMED_ACTIONS_DEG[name], dtype=float)))
        self._notify("ACTION_START", identifier)

    def stop(self) -> None:
        self.linear[:] = 0.0
        self.angular_deg[:] = 0.0
        if self.action is not None:
            self._end_action("ACTION_ABORT", abort_details=0)

    def _end_action(self, event: str, abort_details: int = 0) -> None:
        assert self.action is not None
        identifier, _ = self.action
        self.action = None
        self._notify(event, identifier, abort_details)

    def _notify(self, event: str, identifier: int, abort_details: int = 0) -> None:
        from kortex_api.autogen.messages import Base_pb2

        n = Base_pb2.ActionNotification(action_event=Base_pb2.ActionEvent.Value(event), abort_details=abort_details)
        n.handle.identifier = identifier
        n.handle.action_type = Base_pb2.REACH_JOINT_ANGLES
        self._pending.append(n)

    def flush_notifications(self) -> None:
        """Hand the notifications raised so far to the router's thread: like the real API, they reach the
        subscribers on another thread, in order, ``notification_delay_s`` (real seconds) after the request that
        caused them, so a caller may already have sent its next request when they arrive."""
        with self._lock:
            pending, self._pending = self._pending, []
            if pending and self._courier is None:
                self._courier = threading.Thread(target=self._deliver, name=f"fake-router-{self.ip}", daemon=True)
                self._courier.start()
        for n in pending:
            self._outbox.put((time.monotonic() + self.notification_delay_s, n))

    def _deliver(self) -> None:
        while True:
            due, n = self._outbox.get()
            time.sleep(max(0.0, due - time.monotonic()))
            with self._lock:
                callbacks = list(self.subscribers.values())
            for cb in callbacks:
                cb(n)
            self._outbox.task_done()

    def wait_notifications(self, timeout_s: float = 5.0) -> None:
        """Block until every notification handed over so far was delivered (tests)."""
        deadline = time.monotonic() + timeout_s
        while self._outbox.unfinished_tasks and time.monotonic() < deadline:
            time.sleep(0.001)

    def new_id(self) -> int:
        self._next_id += 1
        return self._next_id


ROBOTS: dict[str, FakeGen3] = {}


def add_robot(robot: FakeGen3) -> FakeGen3:
    ROBOTS[robot.ip] = robot
    return robot


def clear() -> None:
    ROBOTS.clear()
