"""Benchmark the simulated participants: the pilot's wall time, and the operator on every task x treatment.

    .venv/bin/python benchmarks/bench_pilot.py                          # pilot, 18 participants, 2 jobs, old and new
    .venv/bin/python benchmarks/bench_pilot.py --participants 4 --jobs 1 # the issue's side-by-side figure
    .venv/bin/python benchmarks/bench_pilot.py --participants 4 --jobs 1 --baseline c397e18  # and the old code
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
2 minutes on 2 cores, ``make pilot``). ``--baseline REV`` first runs the same pilot on the code of git revision
REV (issue 20's baseline is c397e18, the main before the world settings existed): ``git archive`` unpacks it into
a temporary folder and its own ``benchmarks/bench_pilot.py`` runs there under this interpreter, so the old code's
CPU per participant stands beside the presets' in the same run, on the same machine, with the same seed and the
same (hand-set) people; the ratios are then to it. ``--population FILE`` runs the presets on a population file's
people instead of the hand-set ones (not with ``--baseline``: the old code has only the hand-set people).
Profile mode runs one participant's whole session in this process under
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
import re
import resource
import sqlite3
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Iterator
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def bench_pilot(protocol: Path, participants: int, jobs: int, seed: int, settings: list[str],
                baseline: str | None = None, population: Path | None = None) -> None:
    from study.worlds.sim_settings import SETTINGS_ENV

    cpu: dict[str, float] = {}
    if baseline is not None:
        print(f"== the code at {baseline} (its own world and benchmark)", flush=True)
        cpu[f"code at {baseline}"] = bench_baseline(baseline, protocol, participants, jobs, seed)
    for name in settings:
        print(f"== world settings {name!r} ({SETTINGS_ENV}={name})", flush=True)
        with _settings_env(name):
            cpu[name] = bench_pilot_once(protocol, participants, jobs, seed, population)
    print(f"CPU per participant ({participants} participants, {jobs} job(s), seed {seed}, the same machine): "
          + ", ".join(f"{name} {value:.1f} s" for name, value in cpu.items()))
    names = list(cpu)
    for name in names[1:]:
        ratio = cpu[name] / cpu[names[0]]
        print(f"ratio {name} / {names[0]}: {ratio:.2f} ({1 / ratio:.1f} x less CPU)")


def bench_baseline(rev: str, protocol: Path, participants: int, jobs: int, seed: int) -> float:
    """Run the pilot benchmark of git revision ``rev``'s own code; its workers' CPU s per participant.

    The revision is unpacked with ``git archive`` (nothing in this checkout changes) and its
    ``benchmarks/bench_pilot.py`` runs under this interpreter with the unpacked folder first on the path; the
    protocol is the revision's file of the same name. Its output is passed through; its "cpu: workers" line
    gives the figure.
    """
    with tempfile.TemporaryDirectory(prefix="bench_pilot_baseline_") as tmp:
        archive = subprocess.run(["git", "-C", str(REPO), "archive", "--format=tar", rev], capture_output=True)
        if archive.returncode != 0:
            sys.exit(f"--baseline {rev}: git archive failed: {archive.stderr.decode().strip()}")
        subprocess.run(["tar", "-x", "-C", tmp], input=archive.stdout, check=True)
        script = Path(tmp) / "benchmarks" / "bench_pilot.py"
        if not script.exists():
            sys.exit(f"--baseline {rev}: the revision has no benchmarks/bench_pilot.py")
        env = {k: v for k, v in os.environ.items() if k != "VOSA_SIM_SETTINGS"}
        env["PYTHONPATH"] = tmp
        run = subprocess.run(
            [sys.executable, str(script), "--protocol", str(Path(tmp) / "protocols" / protocol.name),
             "--participants", str(participants), "--jobs", str(jobs), "--seed", str(seed)],
            cwd=tmp, env=env, capture_output=True, text=True)
    print(run.stdout, end="", flush=True)
    found = re.search(r"cpu: workers [0-9.]+ s user\+sys \(([0-9.]+) s per participant\)", run.stdout)
    if run.returncode != 0 or found is None:
        sys.exit(f"--baseline {rev}: its benchmark failed (exit {run.returncode}): {run.stderr.strip()[-2000:]}")
    return float(found.group(1))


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


def bench_pilot_once(protocol: Path, participants: int, jobs: int, seed: int, population: Path | None = None) -> float:
    """One pilot with the world settings of this process's environment (and the people of the population file
    ``population``, default the hand-set ones); the workers' CPU s per participant."""
    from study.pilot import check_pilot_database, run_pilot
    from study.population_file import load_population_file

    with tempfile.TemporaryDirectory(prefix="bench_pilot_") as tmp:
        db, out = Path(tmp) / "pilot.db", Path(tmp) / "out"
        from study.mode_switching import HERLANT_2016_SHARE, mode_switch_share

        before_children = resource.getrusage(resource.RUSAGE_CHILDREN)
        before_self = resource.getrusage(resource.RUSAGE_SELF)
        started = time.perf_counter()
        people = None if population is None else load_population_file(population)
        summary = run_pilot(participants, protocol, db, out, seed=seed, jobs=jobs, population_file=people)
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
    parser.add_argument("--baseline", metavar="REV",
                        help="first run the pilot on the code of this git revision (issue 20's: c397e18)")
    parser.add_argument("--population", type=Path, help="a population file for the presets' pilots")
    args = parser.parse_args()
    if args.baseline and args.population:
        parser.error("--baseline compares the same people, and the old code has only the hand-set ones: "
                     "leave out --population")
    settings = [s.strip() for s in args.settings.split(",") if s.strip()]
    if args.profile:
        with _settings_env(settings[0]):
            bench_profile(args.protocol, args.code, args.seed, args.top)
    elif args.matrix:
        bench_matrix(args.protocol, [c.strip() for c in args.codes.split(",") if c.strip()], args.seed)
    else:
        bench_pilot(args.protocol, args.participants, args.jobs, args.seed, settings, args.baseline, args.population)


if __name__ == "__main__":
    main()
