"""The participant's screen tests: pygame on SDL's dummy video driver (no display needed)."""

from __future__ import annotations

import pytest

from study.protocol import Viewer
from tests.screen.recording import RecordingScreen


@pytest.fixture(autouse=True)
def dummy_video(monkeypatch):
    """pygame draws into memory (a test that needs a real display, under Xvfb, removes this)."""
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")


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
