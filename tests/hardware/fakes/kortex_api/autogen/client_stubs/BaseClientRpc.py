"""Fake BaseClient: the Base service calls the project makes, with Kortex's names and argument order."""

from __future__ import annotations

from typing import Any

from kortex_api.autogen.messages import Base_pb2, Common_pb2
from kortex_api.Exceptions.KServerException import KServerException
from kortex_api.RouterClient import RouterClient, RouterClientSendOptions

_ACTIONS = ("Home", "Retract", "Packaging", "Zero")


class BaseClient:
    def __init__(self, router: RouterClient) -> None:
        self.router = router

    def _robot(self, method: str, payload: dict[str, Any] | None = None, options: Any = None) -> Any:
        robot = self.router.robot
        robot.require_session()
        robot.record(method, payload, options)
        return robot

    def _check_ready(self, robot: Any) -> None:
        robot.check_motion()

    def SendTwistCommand(self, twistcommand: Any, deviceId: int = 0,
                         options: RouterClientSendOptions | None = None) -> None:
        if not isinstance(twistcommand, Base_pb2.TwistCommand):
            raise TypeError("SendTwistCommand expects a Base_pb2.TwistCommand")
        robot = self._robot("SendTwistCommand", twistcommand.to_dict(), options)
        self._check_ready(robot)
        if twistcommand.reference_frame != Base_pb2.CARTESIAN_REFERENCE_FRAME_BASE:
            raise KServerException(2, 3, "the fake arm integrates base-frame twists only")
        with robot._lock:
            if robot.action is not None:
                robot.stop()
            t = twistcommand.twist
            robot.linear[:] = (t.linear_x, t.linear_y, t.linear_z)
            robot.angular_deg[:] = (t.angular_x, t.angular_y, t.angular_z)
        robot.flush_notifications()

    def Stop(self, deviceId: int = 0, options: RouterClientSendOptions | None = None) -> None:
        robot = self._robot("Stop", None, options)
        if robot.control_taken:
            raise KServerException(3, 130, "session not in control")
        with robot._lock:
            robot.stop()
        robot.flush_notifications()

    def SendGripperCommand(self, grippercommand: Any, deviceId: int = 0,
                           options: RouterClientSendOptions | None = None) -> None:
        robot = self._robot("SendGripperCommand", grippercommand.to_dict(), options)
        if robot.control_taken:
            raise KServerException(3, 130, "session not in control")
        if grippercommand.mode != Base_pb2.GRIPPER_POSITION:
            raise KServerException(2, 3, "the fake gripper takes position commands only")
        fingers = list(grippercommand.gripper.finger)
        if len(fingers) != 1 or not 0.0 <= fingers[0].value <= 1.0:
            raise KServerException(2, 3, "one finger with a value in [0, 1] expected")
        robot.gripper_target = fingers[0].value

    def GetMeasuredGripperMovement(self, gripperrequest: Any, deviceId: int = 0,
                                   options: RouterClientSendOptions | None = None) -> Any:
        robot = self._robot("GetMeasuredGripperMovement")
        out = Base_pb2.Gripper()
        out.finger.add(finger_identifier=1, value=float(robot.gripper))
        return out

    def GetArmState(self, deviceId: int = 0, options: RouterClientSendOptions | None = None) -> Any:
        robot = self._robot("GetArmState", None, options)
        return Base_pb2.ArmStateInformation(active_state=Common_pb2.ArmState.Value(robot.arm_state))

    def ClearFaults(self, deviceId: int = 0, options: RouterClientSendOptions | None = None) -> None:
        robot = self._robot("ClearFaults", None, options)
        with robot._lock:
            robot.clear_faults()

    def SetServoingMode(self, servoingmodeinformation: Any, deviceId: int = 0,
                        options: RouterClientSendOptions | None = None) -> None:
        robot = self._robot("SetServoingMode", servoingmodeinformation.to_dict(), options)
        robot.servoing_mode = servoingmodeinformation.servoing_mode

    def ReadAllActions(self, requestedactiontype: Any, deviceId: int = 0,
                       options: RouterClientSendOptions | None = None) -> Any:
        self._robot("ReadAllActions", requestedactiontype.to_dict())
        out = Base_pb2.ActionList()
        if requestedactiontype.action_type == Base_pb2.REACH_JOINT_ANGLES:
            for i, name in enumerate(_ACTIONS):
                action = out.action_list.add(name=name)
                action.handle.identifier = i + 1
                action.handle.action_type = Base_pb2.REACH_JOINT_ANGLES
        return out

    def ExecuteActionFromReference(self, actionhandle: Any, deviceId: int = 0,
                                   options: RouterClientSendOptions | None = None) -> None:
        robot = self._robot("ExecuteActionFromReference", actionhandle.to_dict(), options)
        identifier = actionhandle.identifier
        if not 1 <= identifier <= len(_ACTIONS):
            raise KServerException(2, 3, f"no action with handle {identifier}")
        with robot._lock:
            robot.start_action(identifier, _ACTIONS[identifier - 1])
        robot.flush_notifications()

    def ExecuteAction(self, action: Any, deviceId: int = 0, options: RouterClientSendOptions | None = None) -> None:
        """A joint-angle action sent whole (Kortex's ReachJointAngles): degrees, one value per joint identifier.
        The arm gives it a handle of its own, which the caller does not learn; its notifications carry it."""
        if not isinstance(action, Base_pb2.Action):
            raise TypeError("ExecuteAction expects a Base_pb2.Action")
        robot = self._robot("ExecuteAction", action.to_dict(), options)
        angles = sorted(action.reach_joint_angles.joint_angles.joint_angles, key=lambda a: a.joint_identifier)
        if [a.joint_identifier for a in angles] != list(range(7)):
            raise KServerException(2, 57, "one angle per actuator expected (CONTROL_ACTUATOR_COUNT_MISMATCH)")
        with robot._lock:
            robot.start_joint_move(robot.new_id(), tuple(a.value for a in angles))
        robot.flush_notifications()

    def OnNotificationActionTopic(self, callback: Any, notificationoptions: Any, deviceId: int = 0,
                                  options: RouterClientSendOptions | None = None) -> Any:
        robot = self._robot("OnNotificationActionTopic")
        handle = Common_pb2.NotificationHandle(identifier=robot.new_id())
        robot.subscribers[handle.identifier] = callback
        return handle

    def Unsubscribe(self, notificationhandle: Any, deviceId: int = 0,
                    options: RouterClientSendOptions | None = None) -> None:
        robot = self._robot("Unsubscribe", notificationhandle.to_dict(), options)
        robot.subscribers.pop(notificationhandle.identifier, None)
