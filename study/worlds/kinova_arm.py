"""The Kortex connection to a Kinova Gen3 (design 2.3): one call per thing the study needs.

TCP transport (port 10000) and router, a session with the credentials given (``KinovaConnection``: options or
the environment, never defaults in code), ``BaseClient`` for commands and ``BaseCyclicClient`` for feedback.
Twists are sent in the base frame (``CARTESIAN_REFERENCE_FRAME_BASE``): linear in m/s, angular in deg/s, the
API's units. Gripper position commands take 0 (open) .. 1 (closed). Named actions (``Home``) run with their
END / ABORT notification, and so does a joint-angle move sent whole (``start_joint_move``, Kortex's
ReachJointAngles). Faults are cleared with ``ClearFaults``, waited on until the arm reports it is ready.

Threads: the control loop sends the commands; the watchdog thread may send ``stop_motion`` at any moment. No lock
is shared between the two, so a Stop never waits behind a twist that hangs (a request in flight on a dying
link). The stops and the close use short time-outs, and once a request failed for a lost link the close sends
nothing more: it ends in about a second instead of waiting out every request's time-out.

``kortex_api`` is imported only when an arm connects (``load_kortex_api``), so the tests run this code unchanged
against a fake ``kortex_api``.
"""

from __future__ import annotations

import logging
import math
import os
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any

import numpy as np

from study.errors import UserError
from study.worlds.hardware_common import import_optional, kortex_pose_matrix

log = logging.getLogger(__name__)

ENV_IP = "VOSA_KINOVA_IP"
ENV_USERNAME = "VOSA_KINOVA_USERNAME"
ENV_PASSWORD = "VOSA_KINOVA_PASSWORD"
TCP_PORT = 10000

INSTALL_HINT = (
    "Kinova ships it as a wheel, not on PyPI: `pip install protobuf==3.20.3 deprecated` then "
    "`pip install kortex_api-2.6.0.post3-py3-none-any.whl --no-deps` (see docs/hardware.md)"
)


def load_kortex_api() -> SimpleNamespace:
    """The Kortex API classes and message modules this backend uses, or a one-line ``UserError`` to install it."""
    import_optional("kortex_api", INSTALL_HINT)

    def sub(name: str) -> Any:
        return import_optional(f"kortex_api.{name}", INSTALL_HINT)

    router = sub("RouterClient")
    return SimpleNamespace(
        TCPTransport=sub("TCPTransport").TCPTransport,
        RouterClient=router.RouterClient,
        RouterClientSendOptions=router.RouterClientSendOptions,
        SessionManager=sub("SessionManager").SessionManager,
        BaseClient=sub("autogen.client_stubs.BaseClientRpc").BaseClient,
        BaseCyclicClient=sub("autogen.client_stubs.BaseCyclicClientRpc").BaseCyclicClient,
        DeviceConfigClient=sub("autogen.client_stubs.DeviceConfigClientRpc").DeviceConfigClient,
        ControlConfigClient=sub("autogen.client_stubs.ControlConfigClientRpc").ControlConfigClient,
        Base_pb2=sub("autogen.messages.Base_pb2"),
        Common_pb2=sub("autogen.messages.Common_pb2"),
        Session_pb2=sub("autogen.messages.Session_pb2"),
        Errors_pb2=sub("autogen.messages.Errors_pb2"),
        KServerException=sub("Exceptions.KServerException").KServerException,
        KClientException=sub("Exceptions.KClientException").KClientException,
    )


# Kortex SubErrorCodes that mean the session or the link is gone, not that the arm refused a command.
LINK_SUB_ERRORS = ("INVALID_SESSION", "METHOD_TIMEOUT", "SEND_FAILED")
# Base.SafetyIdentifier bits of BaseFeedback.fault_bank_a that mean the emergency stop, not another fault.
ESTOP_BITS = {"EMERGENCY_STOP_ACTIVATED": 0x800000, "EMERGENCY_LINE_ACTIVATED": 0x1000000}
# Short time-outs (ms) for the requests on exit paths, so a dead link cannot hold the stop or the close.
STOP_TIMEOUT_MS = 500
CLOSE_TIMEOUT_MS = 500


@dataclass(frozen=True)
class KinovaConnection:
    """Where the arm is and how to log in. Timeouts in milliseconds, as the Kortex session takes them.

    connection_inactivity_timeout_ms: the arm ends the session (and stops) when it hears nothing for this long,
    the last line of defence if this process dies without its ``Stop``.
    """

    ip: str
    username: str
    password: str = field(repr=False)
    port: int = TCP_PORT
    session_inactivity_timeout_ms: int = 60_000
    connection_inactivity_timeout_ms: int = 2_000

    @classmethod
    def from_options(
        cls,
        ip: str | None = None,
        username: str | None = None,
        password: str | None = None,
        port: int | None = None,
        environ: Mapping[str, str] | None = None,
    ) -> KinovaConnection:
        """From command-line values, else ``VOSA_KINOVA_IP`` / ``VOSA_KINOVA_USERNAME`` / ``VOSA_KINOVA_PASSWORD``.

        A missing value is a ``UserError`` naming the option and the variable; nothing is defaulted in code.
        """
        env = os.environ if environ is None else environ
        values = {"ip": ip or env.get(ENV_IP), "username": username or env.get(ENV_USERNAME),
                  "password": password if password is not None else env.get(ENV_PASSWORD)}
        names = {"ip": ("--kinova-ip", ENV_IP), "username": ("--kinova-username", ENV_USERNAME),
                 "password": ("--kinova-password", ENV_PASSWORD)}
        for key, value in values.items():
            if not value:
                option, var = names[key]
                raise UserError(f"the Kinova arm's {key} is not set: pass {option} or set {var} "
                                f"(see docs/hardware.md for the factory settings)")
        return cls(ip=str(values["ip"]), username=str(values["username"]), password=str(values["password"]),
                   port=int(port) if port is not None else TCP_PORT)


@dataclass(frozen=True, eq=False)
class ArmFeedback:
    """One cyclic feedback sample, in our units.

    base_T_tool: (4, 4) the Kortex tool frame (flange + the tool transform configured on the arm) in the base
    frame, metres. joint_positions: (7,) radians in (-pi, pi]. gripper: 0 open .. 1 closed, None without a
    gripper. arm_state: Kortex's active state name (e.g. "ARMSTATE_SERVOING_READY"). joint_speeds: (7,) deg/s.
    fault_bank_a: the base's safety bits (Base.SafetyIdentifier; ``ESTOP_BITS`` mark the emergency stop).
    time: when it was read, on the world's clock (seconds; 0 until the world stamps it).
    """

    base_T_tool: np.ndarray
    joint_positions: np.ndarray
    gripper: float | None
    arm_state: str
    joint_speeds: np.ndarray = field(default_factory=lambda: np.zeros(7))
    fault_bank_a: int = 0
    time: float = 0.0

    @property
    def in_fault(self) -> bool:
        return self.arm_state == "ARMSTATE_IN_FAULT"

    @property
    def estop(self) -> bool:
        return any(self.fault_bank_a & bit for bit in ESTOP_BITS.values())


# The events that end a run of an action (Kortex Base.ActionEvent).
_ACTION_ENDS = ("ACTION_END", "ACTION_ABORT", "ACTION_PREPROCESS_ABORT")


def _one_line(exc: BaseException) -> str:
    """A vendor exception's text on one line (some span several)."""
    return " ".join(str(exc).split()) or type(exc).__name__


def sub_error_name(api: SimpleNamespace, exc: BaseException) -> str:
    """The Kortex sub-error name of a KServerException / KClientException (e.g. "ROBOT_IN_FAULT"), or ""."""
    get = getattr(exc, "get_error_sub_code", None)
    if not callable(get):
        return ""
    try:
        return str(api.Errors_pb2.SubErrorCodes.Name(int(get())))
    except (ValueError, TypeError):
        return ""


def is_link_error(api: SimpleNamespace, exc: BaseException) -> bool:
    """A request failed because the session or the link is gone (not because the arm refused it)."""
    if isinstance(exc, api.KClientException | TimeoutError | ConnectionError | OSError):
        return True
    return isinstance(exc, api.KServerException) and sub_error_name(api, exc) in LINK_SUB_ERRORS


def _wrap(angles_rad: np.ndarray) -> np.ndarray:
    return (angles_rad + math.pi) % (2.0 * math.pi) - math.pi


class KinovaArm:
    """A Kortex session with a Gen3: the calls the world and ``vosa-study check`` make.

    ``connect`` raises ``UserError`` (one line) when the arm cannot be reached or refuses the credentials;
    everything opened is closed again before it raises. The control loop sends the commands; ``stop_motion``
    shares no lock with them, so the watchdog thread can stop the arm while the loop is blocked inside a call.
    ``link_lost`` turns True once a request failed because the link or the session is gone.
    """

    def __init__(self, connection: KinovaConnection, *, api: SimpleNamespace | None = None) -> None:
        self.connection = connection
        self._api = api
        self._transport: Any = None
        self._router: Any = None
        self._session: Any = None
        self._notification: Any = None
        self.base: Any = None
        self.base_cyclic: Any = None
        self.device_config: Any = None
        self.control_config: Any = None
        self.link_lost = False
        self._action_done = threading.Event()
        self._action_event: str | None = None
        self._action_detail = ""
        # The action we started: ("handle", identifier) for a saved action, ("type", action type) for one sent
        # whole (the arm names its handle itself), and how many ends of earlier runs are still owed.
        self._action_lock = threading.Lock()
        self._action_key: tuple[str, int] | None = None
        self._action_stale = 0
        self._handles: dict[str, Any] = {}

    @property
    def api(self) -> SimpleNamespace:
        """The Kortex modules (``load_kortex_api``): given at construction or loaded by ``connect``."""
        if self._api is None:
            raise RuntimeError("KinovaArm: the Kortex API is used before connect()")
        return self._api

    # -- connection -------------------------------------------------------------------------------------
    def connect(self) -> None:
        api = self._api = self._api or load_kortex_api()
        c = self.connection
        self._transport = api.TCPTransport()
        self._router = api.RouterClient(self._transport, api.RouterClient.basicErrorCallback)
        try:
            self._transport.connect(c.ip, c.port)
        except Exception as exc:
            self._transport = None
            raise UserError(f"cannot reach the Kinova Gen3 at {c.ip}:{c.port} ({_one_line(exc)}); check the Ethernet "
                            f"cable, the arm's power and --kinova-ip") from exc
        info = api.Session_pb2.CreateSessionInfo()
        info.username = c.username
        info.password = c.password
        info.session_inactivity_timeout = int(c.session_inactivity_timeout_ms)
        info.connection_inactivity_timeout = int(c.connection_inactivity_timeout_ms)
        session = api.SessionManager(self._router)
        try:
            session.CreateSession(info)
        except Exception as exc:
            self._disconnect()
            raise UserError(f"the Kinova Gen3 at {c.ip} refused the session ({_one_line(exc)}); check the username "
                            f"and password (--kinova-username / --kinova-password)") from exc
        self._session = session
        self.base = api.BaseClient(self._router)
        self.base_cyclic = api.BaseCyclicClient(self._router)
        self.device_config = api.DeviceConfigClient(self._router)
        self.control_config = api.ControlConfigClient(self._router)
        self._notification = self.base.OnNotificationActionTopic(self._on_action, api.Base_pb2.NotificationOptions())

    @property
    def connected(self) -> bool:
        return self._session is not None

    def _disconnect(self) -> None:
        transport, self._transport = self._transport, None
        if transport is not None:
            try:
                transport.disconnect()
            except Exception:  # nothing more to do with a transport that will not close
                log.exception("kinova: disconnecting the transport failed")

    def _options(self, timeout_ms: int) -> Any:
        options = self.api.RouterClientSendOptions()
        options.timeout_ms = int(timeout_ms)
        return options

    def close(self) -> None:
        """Stop the arm, unsubscribe, close the session and the transport. Idempotent, never raises.

        Bounded: each request has a ``CLOSE_TIMEOUT_MS`` time-out, and after a lost link none is sent (the arm
        stops by itself when the session's connection times out)."""
        if self._session is not None:
            self.stop_motion()
            for what, call in (("unsubscribing from action notifications", self._unsubscribe),
                               ("closing the session", lambda: self._session.CloseSession(
                                   self._options(CLOSE_TIMEOUT_MS)))):
                if self.link_lost:
                    break
                try:
                    call()
                except Exception as exc:
                    self.link_lost = self.link_lost or is_link_error(self.api, exc)
                    log.warning("kinova: %s failed (%s)", what, _one_line(exc))
            self._notification = None
            self._session = None
        self._disconnect()

    def _unsubscribe(self) -> None:
        if self._notification is not None:
            self.base.Unsubscribe(self._notification, options=self._options(CLOSE_TIMEOUT_MS))

    # -- information ------------------------------------------------------------------------------------
    def arm_state(self) -> str:
        state = self._call(self.base.GetArmState).active_state
        return str(self.api.Common_pb2.ArmState.Name(state))

    def _call(self, call: Callable[[], Any]) -> Any:
        """One request; a link error marks the link lost before it propagates."""
        try:
            return call()
        except Exception as exc:
            if is_link_error(self.api, exc):
                self.link_lost = True
            raise

    def device_info(self) -> dict[str, str]:
        """Serial number, firmware version, model and arm state, for ``check`` and the session log."""
        serial = self.device_config.GetSerialNumber().serial_number
        raw = int(self.device_config.GetFirmwareVersion().firmware_version)
        model = self.device_config.GetModelNumber().model_number
        firmware = f"{(raw >> 16) & 0xFF}.{(raw >> 8) & 0xFF}.{raw & 0xFF} (0x{raw:08X})"
        return {"serial": str(serial), "firmware": firmware, "model": str(model), "state": self.arm_state()}

    def flange_T_tool(self) -> np.ndarray:
        """The tool transform configured on the arm (Kinova's web app, Configurations > Robot > Arm > Tool)."""
        t = self.control_config.GetToolConfiguration().tool_transform
        return kortex_pose_matrix(t.x, t.y, t.z, t.theta_x, t.theta_y, t.theta_z)

    def feedback(self) -> ArmFeedback:
        fb = self._call(self.base_cyclic.RefreshFeedback)
        b = fb.base
        pose = kortex_pose_matrix(b.tool_pose_x, b.tool_pose_y, b.tool_pose_z,
                                  b.tool_pose_theta_x, b.tool_pose_theta_y, b.tool_pose_theta_z)
        q = _wrap(np.radians(np.array([a.position for a in fb.actuators], dtype=float)))
        motors = fb.interconnect.gripper_feedback.motor
        gripper = float(motors[0].position) / 100.0 if len(motors) else None
        state = self.api.Common_pb2.ArmState.Name(b.active_state)
        speeds = np.array([a.velocity for a in fb.actuators], dtype=float)
        return ArmFeedback(base_T_tool=pose, joint_positions=q, gripper=gripper, arm_state=state,
                           joint_speeds=speeds, fault_bank_a=int(b.fault_bank_a))

    # -- commands ---------------------------------------------------------------------------------------
    def clear_faults(self, timeout_s: float, clock: Callable[[], float], sleep: Callable[[float], None],
                     poll_s: float = 0.1) -> bool:
        """``ClearFaults``, then wait until the arm reports it left the fault state (it does so asynchronously:
        Kinova's own example waits 2.5 s). True when ready within ``timeout_s`` seconds; False while the fault
        stays (the emergency stop still pressed, a fault that does not clear)."""
        self._call(self.base.ClearFaults)
        deadline = clock() + timeout_s
        while self._call(self.arm_state) == "ARMSTATE_IN_FAULT":
            if clock() >= deadline:
                return False
            sleep(poll_s)
        return True

    def set_single_level_servoing(self) -> None:
        b = self.api.Base_pb2
        mode = b.ServoingModeInformation()
        mode.servoing_mode = b.SINGLE_LEVEL_SERVOING
        self._call(lambda: self.base.SetServoingMode(mode))

    def send_twist(self, linear_m_s: np.ndarray, angular_deg_s: np.ndarray | None = None,
                   timeout_ms: int | None = None) -> None:
        """A twist of the tool frame in the base frame: linear m/s, angular deg/s (Kortex's units)."""
        b = self.api.Base_pb2
        command = b.TwistCommand()
        command.reference_frame = b.CARTESIAN_REFERENCE_FRAME_BASE
        command.duration = 0  # until the next command; our watchdog guards against a silent loop
        w = np.zeros(3) if angular_deg_s is None else angular_deg_s
        twist = command.twist
        twist.linear_x, twist.linear_y, twist.linear_z = (float(v) for v in linear_m_s)
        twist.angular_x, twist.angular_y, twist.angular_z = (float(v) for v in w)
        if timeout_ms is None:
            self._call(lambda: self.base.SendTwistCommand(command))
        else:
            self._call(lambda: self.base.SendTwistCommand(command, options=self._options(timeout_ms)))

    def stop_motion(self) -> bool:
        """Zero twist, then ``Stop``, each with a ``STOP_TIMEOUT_MS`` time-out and no lock (the watchdog calls it
        while the control loop may be blocked in a request). Never raises (it runs on exit paths); False when a
        call failed. Nothing is sent once the link is known lost: no request could arrive."""
        if self.link_lost:
            return False
        ok = True
        for what, call in (("zero twist", lambda: self.send_twist(np.zeros(3), timeout_ms=STOP_TIMEOUT_MS)),
                           ("Stop", lambda: self.base.Stop(options=self._options(STOP_TIMEOUT_MS)))):
            try:
                self._call(call)
            except Exception as exc:  # try the other stop, report, never mask the original error
                ok = False
                log.warning("kinova: sending %s failed (%s)", what, _one_line(exc))
                if is_link_error(self.api, exc):
                    break
        return ok

    def send_gripper(self, value: float) -> None:
        """Gripper position command: 0 open .. 1 closed (Robotiq 2F-85: stops on contact)."""
        b = self.api.Base_pb2
        command = b.GripperCommand()
        command.mode = b.GRIPPER_POSITION
        finger = command.gripper.finger.add()
        finger.finger_identifier = 1
        finger.value = float(min(1.0, max(0.0, value)))
        self._call(lambda: self.base.SendGripperCommand(command))

    # -- named actions ----------------------------------------------------------------------------------
    def _on_action(self, notification: Any) -> None:
        """The arm's action notifications, on the router's thread, in the order the arm sent them.

        Only the action we started counts: a notification for another handle is ignored, and so is the
        end of an earlier run of the same action (a Home stopped, then started again: its late ACTION_ABORT
        must not end the new run). Each run ends with exactly one of ACTION_END, ACTION_ABORT or
        ACTION_PREPROCESS_ABORT (its preprocessing failed); the runs' ends arrive in the order of the runs, so
        the ends still owed to earlier runs are skipped first. ACTION_POSTPROCESS_ABORT, after the run's end,
        turns the latest run's result into an abort.
        """
        b = self.api.Base_pb2
        try:
            event = b.ActionEvent.Name(notification.action_event)
        except ValueError:
            return
        detail = int(notification.abort_details)
        with self._action_lock:
            key = self._action_key
            if key is None:
                return
            mine = (notification.handle.identifier if key[0] == "handle" else notification.handle.action_type)
            if mine != key[1]:
                return
            if event == "ACTION_POSTPROCESS_ABORT":
                if self._action_stale == 0:
                    self._finish_action(event, detail)
                return
            if event not in _ACTION_ENDS:
                return
            if self._action_stale > 0:
                self._action_stale -= 1
                return
            if not self._action_done.is_set():
                self._finish_action(event, detail)

    def _finish_action(self, event: str, detail: int) -> None:
        self._action_event = "ACTION_END" if event == "ACTION_END" else "ACTION_ABORT"
        try:
            self._action_detail = self.api.Errors_pb2.SubErrorCodes.Name(detail) if detail else ""
        except ValueError:
            self._action_detail = f"sub-error {detail}"
        if event != self._action_event:
            self._action_detail = f"{event}{': ' + self._action_detail if self._action_detail else ''}"
        self._action_done.set()

    def start_action(self, name: str) -> None:
        """Start the arm's saved joint-angle action ``name`` (e.g. "Home"); ``action_result`` tells its end."""
        b = self.api.Base_pb2
        if name not in self._handles:
            request = b.RequestedActionType()
            request.action_type = b.REACH_JOINT_ANGLES
            for action in self.base.ReadAllActions(request).action_list:
                self._handles.setdefault(action.name, action.handle)
            if name not in self._handles:
                raise UserError(f"the arm has no saved action {name!r} (found: {', '.join(sorted(self._handles))})")
        handle = self._handles[name]
        self._run_action(("handle", int(handle.identifier)), lambda: self.base.ExecuteActionFromReference(handle))

    def start_joint_move(self, angles_deg: np.ndarray, name: str = "sensing pose") -> None:
        """Start a joint-angle move sent whole (Kortex's ReachJointAngles through ``ExecuteAction``): ``angles_deg``
        (7,) degrees, joint identifiers 0..6; ``action_result`` tells its end, as for a saved action."""
        b = self.api.Base_pb2
        action = b.Action()
        action.name = name
        action.application_data = ""
        for i, value in enumerate(np.asarray(angles_deg, dtype=float) % 360.0):
            angle = action.reach_joint_angles.joint_angles.joint_angles.add()
            angle.joint_identifier = i
            angle.value = float(value)
        self._run_action(("type", int(b.REACH_JOINT_ANGLES)), lambda: self.base.ExecuteAction(action))

    def _run_action(self, key: tuple[str, int], execute: Callable[[], Any]) -> None:
        with self._action_lock:
            previous = self._action_key
            # The end of an earlier run still on its way would be taken for this run's if it matches its key (a
            # saved joint-angle action's end also matches the type key of a move sent whole).
            overlaps = previous == key or (previous is not None and key[0] == "type" and previous[0] == "handle")
            if overlaps and not self._action_done.is_set():
                self._action_stale += 1
            elif not overlaps:
                self._action_stale = 0
            self._action_key = key
            self._action_done.clear()
            self._action_event = None
            self._action_detail = ""
        try:
            self._call(execute)
        except BaseException:
            with self._action_lock:
                self._action_key = None  # refused: no run of ours will end
            raise

    def action_result(self) -> str | None:
        """How the last started action ended ("ACTION_END" or "ACTION_ABORT"), or None while it runs."""
        return self._action_event if self._action_done.is_set() else None

    @property
    def action_detail(self) -> str:
        return self._action_detail
