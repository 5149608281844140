"""The simulation settings of the PyBullet world: how much physics and rendering each control tick spends.

A ``SimSettings`` is a plain, frozen value; two presets are named:

* ``FULL`` (the default): the world as it was before these settings existed (c397e18): every tick steps the
  physics at 240 Hz (10 solver iterations, 50 while an object is held) and every wrist frame carries a
  segmentation mask.
* ``FAST`` (selectable; not the default: with the fitted people its pilots' outcomes match FULL's in distribution,
  but hand-set participants still get stuck in it more often, docs/pilot-findings.md): the same physics wherever
  something can touch something, none where nothing can.
  A tick is *quiet* when no object can come into contact during it: every free object has been at rest for
  ``rest_ticks`` dynamic ticks, the fingers stand at their target, no released object is still between the
  fingers, and no part of the arm (nor the object it holds) is within ``contact_margin_m`` plus the farthest
  any of its points can move in the tick of anything else (a run of quiet ticks bounds that clearance from the
  one it last measured instead of querying it every tick, deciding as the query would: ``study.worlds.sim_quiet``).
  FAST's margin is 2 mm: a quiet tick's motion is known exactly (it is kinematic) and is already in the bound, so
  the margin is only a safety on top; 1 cm, its first value, made the approach to every grasp and placement
  dynamic from a centimetre out (two thirds of the dynamic ticks, docs/pilot-findings.md).
  A quiet tick moves the arm kinematically: its joints advance by exactly the commanded joint velocities (the
  velocity motors' sag under gravity is not simulated there) and a held object is carried rigidly with the
  gripper, as the grasp constraint holds it; nothing else moves, as nothing else would. Every other tick is the
  full physics step. Wrist frames rendered for perception carry no segmentation mask (VOSA never reads it;
  ``render_wrist`` called directly still renders it) and, with the EGL renderer, are drawn without its shadow
  pass (no cast shadows, no specular highlights: the TinyRenderer's frames never had them; about three quarters
  of a frame's CPU, ``study.worlds.sim_render.EGL_SHADOW_FLAG``), by one rasterising thread of Mesa's llvmpipe
  (``LP_NUM_THREADS=1`` unless the environment already says otherwise; the same pixels, about a third less CPU
  for a 320 x 240 frame than its default of a thread per core, which cost more to wake than they save). The
  arm's resolved-rate solve takes its two matrices from one SVD.

The world's clock, the control period and every dynamic step are the same in both. Select a preset by name
with ``preset`` (``VOSA_SIM_SETTINGS=fast`` in the environment makes ``default_settings`` return ``FAST``; a pilot
stores the name of the preset it started in and its workers build their worlds from it, ``study.pilot``;
``benchmarks/bench_pilot.py`` runs both side by side).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import asdict, dataclass

from study.errors import UserError

SETTINGS_ENV = "VOSA_SIM_SETTINGS"


@dataclass(frozen=True)
class SimSettings:
    """How the PyBullet world spends its physics and rendering.

    physics_hz: the physics step rate (Hz) of a dynamic tick. solver_iterations: the constraint solver's
    iterations per step, and held_solver_iterations: while an object is held (the arm's velocity motors are
    constraints of that solver: with 10 the arm at the top of its reach could not lift the 0.45 kg bottle, 50
    hold it within 1 cm). kinematic_free_space: quiet ticks move the arm kinematically instead of stepping the
    physics (see the module docstring). contact_margin_m: the clearance (m) every part of the arm and a held
    object must keep from everything else, beyond its largest motion in the tick, for a tick to be quiet.
    rest_speed_m_s / rest_rate_rad_s: an object moving slower than both is at rest; rest_ticks: the
    consecutive dynamic ticks it must end at rest before it may be frozen. finger_tolerance_m: the fingers are
    at their target within this. wrist_segmentation: the wrist frames of ``step(want_frame=True)`` carry the
    segmentation mask. wrist_shadows: they are drawn with the EGL renderer's shadow pass (cast shadows and
    specular highlights; the TinyRenderer has neither way). render_threads: the number of rasterising threads
    the EGL renderer's llvmpipe is given, through ``LP_NUM_THREADS`` (process-wide, read when the renderer
    starts; kept if the environment sets it; None: Mesa's default, a thread per core). one_svd_solve: the arm's
    resolved-rate solve takes its damped inverse and its null-space projector from one SVD of the Jacobian
    (equal to FULL's inverse and pseudo-inverse to rounding).
    """

    name: str
    physics_hz: float = 240.0
    solver_iterations: int = 10
    held_solver_iterations: int = 50
    kinematic_free_space: bool = True
    contact_margin_m: float = 0.01
    rest_speed_m_s: float = 0.002
    rest_rate_rad_s: float = 0.02
    rest_ticks: int = 2
    finger_tolerance_m: float = 0.0005
    wrist_segmentation: bool = False
    wrist_shadows: bool = False
    render_threads: int | None = 1
    one_svd_solve: bool = True

    def __post_init__(self) -> None:
        if self.physics_hz <= 0:
            raise ValueError(f"simulation settings {self.name!r}: physics_hz must be > 0, got {self.physics_hz}")
        if self.solver_iterations < 1 or self.held_solver_iterations < 1:
            raise ValueError(f"simulation settings {self.name!r}: solver iterations must be >= 1")
        if self.render_threads is not None and self.render_threads < 1:
            raise ValueError(f"simulation settings {self.name!r}: render_threads must be >= 1 or None")
        if self.contact_margin_m < 0 or self.rest_ticks < 1:
            raise ValueError(f"simulation settings {self.name!r}: need contact_margin_m >= 0 and rest_ticks >= 1")


FULL = SimSettings("full", kinematic_free_space=False, wrist_segmentation=True, wrist_shadows=True,
                   render_threads=None, one_svd_solve=False)
FAST = SimSettings("fast", contact_margin_m=0.002)
PRESETS = {s.name: s for s in (FULL, FAST)}


def settings_values(settings: SimSettings) -> dict[str, object]:
    """The settings' values by field, without the name: what a run stores to know its world again."""
    return {k: v for k, v in asdict(settings).items() if k != "name"}


def changed_values(stored: Mapping[str, object], settings: SimSettings) -> list[str]:
    """"field: stored -> now" for each field whose ``stored`` value (``settings_values`` of then) is not the
    settings' own; a field stored then and gone since, or new since, counts too."""
    now = settings_values(settings)
    return [f"{k}: {stored.get(k, '(none)')} -> {now.get(k, '(none)')}"
            for k in sorted(set(stored) | set(now)) if stored.get(k, "(none)") != now.get(k, "(none)")]


def preset(name: str, where: str = "simulation settings") -> SimSettings:
    """The preset called ``name`` ("full" or "fast"); a ``UserError`` naming ``where`` and the choices otherwise."""
    try:
        return PRESETS[name]
    except KeyError:
        raise UserError(f"{where}: no preset {name!r}; expected one of {', '.join(sorted(PRESETS))}") from None


def default_settings() -> SimSettings:
    """The settings a world gets when it is given none: ``FULL``, or the preset named by ``VOSA_SIM_SETTINGS``."""
    name = os.environ.get(SETTINGS_ENV, "").strip()
    return preset(name, f"the environment's {SETTINGS_ENV}") if name else FULL
