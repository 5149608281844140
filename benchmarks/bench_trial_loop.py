"""The control loop's tick time during simulated VOSA attempts, and the cost of logging a tick (design 5).

    .venv/bin/python benchmarks/bench_trial_loop.py [--seconds 20] [--task pick_and_place]

For 10 Hz and 30 Hz control, with VOSA perception on every tick and at 2 Hz, one attempt in the PyBullet
world (headless, the protocol's camera resolution) driven by a scripted stick; prints the wall-clock tick
time's median, 99th percentile and maximum in milliseconds (a tick = read the device, map, policy step with
perception when a frame came, log, world step with rendering when asked, status), the share of ticks under
33.3 ms, the process CPU time per tick (less sensitive to other load on the machine than wall time), and
whether 30 Hz holds (99th percentile under 33.3 ms: the loop could keep a real-time 30 Hz world
on time). Then the logging cost per tick: building the trajectory row and enqueueing it to the study
database's trajectory writer (what the control loop pays; the writing itself is on the writer's thread).
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
PROTOCOL = ROOT / "protocols" / "paper.toml"
BUDGET_30HZ_MS = 1000.0 / 30.0

# A stick history that moves the arm around the table in both modes (SDL convention: y down +).
SCRIPT = """
0.3, stick=(0,-1)
3.0, stick=(-0.7,-0.7)
6.0, release
6.5, press=B
7.0, stick=(0,1)
9.0, release
9.5, press=B
10.0, stick=(1,0)
14.0, release
"""


def run_case(protocol, scene, rate_hz: float, perception_hz: float, seconds: float, store) -> dict[str, float]:
    from study.inputs.scripted import ScriptedDevice, parse_script
    from study.scenes import scene_perception_config
    from study.trial import run_attempt
    from study.worlds.pybullet_world import PyBulletWorld
    from vosa.assistance import make_policy
    from vosa.counting import make_counter

    world = PyBulletWorld(
        control_rate_hz=rate_hz,
        camera_width=protocol.camera.width,
        camera_height=protocol.camera.height,
    )
    try:
        # The policy throttles its own perception too: give it the case's rate.
        config = dataclasses.replace(protocol.assistance_config("vosa"), perception_rate_hz=perception_hz)
        policy = make_policy("vosa", config, placement_intents=scene.placement_intents, has_placing=scene.has_placing,
                             perception=scene_perception_config(scene), counter=make_counter("geometric"))
        device = ScriptedDevice(parse_script(SCRIPT))
        device.open()
        attempt_id = store.begin_attempt("B01", protocol.tasks[0].name, "vosa", phase="task")
        writer = store.trajectory_writer(attempt_id)
        frames = [0]
        world_s: list[float] = []
        policy_s: list[float] = []
        step, policy_step = world.step, policy.step

        # Time the two big parts of a tick apart: the simulator's step (physics + rendering a frame) and the
        # policy's step (prediction, arbitration and, when a frame came, perception). On hardware the frame
        # comes from the camera, so policy + the rest is what the loop itself costs.
        def timed_step(command, want_frame=False):
            frames[0] += bool(want_frame)
            t = time.perf_counter()
            obs = step(command, want_frame)
            world_s.append(time.perf_counter() - t)
            return obs

        def timed_policy(inputs):
            t = time.perf_counter()
            out = policy_step(inputs)
            policy_s.append(time.perf_counter() - t)
            return out

        world.step = timed_step  # type: ignore[method-assign]
        policy.step = timed_policy  # type: ignore[method-assign]
        t0, cpu0 = time.perf_counter(), time.process_time()
        result = run_attempt(
            world, device, policy, scene, control_rate_hz=rate_hz, perception_rate_hz=perception_hz,
            time_limit_s=seconds, on_sample=writer.append,
            on_intents=lambda t, s: store.record_intents(attempt_id, t, s), seed=1,
        )  # fmt: skip
        wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
        writer.close()
        store.finish_attempt(attempt_id, result.outcome, result.reason, result.measures())
    finally:
        world.close()
    ms = result.tick_wall_s * 1000.0
    n = len(ms)
    without_world = ms - np.asarray(world_s[:n]) * 1000.0
    return {
        "world": float(np.mean(world_s) * 1000.0),
        "policy": float(np.mean(policy_s) * 1000.0),
        "loop_p99": float(np.percentile(without_world, 99)),
        "rest": float(np.mean(without_world - np.asarray(policy_s[:n]) * 1000.0)),
        "ticks": float(result.ticks),
        "median": float(np.median(ms)),
        "p99": float(np.percentile(ms, 99)),
        "max": float(ms.max()),
        "under": float(np.mean(ms < BUDGET_30HZ_MS)),
        "realtime": seconds / wall,
        "cpu": 1000.0 * cpu / max(1, result.ticks),
        "frames": float(frames[0]),
    }


def logging_cost(store, n: int = 3000) -> tuple[float, float]:
    """Microseconds per tick: building the row (sample_row) and enqueueing it (TrajectoryWriter.append)."""
    from study.trial import sample_row
    from study.worlds.base import Observation
    from vosa.assistance import AssistanceOutput, Diagnostics
    from vosa.joystick import GripperAction, HumanCommand

    k = 3
    diag = Diagnostics(
        phase="grasping", alpha=0.4, predicted_index=1, predicted_goal=np.array([0.6, 0.3, 0.05]),
        goals=np.random.default_rng(0).random((k, 3)), confidences=np.array([0.2, 0.6, 0.1]),
        u_h=np.array([1.0, 0.0, 0.0]), u_r=np.array([0.0, 1.0, 0.0]), u=np.array([0.6, 0.4, 0.0]),
    )  # fmt: skip

    out = AssistanceOutput(np.array([0.03, 0.02, 0.0]), GripperAction.NONE, False, diag)
    obs = Observation(1.0, np.array([0.5, 0.2, 0.3]), np.array([0, 0, 0, 1.0]), False)
    human = HumanCommand(direction=np.array([1.0, 0.0, 0.0]))
    attempt_id = store.begin_attempt("B01", store.protocol.tasks[0].name, "vosa", phase="task")
    writer = store.trajectory_writer(attempt_id)
    rows = []
    t0 = time.perf_counter()
    for _ in range(n):
        rows.append(sample_row(obs, human, out))
    build = (time.perf_counter() - t0) / n * 1e6
    t0 = time.perf_counter()
    for row in rows:
        writer.append(row)
    enqueue = (time.perf_counter() - t0) / n * 1e6
    writer.close()
    store.finish_attempt(attempt_id, "aborted", "benchmark", {})
    return build, enqueue


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per attempt")
    parser.add_argument("--task", default="pick_and_place", help="a task of protocols/paper.toml")
    args = parser.parse_args()

    from study.protocol import load_protocol
    from study.storage import StudyStore

    protocol = load_protocol(PROTOCOL)
    task = protocol.task(args.task)
    scene = task.load_scene()
    with tempfile.TemporaryDirectory() as tmp:
        store = StudyStore.create(Path(tmp) / "bench.db", protocol)
        store.enroll("B01")
        print(f"trial loop, VOSA, task {args.task}, {args.seconds:g} s simulated per case, camera "
              f"{protocol.camera.width}x{protocol.camera.height}, headless PyBullet")  # fmt: skip
        print(f"{'control':>8} {'perception':>11} {'ticks':>6} {'frames':>6} {'median ms':>10} {'p99 ms':>8} "
              f"{'max ms':>8} {'<33.3 ms':>9} {'cpu ms/tick':>12} {'x real time':>12}")  # fmt: skip
        held = {}
        rows = []
        for rate in (10.0, 30.0):
            for perception, label in ((rate, "every tick"), (2.0, "2 Hz")):
                r = run_case(protocol, scene, rate, perception, args.seconds, store)
                rows.append(((rate, label), r))
                print(f"{rate:>6.0f}Hz {label:>11} {r['ticks']:>6.0f} {r['frames']:>6.0f} {r['median']:>10.1f} "
                      f"{r['p99']:>8.1f} {r['max']:>8.1f} {100 * r['under']:>8.1f}% {r['cpu']:>12.1f} "
                      f"{r['realtime']:>11.1f}x")  # fmt: skip
                if rate == 30.0:
                    held[label] = r["p99"] < BUDGET_30HZ_MS
        print(f"\n{'control':>8} {'perception':>11} {'world step ms':>14} {'policy step ms':>15} {'rest ms':>8} "
              f"{'p99 tick without the world ms':>30}")  # fmt: skip
        for (rate, label), r in rows:
            print(f"{rate:>6.0f}Hz {label:>11} {r['world']:>14.2f} {r['policy']:>15.2f} {r['rest']:>8.3f} "
                  f"{r['loop_p99']:>30.2f}")  # fmt: skip
        for label, ok in held.items():
            print(f"30 Hz with perception {label}: {'holds' if ok else 'does NOT hold'} (p99 tick < 33.3 ms)")
        for (rate, label), r in rows:
            if rate == 30.0:
                verdict = "holds" if r["loop_p99"] < BUDGET_30HZ_MS else "does NOT hold"
                print(f"30 Hz with perception {label}, without the simulator's step (a real camera): {verdict} "
                      f"(p99 {r['loop_p99']:.1f} ms)")
        build, enqueue = logging_cost(store)
        print(f"logging per tick: build row {build:.1f} us + enqueue {enqueue:.1f} us = {build + enqueue:.1f} us")
        store.close()


if __name__ == "__main__":
    main()
