"""Fake Common_pb2: the enums and messages shared by the services."""

from kortex_api._fake_messages import EnumType, Message, export_enum, frozen

ArmState = EnumType("ArmState", {
    "ARMSTATE_UNSPECIFIED": 0, "ARMSTATE_BASE_INITIALIZATION": 1, "ARMSTATE_IDLE": 2, "ARMSTATE_INITIALIZATION": 3,
    "ARMSTATE_IN_FAULT": 4, "ARMSTATE_MAINTENANCE": 5, "ARMSTATE_SERVOING_LOW_LEVEL": 6,
    "ARMSTATE_SERVOING_READY": 7, "ARMSTATE_SERVOING_PLAYING_SEQUENCE": 8,
    "ARMSTATE_SERVOING_MANUALLY_CONTROLLED": 9, "ARMSTATE_BRAKE_RELEASING": 10, "ARMSTATE_RESERVED": 255,
})
export_enum(globals(), ArmState)
CartesianReferenceFrame = EnumType("CartesianReferenceFrame", {
    "CARTESIAN_REFERENCE_FRAME_UNSPECIFIED": 0, "CARTESIAN_REFERENCE_FRAME_MIXED": 1,
    "CARTESIAN_REFERENCE_FRAME_TOOL": 2, "CARTESIAN_REFERENCE_FRAME_BASE": 3,
})
export_enum(globals(), CartesianReferenceFrame)


class NotificationHandle(Message):
    FIELDS = frozen({"identifier": int})


class NotificationOptions(Message):
    FIELDS = frozen({"type": int, "rate_m_sec": int, "threshold_value": float})
