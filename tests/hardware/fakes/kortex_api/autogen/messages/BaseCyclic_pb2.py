"""Fake BaseCyclic_pb2: cyclic feedback. Units as Kortex: metres, degrees, deg/s, gripper motor in percent."""

from kortex_api._fake_messages import Message, frozen, repeated


class BaseFeedback(Message):
    FIELDS = frozen({
        "active_state": int,
        "tool_pose_x": float, "tool_pose_y": float, "tool_pose_z": float,
        "tool_pose_theta_x": float, "tool_pose_theta_y": float, "tool_pose_theta_z": float,
        "tool_twist_linear_x": float, "tool_twist_linear_y": float, "tool_twist_linear_z": float,
        "fault_bank_a": int, "fault_bank_b": int,
    })


class ActuatorFeedback(Message):
    FIELDS = frozen({"position": float, "velocity": float, "torque": float, "fault_bank_a": int})


class MotorFeedback(Message):
    FIELDS = frozen({"position": float, "velocity": float})


class GripperFeedback(Message):
    FIELDS = frozen({"motor": repeated(MotorFeedback)})


class InterconnectFeedback(Message):
    FIELDS = frozen({"gripper_feedback": GripperFeedback})


class Feedback(Message):
    FIELDS = frozen({"base": BaseFeedback, "actuators": repeated(ActuatorFeedback),
                     "interconnect": InterconnectFeedback})
