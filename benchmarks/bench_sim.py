"""Simulation speed: simulated seconds per wall second for whole attempts, and where the time goes.

    .venv/bin/python benchmarks/bench_sim.py [--scene pick_and_place] [--frames 20]

Runs the scripted operator (level grasps from the front, the authors' back-off-then-joint-move return)
through one attempt of the scene, side by side:
- 10 Hz control without the camera (a Teleop or SAG attempt; target >= 10x real time);
- the same with the physics solver at the held-object iterations (50) throughout, to show what the world
  saves by using them only while an object is held (10 are too few then; see ``PyBulletWorld``);
- 10 Hz control with the wrist camera at 2 Hz on 320x240 frames and VOSA perception on each (target >= 5x);
- 30 Hz control without the camera.
For each: the real-time factor and per-part cost (physics stepping, the arm controller: resolved rate with
the Jacobian and homing, rendering, perception, the rest), in ms per control tick and ms per simulated
second. Then the per-frame cost of the EGL renderer plugin against TinyRenderer at 320x240 and 640x480.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import pybullet

from study.scenes import load_scene, scene_path, scene_perception_config
from study.worlds import pybullet_world
from study.worlds.base import TaskState, WorldCommand
from study.worlds.pybullet_world import PyBulletWorld
from study.worlds.sim_render import render
from study.worlds.sim_settings import FULL
from tests.support.scripted_operator import ScriptedOperator
from vosa.camera import CameraIntrinsics


class _Timers:
    def __init__(self) -> None:
        self.t = {"physics": 0.0, "control": 0.0, "render": 0.0, "perception": 0.0}

    def wrap(self, name: str, fn):
        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.t[name] += time.perf_counter() - t0

        return timed


class _TimedPybullet(SimpleNamespace):
    """Forwards to pybullet, timing stepSimulation (the world calls it through its module's ``p``)."""

    def __init__(self, timers: _Timers) -> None:
        super().__init__()
        self._step = timers.wrap("physics", pybullet.stepSimulation)

    def __getattr__(self, name: str):
        if name == "stepSimulation":
            return self._step
        return getattr(pybullet, name)


def run_attempt(scene_name: str, rate_hz: float, frame_hz: float | None, solver_iterations: int | None = None) -> dict:
    scene = load_scene(scene_path(scene_name))
    timers = _Timers()
    # The full physics of every tick (study.worlds.sim_settings.FULL): this benchmark is about its cost.
    settings = FULL if solver_iterations is None else replace(
        FULL, name=f"full, {solver_iterations} iterations", solver_iterations=solver_iterations)
    world = PyBulletWorld(control_rate_hz=rate_hz, settings=settings)
    perceive = counter = config = None
    if frame_hz:
        from vosa.counting import GeometricCounter
        from vosa.perception import perceive

        counter, config = GeometricCounter(), scene_perception_config(scene)
    original_p = pybullet_world.p
    pybullet_world.p = _TimedPybullet(timers)
    world.render_wrist = timers.wrap("render", world.render_wrist)
    timed_perceive = timers.wrap("perception", perceive) if perceive else None
    try:
        obs = world.reset(scene, seed=0)
        world.arm.step = timers.wrap("control", world.arm.step)  # the arm controller is made at reset
        op = ScriptedOperator(scene)
        every = max(1, round(rate_hz / frame_hz)) if frame_hz else 0
        ticks, intents = 0, None
        t0 = time.perf_counter()
        while world.status().state is TaskState.RUNNING and not op.done:
            want = bool(every) and ticks % every == 0
            obs = world.step(op.command(obs), want_frame=want)
            if obs.frame is not None:
                intents = timed_perceive(obs.frame, config, counter, intents)
            ticks += 1
        for _ in range(5):  # the success check may need a tick to settle
            if world.status().state is not TaskState.RUNNING:
                break
            obs = world.step(WorldCommand())
            ticks += 1
        wall = time.perf_counter() - t0
    finally:
        pybullet_world.p = original_p
        renderer = world.renderer_name
        world.close()
    parts = dict(timers.t)
    parts["other"] = wall - sum(parts.values())
    return {
        "rate_hz": rate_hz,
        "solver_iterations": world.solver_iterations,
        "held_solver_iterations": world.held_solver_iterations,
        "frame_hz": frame_hz,
        "renderer": renderer,
        "sim_s": world.time,
        "wall_s": wall,
        "ticks": ticks,
        "status": world.status().state.value,
        "parts": parts,
    }


def frame_cost(renderer: str, width: int, height: int, frames: int) -> float | None:
    scene = load_scene(scene_path("pick_and_place"))
    try:
        world = PyBulletWorld(renderer=renderer)
    except Exception:
        return None
    try:
        world.reset(scene, seed=0)
        intr = CameraIntrinsics.d435i_color(width, height)
        pose = world.camera_pose()
        render(world.client, pose, intr, world._renderer)  # warm-up (shader compilation)
        times = []
        for _ in range(frames):
            t0 = time.perf_counter()
            render(world.client, pose, intr, world._renderer)
            times.append(time.perf_counter() - t0)
        return statistics.median(times) * 1000.0
    finally:
        world.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="pick_and_place")
    ap.add_argument("--frames", type=int, default=20, help="frames per renderer for the per-frame cost")
    args = ap.parse_args()

    runs = [
        ("10 Hz, no camera", run_attempt(args.scene, 10.0, None), 10.0),
        ("10 Hz, no camera, 50 solver iterations", run_attempt(args.scene, 10.0, None, solver_iterations=50), 10.0),
        ("10 Hz, camera 2 Hz 320x240 + perception", run_attempt(args.scene, 10.0, 2.0), 5.0),
        ("30 Hz, no camera", run_attempt(args.scene, 30.0, None), 10.0),
    ]
    print(f"scene {args.scene}, scripted operator at 5 cm/s, physics 240 Hz, solver iterations "
          f"{runs[0][1]['solver_iterations']} ({runs[0][1]['held_solver_iterations']} while holding)")
    print(f"{'attempt':42s} {'sim s':>7s} {'wall s':>7s} {'x real':>7s} {'target':>7s} {'status':>8s}")
    for label, r, target in runs:
        rtf = r["sim_s"] / r["wall_s"]
        print(
            f"{label:42s} {r['sim_s']:7.1f} {r['wall_s']:7.2f} {rtf:7.1f} {'>=' + str(int(target)):>7s} "
            f"{r['status']:>8s}"
        )
    print("\nwhere the time goes (ms per control tick | ms per simulated second)")
    print(f"{'attempt':42s} " + " ".join(f"{k:>18s}" for k in runs[0][1]["parts"]))
    for label, r, _ in runs:
        cells = []
        for v in r["parts"].values():
            cells.append(f"{1000 * v / r['ticks']:7.2f} | {1000 * v / r['sim_s']:7.1f}")
        print(f"{label:42s} " + " ".join(f"{c:>18s}" for c in cells))
    print(f"(renderer used: {runs[1][1]['renderer']})")

    print("\nrenderer per-frame cost (median ms, RGB + depth + segmentation)")
    for w, h in ((320, 240), (640, 480)):
        egl = frame_cost("egl", w, h, args.frames)
        tiny = frame_cost("tiny", w, h, args.frames)
        egl_s = "n/a (plugin did not load)" if egl is None else f"{egl:.1f}"
        ratio = f"  (TinyRenderer / EGL = {tiny / egl:.2f})" if egl else ""
        print(f"  {w}x{h}: EGL {egl_s}   TinyRenderer {tiny:.1f}{ratio}")


if __name__ == "__main__":
    main()
