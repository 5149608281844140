"""Fake Base_pb2: the Base service's messages and enums (twist m/s and deg/s, gripper 0..1)."""

from kortex_api._fake_messages import EnumType, Message, export_enum, frozen, repeated
from kortex_api.autogen.messages.Common_pb2 import (  # noqa: F401 - generated code re-exports Common's names
    CARTESIAN_REFERENCE_FRAME_BASE,
    CARTESIAN_REFERENCE_FRAME_MIXED,
    CARTESIAN_REFERENCE_FRAME_TOOL,
    CARTESIAN_REFERENCE_FRAME_UNSPECIFIED,
    NotificationHandle,
    NotificationOptions,
)

# As published in Kinova's Kortex API reference (enums/Base/SafetyIdentifier), the bits of BaseFeedback.fault_bank_a.
SafetyIdentifier = EnumType("SafetyIdentifier", {"UNSPECIFIED_BASE_SAFETY_IDENTIFIER": 0,
                                                 "EMERGENCY_STOP_ACTIVATED": 0x800000,
                                                 "EMERGENCY_LINE_ACTIVATED": 0x1000000})
export_enum(globals(), SafetyIdentifier)
# As published in Kinova's Kortex API reference (enums/Base/ActionEvent).
ActionEvent = EnumType("ActionEvent", {
    "UNSPECIFIED_ACTION_EVENT": 0, "ACTION_END": 1, "ACTION_ABORT": 2, "ACTION_PAUSE": 3, "ACTION_START": 4,
    "ACTION_PREPROCESS_START": 5, "ACTION_PREPROCESS_ABORT": 6, "ACTION_PREPROCESS_END": 7,
    "ACTION_POSTPROCESS_START": 8, "ACTION_POSTPROCESS_ABORT": 9, "ACTION_POSTPROCESS_END": 10,
    "ACTION_FEEDBACK": 11,
})
export_enum(globals(), ActionEvent)
ActionType = EnumType("ActionType", {"UNSPECIFIED_ACTION": 0, "SEND_TWIST_COMMAND": 1, "REACH_POSE": 6,
                                     "REACH_JOINT_ANGLES": 7, "CLEAR_FAULTS": 29, "SEND_GRIPPER_COMMAND": 33})
export_enum(globals(), ActionType)
ServoingMode = EnumType("ServoingMode", {"UNSPECIFIED_SERVOING_MODE": 0, "SINGLE_LEVEL_SERVOING": 2,
                                         "LOW_LEVEL_SERVOING": 3, "BYPASS_SERVOING": 4})
export_enum(globals(), ServoingMode)
GripperMode = EnumType("GripperMode", {"UNSPECIFIED_GRIPPER_MODE": 0, "GRIPPER_FORCE": 1, "GRIPPER_SPEED": 2,
                                       "GRIPPER_POSITION": 3})
export_enum(globals(), GripperMode)


class Twist(Message):
    FIELDS = frozen({"linear_x": float, "linear_y": float, "linear_z": float,
              "angular_x": float, "angular_y": float, "angular_z": float})


class TwistCommand(Message):
    FIELDS = frozen({"reference_frame": int, "twist": Twist, "duration": int})


class Finger(Message):
    FIELDS = frozen({"finger_identifier": int, "value": float})


class Gripper(Message):
    FIELDS = frozen({"finger": repeated(Finger)})


class GripperCommand(Message):
    FIELDS = frozen({"mode": int, "gripper": Gripper, "duration": int})


class GripperRequest(Message):
    FIELDS = frozen({"mode": int})


class ServoingModeInformation(Message):
    FIELDS = frozen({"servoing_mode": int})


class RequestedActionType(Message):
    FIELDS = frozen({"action_type": int})


class ActionHandle(Message):
    FIELDS = frozen({"identifier": int, "action_type": int, "permission": int})


class JointAngle(Message):
    FIELDS = frozen({"joint_identifier": int, "value": float})  # degrees


class JointAngles(Message):
    FIELDS = frozen({"joint_angles": repeated(JointAngle)})


class ConstrainedJointAngles(Message):
    FIELDS = frozen({"joint_angles": JointAngles})


class Action(Message):
    FIELDS = frozen({"handle": ActionHandle, "name": str, "application_data": str,
                     "reach_joint_angles": ConstrainedJointAngles})


class ActionList(Message):
    FIELDS = frozen({"action_list": repeated(Action)})


class ActionNotification(Message):
    FIELDS = frozen({"action_event": int, "handle": ActionHandle, "abort_details": int})


class ArmStateInformation(Message):
    FIELDS = frozen({"active_state": int})
