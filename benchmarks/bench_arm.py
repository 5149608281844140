"""The arm controller's cost per control tick: microseconds per call of ``ArmController._resolved_rate`` and of
``ArmController.step`` (the resolved rate and the motor command), with FULL's solve (an inverse and a
pseudo-inverse) and FAST's (one SVD), on one world built once.

    .venv/bin/python benchmarks/bench_arm.py [--reference DIR] [--calls 3000] [--repeats 5]

``--reference DIR``: another checkout of this repository (e.g. ``git worktree add /tmp/ref <commit>``); its
``study/worlds/sim_arm.py`` and ``gen3.py`` are loaded beside this tree's and timed on the same world, side by
side, and each pair is checked to command the same joint velocities to the last bit (the simulated people's
decisions follow from them). Each figure is the best of ``--repeats`` runs of ``--calls`` calls; the world is
not stepped between calls, so every call solves the same tick (the arm moving at 5 cm/s under the speed cap).
"""

from __future__ import annotations

import argparse
import functools
import sys
import timeit
import types
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np

import study.worlds.sim_arm as this_arm
from study.scenes import load_scene, scene_path
from study.worlds.base import WorldCommand
from study.worlds.pybullet_world import PyBulletWorld
from study.worlds.sim_settings import FAST

VELOCITY = np.array([0.03, -0.035, 0.02])  # m/s, about 5 cm/s


def _load_reference(root: Path) -> types.ModuleType:
    """The reference checkout's sim_arm, importing that checkout's gen3 (the rest from this tree)."""
    modules = {}
    for name in ("gen3", "sim_arm"):
        path = root / "study" / "worlds" / f"{name}.py"
        source = path.read_text().replace("from study.worlds import gen3", "import _reference_gen3 as gen3")
        module = types.ModuleType(f"_reference_{name}")
        sys.modules[module.__name__] = module
        exec(compile(source, str(path), "exec"), module.__dict__)
        modules[name] = module
    return modules["sim_arm"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--reference", type=Path, help="another checkout, timed side by side")
    ap.add_argument("--calls", type=int, default=3000)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    variants = [("this tree", this_arm)]
    if args.reference is not None:
        variants.insert(0, (f"{args.reference}", _load_reference(args.reference)))

    world = PyBulletWorld(renderer="tiny", settings=FAST)
    scene = load_scene(scene_path("pick_and_place"))
    world.reset(scene, seed=0)
    for _ in range(10):  # under way: the reference ahead of the TCP, the integral acting
        world.step(WorldCommand(velocity=VELOCITY))
    q_home = world.sensing_joint_positions(scene)
    cap = world.speed_limit_m_s

    def controller(module: types.ModuleType, one_svd: bool) -> this_arm.ArmController:
        arm: this_arm.ArmController = module.ArmController(
            world.client, world.robot, world._arm, world._tcp_link, world._movable, world.dt,
            world.home_speed_m_s, one_svd=one_svd,
        )
        arm.reset(q_home)
        return arm

    def per_call_us(fn) -> float:
        return min(timeit.repeat(fn, number=args.calls, repeat=args.repeats)) / args.calls * 1e6

    print(f"us per call, best of {args.repeats} x {args.calls}")
    print(f"{'solve':18s} {'code':40s} {'_resolved_rate':>15s} {'step':>8s}")
    for one_svd, solve in ((False, "FULL: inv + pinv"), (True, "FAST: one SVD")):
        commanded = []
        for label, module in variants:
            arm = controller(module, one_svd)
            rate = per_call_us(functools.partial(arm._resolved_rate, VELOCITY, cap))
            arm = controller(module, one_svd)
            step = per_call_us(functools.partial(arm.step, VELOCITY, cap, 0.0))
            print(f"{solve:18s} {label[-40:]:40s} {rate:15.1f} {step:8.1f}")
            arm = controller(module, one_svd)
            arm.step(VELOCITY, cap, 0.0)
            commanded.append(arm.commanded.tobytes())
        if len(commanded) == 2:
            print(f"{'':18s} same joint velocities to the last bit: {commanded[0] == commanded[1]}")


if __name__ == "__main__":
    main()
