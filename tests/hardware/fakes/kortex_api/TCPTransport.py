"""Fake TCPTransport: "connects" to a FakeGen3 registered at that IP."""

from __future__ import annotations

from kortex_api import _fake_robot


class TCPTransport:
    def __init__(self) -> None:
        self.robot: _fake_robot.FakeGen3 | None = None
        self.address: tuple[str, int] | None = None

    def connect(self, ip: str, port: int) -> None:
        robot = _fake_robot.ROBOTS.get(ip)
        if robot is None or port != 10000:
            raise OSError(113, "No route to host")
        self.robot, self.address = robot, (ip, port)

    def disconnect(self) -> None:
        if self.robot is not None:  # closing the local socket: no request to the arm, it cannot time out
            self.robot.calls.append((self.robot.clock(), "TCPTransport.disconnect", {}))
        self.robot = None
