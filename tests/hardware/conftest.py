"""Fixtures for the hardware backends: the vendor-API fakes on ``sys.path``, a fake wall clock, a fake arm/camera.

The fakes (tests/hardware/fakes) are imported under the real module names, so ``study/worlds/kinova.py`` and
``study/worlds/realsense.py`` run unchanged. Each test gets fresh fake modules (their registries of simulated
devices are module state).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import pytest

FAKES = Path(__file__).parent / "fakes"
VENDOR_PREFIXES = ("kortex_api", "pyrealsense2")


def _purge() -> None:
    for name in list(sys.modules):
        if name.split(".")[0] in VENDOR_PREFIXES:
            del sys.modules[name]


class FakeClock:
    """A wall clock for tests: ``sleep`` advances it at once (seconds), after a real millisecond that lets the
    fake router's thread deliver the arm's notifications, as real time would."""

    def __init__(self, start: float = 1000.0) -> None:
        self.t = start
        self.sleeps: list[float] = []

    def __call__(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        self.sleeps.append(dt)
        time.sleep(0.001)
        self.t += max(0.0, dt)

    def advance(self, dt: float) -> None:
        """Time spent inside a request to the fake arm (not a sleep of the code under test)."""
        self.t += max(0.0, dt)


@pytest.fixture(autouse=True)
def vendor_fakes(monkeypatch: pytest.MonkeyPatch):
    monkeypatch.syspath_prepend(str(FAKES))
    _purge()
    yield
    _purge()


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()


@pytest.fixture
def robot(clock: FakeClock):
    from kortex_api import _fake_robot

    return _fake_robot.add_robot(_fake_robot.FakeGen3(ip="10.0.0.7", username="lab", password="s3cret", clock=clock,
                                                      sleep=clock.advance, action_speed_deg_s=120.0))


@pytest.fixture
def d435i(clock: FakeClock):
    import pyrealsense2 as rs

    # A 6 x 4 cm box 40 cm in front of the colour camera, on a plane at 50 cm.
    dev = rs.FakeD435i(clock=clock, boxes=[rs.FakeBox(-0.03, 0.03, -0.02, 0.02, 0.40)])
    rs.DEVICES.append(dev)
    return dev


@pytest.fixture
def connection():
    from study.worlds.kinova import KinovaConnection

    return KinovaConnection(ip="10.0.0.7", username="lab", password="s3cret")


@pytest.fixture
def make_world(clock: FakeClock, connection, robot):
    """``make_world(config=None, camera=None, **kw)``: a KinovaWorld on the fake arm and clock, closed at the end."""
    from study.worlds.kinova import KinovaWorld

    worlds = []

    def make(config=None, camera=None, **kw):
        kw.setdefault("clock", clock)
        kw.setdefault("sleep", clock.sleep)
        w = KinovaWorld(connection, config, camera, **kw)
        worlds.append(w)
        return w

    yield make
    for w in worlds:
        w.close()
