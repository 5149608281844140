"""The participant's screen tests: pygame on SDL's dummy video driver (no display needed)."""

from __future__ import annotations

import os

import pytest

from study.protocol import Viewer
from study.screen.hud import HudState
from study.screen.screen import ParticipantScreen

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")


class RecordingScreen(ParticipantScreen):
    """A ``ParticipantScreen`` that keeps every state it shows (and sends it on when its window is open)."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.shown: list[HudState] = []

    def show(self, state: HudState) -> None:
        self.shown.append(state)
        super().show(state)


@pytest.fixture
def recording_screen():
    return RecordingScreen(Viewer(), keys="keys: I J K L: 1 cm step")


@pytest.fixture
def pygame():
    from study.screen.hud import import_pygame

    pg = import_pygame()
    pg.display.init()
    yield pg
    pg.display.quit()
