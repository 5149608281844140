"""The control loop's work outside the world, per tick: the simulated operator, the policy, the mapping, the row.

    .venv/bin/python benchmarks/bench_control_tick.py                    # one participant, FAST world settings
    .venv/bin/python benchmarks/bench_control_tick.py --against /tmp/old # and the code in /tmp/old, side by side

Runs one simulated participant's whole session (``study.pilot.run_participant``, the paper protocol, seed 0, the
world settings of ``--settings``) in this process and times, in CPU microseconds per control tick (thread CPU
time, so a loaded machine's waits are left out), each part of ``study.trial.run_attempt``'s tick: the operator's
``observe`` and ``read``, the policy's ``step`` (its perception apart: VOSA's first frame imports scikit-learn
once per process), the joystick mapping, the trajectory row and its enqueueing, the world's ground truth, and the
loop's work outside the world in all (``run_attempt`` less the world's ``step``, ``reset`` and ``status``). Each
timed call adds about a microsecond of clock reads, the same for any code. ``--against DIR`` runs the same
measurement on the code checked out in DIR (an export of another commit, e.g. ``git archive main | tar -x -C
DIR``) in a second process, one after the other, and prints both columns and their ratio. The participant's
outcome is printed for each, so a change that alters the simulated numbers shows. Figures only.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]

# (label, module, attribute path) of each timed call; "run_attempt" is the whole tick loop of every attempt.
TIMED = [
    ("operator observe", "study.simulated.operator", "SimulatedOperator.observe"),
    ("operator read", "study.simulated.operator", "SimulatedOperator.read"),
    ("policy step", "vosa.assistance", "AssistancePolicy.step"),
    ("  of which perception", "vosa.perception", "perceive"),
    ("joystick mapping", "vosa.joystick", "JoystickMapper.map"),
    ("trajectory row", "study.trial", "sample_row"),
    ("row enqueued", "study.storage.trajectory", "TrajectoryWriter.append"),
    ("world ground truth", "study.worlds.pybullet_world", "PyBulletWorld.ground_truth"),
    ("world step", "study.worlds.pybullet_world", "PyBulletWorld.step"),
    ("world reset", "study.worlds.pybullet_world", "PyBulletWorld.reset"),
    ("world status", "study.worlds.pybullet_world", "PyBulletWorld.status"),
    ("run_attempt", "study.trial", "run_attempt"),
]
WORLD = ("world step", "world reset", "world status")


def _timed(fn: Callable[..., Any], label: str, spent: Counter[str], calls: Counter[str]) -> Callable[..., Any]:
    clock = time.thread_time

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        start = clock()
        try:
            return fn(*args, **kwargs)
        finally:
            spent[label] += clock() - start
            calls[label] += 1

    return wrapper


def measure(settings: str, seed: int) -> dict[str, Any]:
    """Run participant P01 of a fresh pilot here; CPU seconds per timed call, the tick count and the outcome."""
    import importlib

    os.environ["VOSA_SIM_SETTINGS"] = settings
    spent: Counter[str] = Counter()
    calls: Counter[str] = Counter()
    for label, module_name, path in TIMED:
        owner: Any = importlib.import_module(module_name)
        *outer, name = path.split(".")
        for part in outer:
            owner = getattr(owner, part)
        setattr(owner, name, _timed(getattr(owner, name), label, spent, calls))
    import study.session
    import study.trial
    from study.pilot import prepare_pilot, run_participant

    study.session.run_attempt = study.trial.run_attempt  # the session's own reference, timed too
    with tempfile.TemporaryDirectory() as tmp:
        db = Path(tmp) / "pilot.db"
        prepare_pilot(db, Path.cwd() / "protocols" / "paper.toml", 1, seed)  # the measured checkout's protocol
        result = run_participant(str(db), "P01", seed)
    return {"spent": dict(spent), "calls": dict(calls), "ticks": calls["operator read"], "outcome": list(result)}


def _per_tick(m: dict[str, Any]) -> dict[str, float]:
    ticks = max(1, m["ticks"])
    us = {label: 1e6 * m["spent"].get(label, 0.0) / ticks for label, _, _ in TIMED}
    us["outside the world"] = us["run_attempt"] - sum(us[w] for w in WORLD)
    return us


def _run_in(code_root: Path, settings: str, seed: int) -> dict[str, Any]:
    env = dict(os.environ, PYTHONPATH=str(code_root))
    out = subprocess.run([sys.executable, __file__, "--settings", settings, "--seed", str(seed), "--json"],
                         env=env, cwd=code_root, check=True, capture_output=True, text=True)
    measured: dict[str, Any] = json.loads(out.stdout.strip().splitlines()[-1])
    return measured


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--settings", default="fast", help="world settings preset (VOSA_SIM_SETTINGS)")
    parser.add_argument("--seed", type=int, default=0, help="pilot seed")
    parser.add_argument("--against", type=Path, help="another checkout's root, measured side by side")
    parser.add_argument("--json", action="store_true", help=argparse.SUPPRESS)  # one process's raw figures
    args = parser.parse_args()
    if args.json:
        print(json.dumps(measure(args.settings, args.seed)))
        return
    columns = {"this tree": _run_in(REPO, args.settings, args.seed)}
    if args.against is not None:
        columns[str(args.against)] = _run_in(args.against.resolve(), args.settings, args.seed)
    figures = {name: _per_tick(m) for name, m in columns.items()}
    print(f"CPU microseconds per control tick, participant P01, seed {args.seed}, {args.settings} world settings")
    for name, m in columns.items():
        print(f"  {name}: {m['ticks']} ticks, session {m['outcome'][1]} ({m['outcome'][2]}/{m['outcome'][3]} steps)")
    names = list(figures)
    print(f"{'':24}" + "".join(f"{n[-14:]:>16}" for n in names) + ("    ratio" if len(names) == 2 else ""))
    for label in ["outside the world", *(label for label, _, _ in TIMED)]:
        row = [figures[n][label] for n in names]
        ratio = f"{row[0] / row[1]:9.2f}" if len(row) == 2 and row[1] > 0 else ""
        print(f"{label:24}" + "".join(f"{v:16.1f}" for v in row) + ratio)


if __name__ == "__main__":
    main()
