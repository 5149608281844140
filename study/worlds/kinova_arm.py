"""The Kortex connection to a Kinova Gen3 (design 2.3): one call per thing the study needs.

TCP transport (port 10000) and router, a session with the credentials given (``KinovaConnection``: options or
the environment, never defaults in code), ``BaseClient`` for commands and ``BaseCyclicClient`` for feedback.
Twists are sent in the base frame (``CARTESIAN_REFERENCE_FRAME_BASE``): linear in m/s, angular in deg/s, the
API's units. Gripper position commands take 0 (open) .. 1 (closed). Named actions (``Home``) run with their
END / ABORT notification. Faults are cleared with ``ClearFaults``.

``kortex_api`` is imported only when an arm connects (``load_kortex_api``), so the tests run this code unchanged
against a fake ``kortex_api``.
"""

from __future__ import annotations

import logging
import math
import os
import threading
from collections.abc import Mapping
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
    )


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
    gripper. arm_state: Kortex's active state name (e.g. "ARMSTATE_SERVOING_READY").
    """

    base_T_tool: np.ndarray
    joint_positions: np.ndarray
    gripper: float | None
    arm_state: str


# The events that end a run of an action (Kortex Base.ActionEvent).
_ACTION_ENDS = ("ACTION_END", "ACTION_ABORT", "ACTION_PREPROCESS_ABORT")


def _one_line(exc: BaseException) -> str:
    """A vendor exception's text on one line (some span several)."""
    return " ".join(str(exc).split()) or type(exc).__name__


def _wrap(angles_rad: np.ndarray) -> np.ndarray:
    return (angles_rad + math.pi) % (2.0 * math.pi) - math.pi


class KinovaArm:
    """A Kortex session with a Gen3: the calls the world and ``vosa-study check`` make.

    ``connect`` raises ``UserError`` (one line) when the arm cannot be reached or refuses the credentials;
    everything opened is closed again before it raises. Commands are serialised with a lock so the watchdog
    thread can stop the arm while the control loop is inside a call.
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
        self._lock = threading.RLock()
        self._action_done = threading.Event()
        self._action_event: str | None = None
        self._action_detail = ""
        # The action we started: its handle identifier, and how many ends of earlier runs are still owed.
        self._action_lock = threading.Lock()
        self._action_handle: int | None = None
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

    def close(self) -> None:
        """Stop the arm, unsubscribe, close the session and the transport. Idempotent, never raises."""
        if self._session is not None:
            self.stop_motion()
            try:
                if self._notification is not None:
                    self.base.Unsubscribe(self._notification)
            except Exception:
                log.exception("kinova: unsubscribing from action notifications failed")
            self._notification = None
            try:
                options = self.api.RouterClientSendOptions()
                options.timeout_ms = 1000
                self._session.CloseSession(options)
            except Exception:
                log.exception("kinova: closing the session failed")
            self._session = None
        self._disconnect()

    # -- information ------------------------------------------------------------------------------------
    def arm_state(self) -> str:
        state = self.base.GetArmState().active_state
        return str(self.api.Common_pb2.ArmState.Name(state))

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
        fb = self.base_cyclic.RefreshFeedback()
        b = fb.base
        pose = kortex_pose_matrix(b.tool_pose_x, b.tool_pose_y, b.tool_pose_z,
                                  b.tool_pose_theta_x, b.tool_pose_theta_y, b.tool_pose_theta_z)
        q = _wrap(np.radians(np.array([a.position for a in fb.actuators], dtype=float)))
        motors = fb.interconnect.gripper_feedback.motor
        gripper = float(motors[0].position) / 100.0 if len(motors) else None
        state = self.api.Common_pb2.ArmState.Name(b.active_state)
        return ArmFeedback(base_T_tool=pose, joint_positions=q, gripper=gripper, arm_state=state)

    # -- commands ---------------------------------------------------------------------------------------
    def clear_faults(self) -> None:
        with self._lock:
            self.base.ClearFaults()

    def set_single_level_servoing(self) -> None:
        b = self.api.Base_pb2
        mode = b.ServoingModeInformation()
        mode.servoing_mode = b.SINGLE_LEVEL_SERVOING
        with self._lock:
            self.base.SetServoingMode(mode)

    def send_twist(self, linear_m_s: np.ndarray, angular_deg_s: np.ndarray | None = None) -> None:
        """A twist of the tool frame in the base frame: linear m/s, angular deg/s (Kortex's units)."""
        b = self.api.Base_pb2
        command = b.TwistCommand()
        command.reference_frame = b.CARTESIAN_REFERENCE_FRAME_BASE
        command.duration = 0  # until the next command; our watchdog guards against a silent loop
        w = np.zeros(3) if angular_deg_s is None else angular_deg_s
        twist = command.twist
        twist.linear_x, twist.linear_y, twist.linear_z = (float(v) for v in linear_m_s)
        twist.angular_x, twist.angular_y, twist.angular_z = (float(v) for v in w)
        with self._lock:
            self.base.SendTwistCommand(command)

    def stop_motion(self) -> bool:
        """Zero twist, then ``Stop``. Never raises (it runs on exit paths); False when a call failed."""
        ok = True
        with self._lock:
            for what, call in (("zero twist", lambda: self.send_twist(np.zeros(3))), ("Stop", self.base.Stop)):
                try:
                    call()
                except Exception:  # try the other stop, report, never mask the original error
                    ok = False
                    log.exception("kinova: sending %s failed", what)
        return ok

    def send_gripper(self, value: float) -> None:
        """Gripper position command: 0 open .. 1 closed (Robotiq 2F-85: stops on contact)."""
        b = self.api.Base_pb2
        command = b.GripperCommand()
        command.mode = b.GRIPPER_POSITION
        finger = command.gripper.finger.add()
        finger.finger_identifier = 1
        finger.value = float(min(1.0, max(0.0, value)))
        with self._lock:
            self.base.SendGripperCommand(command)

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
            if self._action_handle is None or notification.handle.identifier != self._action_handle:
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
        with self._action_lock:
            if self._action_handle == handle.identifier and not self._action_done.is_set():
                self._action_stale += 1  # the earlier run's end is still on its way
            elif self._action_handle != handle.identifier:
                self._action_stale = 0
            self._action_handle = handle.identifier
            self._action_done.clear()
            self._action_event = None
            self._action_detail = ""
        try:
            with self._lock:
                self.base.ExecuteActionFromReference(handle)
        except BaseException:
            with self._action_lock:
                self._action_handle = None  # refused: no run of ours will end
            raise

    def action_result(self) -> str | None:
        """How the last started action ended ("ACTION_END" or "ACTION_ABORT"), or None while it runs."""
        return self._action_event if self._action_done.is_set() else None

    @property
    def action_detail(self) -> str:
        return self._action_detail
