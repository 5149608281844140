"""The one place a simulated world is built from a study protocol (``vosa-study run --world sim``, the pilot's
workers and the pilot benchmark all call it), so the world a participant meets and the world a pilot or a
benchmark measures have the same control rate, speed limit and camera.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from study.protocol import Protocol
    from study.worlds.pybullet_world import PyBulletWorld
    from study.worlds.sim_settings import SimSettings


def simulated_world(protocol: Protocol, *, seed: int = 0, realtime: bool = False,
                    settings: SimSettings | None = None) -> PyBulletWorld:
    """A headless ``PyBulletWorld`` at the protocol's control rate (Hz), end-effector speed limit (m/s) and
    wrist-camera size (pixels).

    seed: the default depth-noise seed (an attempt's ``reset`` seed overrides it). realtime: pace ``step``
    to the wall clock (a person at the controls) instead of running as fast as it can (scripted, pilot).
    settings: the simulation settings (default: ``study.worlds.sim_settings.default_settings()``).
    """
    # Imported here: the simulator loads PyBullet, which the modules that merely name a world must not.
    from study.worlds.pybullet_world import PyBulletWorld

    width, height = protocol.camera_resolution
    return PyBulletWorld(control_rate_hz=protocol.control_rate_hz, speed_limit_m_s=protocol.speed_m_s,
                         camera_width=width, camera_height=height, seed=seed, realtime=realtime,
                         settings=settings)
