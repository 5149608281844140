"""Fake SessionManager: CreateSession checks the credentials against the robot's."""

from __future__ import annotations

from typing import Any

from kortex_api.Exceptions.KServerException import KServerException
from kortex_api.RouterClient import RouterClient, RouterClientSendOptions


class SessionManager:
    def __init__(self, router: RouterClient) -> None:
        self.router = router

    def CreateSession(self, createSessionInfo: Any, options: RouterClientSendOptions | None = None) -> None:
        robot = self.router.robot
        info = createSessionInfo.to_dict()
        robot.record("CreateSession", {k: v for k, v in info.items() if k != "password"})
        if info["username"] != robot.username or info["password"] != robot.password:
            raise KServerException(1, 15, "session not authenticated")
        robot.session_info = info
        robot.sessions_open += 1

    def CloseSession(self, options: RouterClientSendOptions | None = None) -> None:
        robot = self.router.robot
        robot.record("CloseSession", None, options)
        robot.session_info = None
        robot.sessions_closed += 1
