"""A participant's screen that records what it shows (the HUD tests, the hardware session's)."""

from __future__ import annotations

from study.screen.hud import HudState
from study.screen.screen import ParticipantScreen


class RecordingScreen(ParticipantScreen):
    """A ``ParticipantScreen`` that keeps every state it shows (and sends it on when its window is open)."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.shown: list[HudState] = []

    def show(self, state: HudState) -> None:
        self.shown.append(state)
        super().show(state)
