"""The simulated Gen3 7-DoF behind the fake Kortex API (test code, not part of the real API).

Tests register robots by IP (``add_robot``), inject a clock, and read back ``robot.calls``: every request the
production code sent, in order, as ``(time_s, method, payload_dict)``. The arm's kinematics is the Gen3 7-DoF
Denavit-Hartenberg table from Kinova's user guide (independent of the URDF chain in ``study/worlds/gen3.py``).
Twists in the base frame move the tool point by damped least squares on the geometric Jacobian, reached with
at most ``joint_accel_rad_s2`` per joint (so ``Stop`` decelerates, it does not halt at once) and held inside the
Gen3's joint limits; a joint-angle action (saved, or sent with ``ExecuteAction``) moves the joints at
``action_speed_deg_s`` and ends with ACTION_END; ``Stop`` or a twist during an action aborts it with ACTION_ABORT;
an action started while a joint still turns faster than ``still_rad_s`` is refused with ACTION_ABORT /
CONTROL_WRONG_STARTING_SPEED, as the arm does. Notifications reach the subscribers on another thread after
``notification_delay_s``, as the real router delivers them.

Strict like the arm (issue 23): ``ClearFaults`` leaves the fault only ``clear_faults_delay_s`` later (motion is
refused until then), and not while the emergency stop is pressed; ``SetServoingMode`` and ``ClearFaults`` take
``call_delays_s`` on the injected sleep; faults come on their own (``fault_at``); the emergency stop
(``press_estop`` / ``release_estop``) faults the arm with Kortex's EMERGENCY_STOP_ACTIVATED bit in the feedback's
``fault_bank_a``; another session can take control (``take_control``: motion answers SESSION_NOT_IN_CONTROL); the
link can be lost (``lose_link``: every request waits out its time-out, then raises ``KClientException``, and the
arm stops after the session's connection-inactivity time-out); one request can hang until released (``hang``).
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

from kortex_api.Exceptions.KClientException import KClientException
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
# Gen3 7-DoF joint limits (Kinova's description): joints 2, 4 and 6 are bounded, the others turn freely.
JOINT_LIMITS_RAD = {1: 2.41, 3: 2.66, 5: 2.23}
# Kortex numbers: SubErrorCodes and Base.SafetyIdentifier (Kinova's API reference).
ROBOT_IN_FAULT, ROBOT_IN_EMERGENCY_STOP, CONTROL_JOINT_POSITION_LIMIT = 22, 25, 65
WRONG_SERVOING_MODE, CONTROL_WRONG_STARTING_SPEED, SESSION_NOT_IN_CONTROL, METHOD_TIMEOUT = 75, 76, 130, 131
EMERGENCY_STOP_ACTIVATED = 0x800000
ERROR_PROTOCOL_CLIENT, ERROR_DEVICE = 2, 3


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
        sleep: Callable[[float], None] | None = None,
        q_deg: tuple[float, ...] = NAMED_ACTIONS_DEG["Retract"],
        tool_transform: tuple[float, ...] = (0.0, 0.0, 0.12, 0.0, 0.0, 0.0),
        serial: str = "FAKE-GEN3-0001",
        firmware_version: int = 0x00020502,
        action_speed_deg_s: float = 30.0,
        gripper_speed_per_s: float = 2.0,
    ) -> None:
        self.ip, self.username, self.password = ip, username, password
        self.clock = clock
        self.sleep = sleep
        self.q = np.radians(np.array(q_deg, dtype=float))
        self.tool = pose_matrix(*tool_transform)
        self.tool_transform = tool_transform
        self.serial, self.firmware_version = serial, firmware_version
        self.action_speed = math.radians(action_speed_deg_s)
        self.gripper_speed = gripper_speed_per_s
        self.gripper = 0.0
        self.gripper_target = 0.0
        self.linear = np.zeros(3)
        self.qdot = np.zeros(7)
        self.joint_accel = 2.0
        self.still_rad_s = 0.01
        self.history: list[tuple[float, np.ndarray]] = []
        self.clear_faults_delay_s = 2.5
        self.call_delays_s = {"ClearFaults": 0.05, "SetServoingMode": 0.1}
        self.estop = False
        self.fault_bank_a = 0
        self._ready_at: float | None = None
        self._faults_due: list[tuple[float, bool]] = []
        self.control_taken = False
        self.link_lost_at: float | None = None
        self._hangs: dict[str, threading.Event] = {}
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
    def record(self, method: str, payload: dict[str, Any] | None = None, options: Any = None) -> None:
        hang = self._hangs.pop(method, None)
        if hang is not None:
            hang.wait(5.0)  # real time: the caller's thread is blocked inside the request
        if self.link_lost_at is not None:
            timeout_ms = getattr(options, "timeout_ms", 10000) if options is not None else 10000
            self.wait(timeout_ms / 1000.0)
            with self._lock:
                self.calls.append((self.clock(), f"{method} (timed out)", payload or {}))
            raise KClientException(ERROR_PROTOCOL_CLIENT, METHOD_TIMEOUT, f"{method}: no answer within {timeout_ms} ms")
        delay = self.call_delays_s.get(method, 0.0)
        if delay:
            self.wait(delay)
        with self._lock:
            self.advance()
            self.calls.append((self.clock(), method, payload or {}))
            failure = self.fail.pop(method, None)
        self.flush_notifications()
        if failure is not None:
            raise failure

    def wait(self, seconds: float) -> None:
        """The time a request takes, on the injected sleep (the fake clock in the tests)."""
        if self.sleep is not None:
            self.sleep(seconds)

    def hang(self, method: str) -> threading.Event:
        """The next ``method`` request blocks (real time) until the returned event is set."""
        event = threading.Event()
        self._hangs[method] = event
        return event

    def check_motion(self) -> None:
        """The arm's refusals of a motion request: another session in control, a fault, a fault still clearing."""
        if self.control_taken:
            raise KServerException(ERROR_DEVICE, SESSION_NOT_IN_CONTROL, "session not in control")
        if self.arm_state == "ARMSTATE_IN_FAULT":
            sub = ROBOT_IN_EMERGENCY_STOP if self.estop else ROBOT_IN_FAULT
            raise KServerException(ERROR_DEVICE, sub, "robot in fault: clear the faults first")

    def take_control(self) -> None:
        """Another session (the web app, a second program) takes control of the arm."""
        self.control_taken = True

    def lose_link(self) -> None:
        """The Ethernet link goes down (cable pulled, arm powered off)."""
        with self._lock:
            self.advance()
            self.link_lost_at = self.clock()

    def clear_faults(self) -> None:
        """ClearFaults: the fault state ends ``clear_faults_delay_s`` later, unless the emergency stop is pressed."""
        if self.arm_state == "ARMSTATE_IN_FAULT" and not self.estop:
            self._ready_at = self.clock() + self.clear_faults_delay_s

    def fault_at(self, t: float, estop: bool = False) -> None:
        """A fault (or the emergency stop) of the arm's own at clock time ``t``."""
        self._faults_due.append((t, estop))

    def press_estop(self) -> None:
        self.inject_fault(estop=True)

    def release_estop(self) -> None:
        with self._lock:
            self.estop = False
            self.fault_bank_a &= ~EMERGENCY_STOP_ACTIVATED

    def names(self) -> list[str]:
        return [c[1] for c in self.calls]

    def require_session(self) -> None:
        if self.session_info is None:
            raise KServerException(1, 12, "no active session")

    def tool_pose(self) -> np.ndarray:
        return dh_forward_kinematics(self.q) @ self.tool

    def inject_fault(self, estop: bool = False) -> None:
        with self._lock:
            self.advance()
            self._fault(estop)
        self.flush_notifications()

    def _fault(self, estop: bool) -> None:
        self.arm_state = "ARMSTATE_IN_FAULT"
        self._ready_at = None
        self.estop = self.estop or estop
        if estop:
            self.fault_bank_a |= EMERGENCY_STOP_ACTIVATED
        self.linear[:] = 0.0
        self.angular_deg[:] = 0.0
        self.qdot[:] = 0.0  # the brakes hold the joints
        if self.action is not None:
            self._end_action("ACTION_ABORT", abort_details=ROBOT_IN_EMERGENCY_STOP if estop else ROBOT_IN_FAULT)

    # -- motion ---------------------------------------------------------------------------------------------
    def advance(self) -> None:
        """Integrate the motion from the last call to now (substeps of at most 20 ms)."""
        with self._lock:
            now = self.clock()
            dt_total = max(0.0, now - self._t)
            start = self._t
            self._t = now
            steps = max(1, math.ceil(dt_total / 0.02)) if dt_total > 0 else 0
            for i in range(steps):
                t = start + (i + 1) * dt_total / steps
                self._events(t)
                self._substep(dt_total / steps)
                self.history.append((t, self.q.copy()))
            del self.history[:-2000]

    def _events(self, t: float) -> None:
        for due in [f for f in self._faults_due if f[0] <= t]:
            self._faults_due.remove(due)
            self._fault(due[1])
        if self._ready_at is not None and t >= self._ready_at:
            self._ready_at = None
            self.arm_state = "ARMSTATE_SERVOING_READY"
        if self.link_lost_at is not None and t - self.link_lost_at > self._inactivity_s():
            self.linear[:] = 0.0  # the arm stops by itself when the session's connection times out
            self.angular_deg[:] = 0.0

    def _inactivity_s(self) -> float:
        info = self.session_info or {}
        return float(info.get("connection_inactivity_timeout", 2000)) / 1000.0

    def q_at(self, t: float) -> np.ndarray:
        """The joint angles (rad) at clock time ``t``, interpolated in the motion's history (tests)."""
        times = np.array([h[0] for h in self.history])
        qs = np.array([h[1] for h in self.history])
        return np.array([np.interp(t, times, qs[:, j]) for j in range(7)])

    def _substep(self, dt: float) -> None:
        g = self.gripper_target - self.gripper
        self.gripper += math.copysign(min(abs(g), self.gripper_speed * dt), g)
        if self.action is not None:
            _, target = self.action
            err = (target - self.q + math.pi) % (2 * math.pi) - math.pi
            step = np.clip(err, -self.action_speed * dt, self.action_speed * dt)
            self.q = self.q + step
            self.qdot = step / dt
            if np.all(np.abs(err - step) < 1e-6):
                self.q = target.copy()
                self.qdot[:] = 0.0
                self._end_action("ACTION_END")
            return
        wanted = np.zeros(7)
        if np.any(self.linear) or np.any(self.angular_deg):
            frames = dh_frames(self.q)
            p = (frames[-1] @ self.tool)[:3, 3]
            stacked = np.stack(frames[:7])
            z, o = stacked[:, :3, 2], stacked[:, :3, 3]
            jac = np.vstack([np.cross(z, p - o).T, z.T])
            twist = np.concatenate([self.linear, np.radians(self.angular_deg)])
            damping = 1e-4
            wanted = jac.T @ np.linalg.solve(jac @ jac.T + damping * np.eye(6), twist)
        elif not np.any(self.qdot):
            return
        self.qdot = self.qdot + np.clip(wanted - self.qdot, -self.joint_accel * dt, self.joint_accel * dt)
        self.q = self.q + self.qdot * dt
        for j, limit in JOINT_LIMITS_RAD.items():
            wrapped = (self.q[j] + math.pi) % (2 * math.pi) - math.pi
            if abs(wrapped) > limit:  # the arm halts the joint at its limit
                self.q[j] = math.copysign(limit, wrapped)
                self.qdot[j] = 0.0

    def moving(self) -> bool:
        return bool(np.any(np.abs(self.qdot) > self.still_rad_s))

    def start_action(self, identifier: int, name: str) -> None:
        self.start_joint_move(identifier, NAMED_ACTIONS_DEG[name])

    def start_joint_move(self, identifier: int, target_deg: tuple[float, ...]) -> None:
        self.check_motion()
        self.linear[:] = 0.0
        self.angular_deg[:] = 0.0
        target = (np.radians(np.array(target_deg, dtype=float)) + math.pi) % (2 * math.pi) - math.pi
        if any(abs(target[j]) > limit for j, limit in JOINT_LIMITS_RAD.items()):
            self._notify("ACTION_PREPROCESS_ABORT", identifier, CONTROL_JOINT_POSITION_LIMIT)
            return
        if self.moving():
            # The arm plans from rest: a joint move started while the arm still slows down is refused.
            self._notify("ACTION_ABORT", identifier, CONTROL_WRONG_STARTING_SPEED)
            return
        self.action = (identifier, target)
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
