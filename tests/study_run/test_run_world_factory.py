"""One place builds the simulated world from a protocol (``study.worlds.from_protocol.simulated_world``): the
world ``vosa-study run --world sim``, the pilot's workers and the pilot benchmark drive has the protocol's
control rate, speed limit and wrist-camera size."""

from __future__ import annotations

import dataclasses

import pytest

from study.protocol import load_protocol
from study.worlds.from_protocol import simulated_world
from tests.study_run.helpers import PROTOCOL

pytestmark = pytest.mark.slow


def test_the_world_takes_the_protocols_rate_speed_and_camera():
    protocol = load_protocol(PROTOCOL)
    # Values no default has, so a factory that dropped one would show it.
    protocol = dataclasses.replace(protocol, control_rate_hz=30.0, speed_m_s=0.07,
                                   camera=dataclasses.replace(protocol.camera, width=200, height=150))
    with simulated_world(protocol, seed=1234, realtime=True) as world:
        assert world.control_rate_hz == 30.0 and world.substeps == 8
        assert world.speed_limit_m_s == 0.07
        assert (world.intrinsics.width, world.intrinsics.height) == (200, 150)
        assert world.seed == 1234 and world.realtime
    with simulated_world(protocol) as world:
        assert world.seed == 0 and not world.realtime
