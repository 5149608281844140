"""Fake ControlConfig_pb2: the tool configuration (metres, degrees, kilograms)."""

from kortex_api._fake_messages import Message, frozen


class CartesianTransform(Message):
    FIELDS = frozen({"x": float, "y": float, "z": float, "theta_x": float, "theta_y": float, "theta_z": float})


class Position(Message):
    """ControlConfig.Position (metres), the type of the tool's mass centre in Kinova's API."""

    FIELDS = frozen({"x": float, "y": float, "z": float})


class ToolConfiguration(Message):
    FIELDS = frozen({"tool_transform": CartesianTransform, "tool_mass": float, "tool_mass_center": Position})
