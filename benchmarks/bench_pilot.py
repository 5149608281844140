"""Benchmark the simulated participants: the pilot's wall time, and the operator on every task x treatment.

    .venv/bin/python benchmarks/bench_pilot.py                          # pilot, 18 participants, 2 jobs, old and new
    .venv/bin/python benchmarks/bench_pilot.py --participants 4 --jobs 1 # the issue's side-by-side figure
    .venv/bin/python benchmarks/bench_pilot.py --settings fast           # the FAST world settings only
    .venv/bin/python benchmarks/bench_pilot.py --matrix --codes P01,P02  # every task x treatment, one attempt
    .venv/bin/python benchmarks/bench_pilot.py --profile --code P01      # one participant under cProfile

Pilot mode runs ``study.pilot.run_pilot`` on the protocol into a fresh temporary database once for each
simulation-settings preset named by ``--settings`` (default ``full,fast``: the world as it was at c397e18, the
default, and the one that spends the physics where contact is, ``study.worlds.sim_settings``; the same seed, one
after the other, so on the same machine; the workers get the preset through ``VOSA_SIM_SETTINGS``). For each it
prints the wall time, the CPU time of the workers (user + sys, from the reaped children) per participant and the
wall time that projects to on 2 idle cores (CPU / 2: on a shared machine the wall time says little), the
attempts' outcomes, the mean completion time and input magnitude per task and treatment, and the share of Teleop
time spent switching modes beside Herlant et al.'s 17.4 % (``study.mode_switching``); then the CPU per
participant of each preset side by side and their ratio (the target: 18 participants, the whole protocol, under
2 minutes on 2 cores, ``make pilot``). Profile mode runs one participant's whole session in this process under
cProfile (CPU time) with the first preset and prints the functions with the most own time, and the share of the
CPU time spent in the physics step (``stepSimulation``) and in rendering (``getCameraImage``). Matrix mode runs
one attempt per (task, treatment, participant) in the PyBullet world with the real policies (no database) and
prints, for each, the outcome, simulated and wall seconds, input magnitude, fights and hand-overs. Figures only;
nothing is asserted.
"""

from __future__ import annotations

import argparse
import contextlib
import cProfile
import io
import os
import pstats
import resource
import sqlite3
import statistics
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Iterator
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def bench_pilot(protocol: Path, participants: int, jobs: int, seed: int, settings: list[str]) -> None:
    from study.worlds.sim_settings import SETTINGS_ENV

    cpu: dict[str, float] = {}
    for name in settings:
        print(f"== world settings {name!r} ({SETTINGS_ENV}={name})", flush=True)
        with _settings_env(name):
            cpu[name] = bench_pilot_once(protocol, participants, jobs, seed)
    print(f"CPU per participant ({participants} participants, {jobs} job(s), seed {seed}, the same machine): "
          + ", ".join(f"{name} {cpu[name]:.1f} s" for name in settings))
    if len(settings) > 1:
        first, last = settings[0], settings[-1]
        print(f"ratio {last} / {first}: {cpu[last] / cpu[first]:.2f} ({cpu[first] / cpu[last]:.1f} x less CPU)")


@contextlib.contextmanager
def _settings_env(name: str) -> Iterator[None]:
    """Select the world's settings preset ``name`` for this process and the workers it spawns."""
    from study.worlds.sim_settings import SETTINGS_ENV, preset

    preset(name)  # an unknown name fails here, before a pilot starts
    saved = os.environ.get(SETTINGS_ENV)
    os.environ[SETTINGS_ENV] = name
    try:
        yield
    finally:
        if saved is None:
            os.environ.pop(SETTINGS_ENV, None)
        else:
            os.environ[SETTINGS_ENV] = saved


def bench_pilot_once(protocol: Path, participants: int, jobs: int, seed: int) -> float:
    """One pilot with the world settings of this process's environment; the workers' CPU s per participant."""
    from study.pilot import check_pilot_database, run_pilot

    with tempfile.TemporaryDirectory(prefix="bench_pilot_") as tmp:
        db, out = Path(tmp) / "pilot.db", Path(tmp) / "out"
        from study.mode_switching import HERLANT_2016_SHARE, mode_switch_share

        before_children = resource.getrusage(resource.RUSAGE_CHILDREN)
        before_self = resource.getrusage(resource.RUSAGE_SELF)
        started = time.perf_counter()
        summary = run_pilot(participants, protocol, db, out, seed=seed, jobs=jobs)
        wall = time.perf_counter() - started
        after_children = resource.getrusage(resource.RUSAGE_CHILDREN)
        after_self = resource.getrusage(resource.RUSAGE_SELF)
        workers_cpu = (after_children.ru_utime - before_children.ru_utime) + (
            after_children.ru_stime - before_children.ru_stime)
        main_cpu = (after_self.ru_utime - before_self.ru_utime) + (after_self.ru_stime - before_self.ru_stime)
        problems = check_pilot_database(db)
        switching = mode_switch_share(db)
        conn = sqlite3.connect(db)
        rows = conn.execute(
            "SELECT block, task, treatment, outcome, completion_time_s, input_magnitude FROM attempts"
        ).fetchall()
        conn.close()
    print(f"pilot: {participants} participants, {jobs} jobs, protocol {protocol.name}: {wall:.1f} s wall "
          f"({wall / 60:.2f} min; {wall / participants:.1f} s per participant); "
          f"{len(summary.completed)} completed; integrity problems: {len(problems)}")
    print(f"cpu: workers {workers_cpu:.1f} s user+sys ({workers_cpu / participants:.1f} s per participant), "
          f"main process {main_cpu:.1f} s; on 2 idle cores: {(workers_cpu + main_cpu) / 2 / 60:.2f} min projected")
    print(f"mode switching under Teleop (task attempts): {switching.share:.1%} of {switching.attempt_time_s:.0f} s "
          f"({switching.switches} switches in {switching.attempts} attempts, {switching.pause_s:.0f} s of pauses); "
          f"Herlant et al. 2016, able-bodied JACO users: {HERLANT_2016_SHARE:.1%}")
    cells: dict[tuple[str, str, str], list[tuple[str, float, float]]] = defaultdict(list)
    for block, task, treatment, outcome, t, mag in rows:
        cells[(block, task, treatment)].append((outcome, t or 0.0, mag or 0.0))
    print(f"{'block':9s} {'task':22s} {'treatment':9s} {'attempts':>8s} {'success':>7s} {'mean t s':>9s} "
          f"{'mean input':>10s}")
    for (block, task, treatment), items in sorted(cells.items()):
        ok = [i for i in items if i[0] == "success"]
        mean_t = statistics.mean(i[1] for i in ok) if ok else float("nan")
        mean_m = statistics.mean(i[2] for i in ok) if ok else float("nan")
        print(f"{block:9s} {task:22s} {treatment:9s} {len(items):8d} {len(ok):7d} {mean_t:9.1f} {mean_m:10.1f}")
    return workers_cpu / participants


def bench_matrix(protocol_path: Path, codes: list[str], seed: int) -> None:
    from study.protocol import load_protocol
    from study.session import build_policy
    from study.simulated import SimulatedOperator, draw_params, plan_from_scene, stable_seed
    from study.trial import run_attempt
    from study.worlds.from_protocol import simulated_world

    protocol = load_protocol(protocol_path)
    world = simulated_world(protocol)
    print(f"{'task':22s} {'treatment':9s} {'code':5s} {'outcome':8s} {'sim s':>7s} {'wall s':>7s} {'x real':>6s} "
          f"{'input':>7s} {'fights':>6s} {'handover':>8s}  reason")
    try:
        for task in protocol.tasks:
            scene = task.load_scene()
            for treatment in protocol.treatment_names:
                for code in codes:
                    op = SimulatedOperator(draw_params(seed, code), stable_seed("operator", seed, code),
                                           world.gripper, speed_m_s=protocol.speed_m_s)
                    op.begin_attempt(plan_from_scene(scene), f"task/{task.name}/{treatment}/attempt/1",
                                     table_height_m=scene.table.height)
                    policy = build_policy(protocol, treatment, scene)
                    started = time.perf_counter()
                    with op:
                        r = run_attempt(world, op, policy, scene, control_rate_hz=protocol.control_rate_hz,
                                        perception_rate_hz=protocol.perception_rate_hz,
                                        time_limit_s=task.time_limit_s, on_sample=lambda row: None,
                                        on_intents=lambda t, s: None, seed=1)
                    wall = time.perf_counter() - started
                    e = op.experience()
                    print(f"{task.name:22s} {treatment:9s} {code:5s} {r.outcome:8s} {r.completion_time_s:7.1f} "
                          f"{wall:7.1f} {r.completion_time_s / wall:6.1f} {r.input_magnitude:7.1f} "
                          f"{e.fight_episodes:6d} {e.handover_fraction:8.2f}  {r.reason}", flush=True)
    finally:
        world.close()


def bench_profile(protocol: Path, code: str, seed: int, top: int) -> None:
    from study.pilot import prepare_pilot, run_participant

    with tempfile.TemporaryDirectory(prefix="bench_pilot_") as tmp:
        db = Path(tmp) / "pilot.db"
        prepare_pilot(db, protocol, int(code.lstrip("P") or 1), seed)
        # CPU time, not wall time: on a shared machine the wall clock charges each function for the waits.
        profiler = cProfile.Profile(time.process_time)
        started = time.process_time()
        profiler.enable()
        result = run_participant(str(db), code, seed)
        profiler.disable()
        cpu = time.process_time() - started
    stats = pstats.Stats(profiler)
    own = {f"{name[2]}": t for name, (_, _, t, _, _) in stats.stats.items()}  # type: ignore[attr-defined]
    step = sum(t for n, t in own.items() if "stepSimulation" in n)
    render = sum(t for n, t in own.items() if "getCameraImage" in n)
    print(f"participant {code} (world settings {os.environ.get('VOSA_SIM_SETTINGS', 'full')}): {result[1]}, "
          f"{result[2]}/{result[3]} steps, {cpu:.1f} s CPU in this process; "
          f"physics step {step:.1f} s ({step / cpu:.0%}), rendering {render:.1f} s ({render / cpu:.0%})")
    text = io.StringIO()
    pstats.Stats(profiler, stream=text).sort_stats("tottime").print_stats(top)
    print(text.getvalue())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--protocol", type=Path, default=REPO / "protocols" / "paper.toml")
    parser.add_argument("--participants", type=int, default=18)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--matrix", action="store_true", help="every task x treatment, one attempt each")
    parser.add_argument("--codes", default="P01", help="participants for --matrix, comma-separated")
    parser.add_argument("--profile", action="store_true", help="one participant's session under cProfile")
    parser.add_argument("--code", default="P01", help="the participant for --profile")
    parser.add_argument("--top", type=int, default=25, help="functions --profile lists")
    parser.add_argument("--settings", default="full,fast",
                        help="world settings presets to run side by side (study.worlds.sim_settings), comma-separated")
    args = parser.parse_args()
    settings = [s.strip() for s in args.settings.split(",") if s.strip()]
    if args.profile:
        with _settings_env(settings[0]):
            bench_profile(args.protocol, args.code, args.seed, args.top)
    elif args.matrix:
        bench_matrix(args.protocol, [c.strip() for c in args.codes.split(",") if c.strip()], args.seed)
    else:
        bench_pilot(args.protocol, args.participants, args.jobs, args.seed, settings)


if __name__ == "__main__":
    main()
