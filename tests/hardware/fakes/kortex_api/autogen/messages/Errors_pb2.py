"""Fake Errors_pb2: the error codes the fake robot raises."""

from kortex_api._fake_messages import EnumType, export_enum

ErrorCodes = EnumType("ErrorCodes", {
    "ERROR_NONE": 0, "ERROR_PROTOCOL_SERVER": 1, "ERROR_PROTOCOL_CLIENT": 2, "ERROR_DEVICE": 3, "ERROR_INTERNAL": 4,
})
export_enum(globals(), ErrorCodes)
SubErrorCodes = EnumType("SubErrorCodes", {
    "SUB_ERROR_NONE": 0, "INVALID_PARAM": 3, "INVALID_SESSION": 12, "INVALID_PASSWORD": 15, "ROBOT_IN_FAULT": 22,
    "ROBOT_IN_EMERGENCY_STOP": 25, "CONTROL_ACTUATOR_COUNT_MISMATCH": 57, "CONTROL_JOINT_POSITION_LIMIT": 65,
    "WRONG_SERVOING_MODE": 75, "CONTROL_WRONG_STARTING_SPEED": 76, "SESSION_NOT_IN_CONTROL": 130,
    "METHOD_TIMEOUT": 131, "SEND_FAILED": 139,
})
export_enum(globals(), SubErrorCodes)
