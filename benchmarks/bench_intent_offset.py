"""VOSA's intents against the objects' centres, with and without the protocol's intent offset, per scene.

Run: ``.venv/bin/python benchmarks/bench_intent_offset.py [--protocol protocols/paper.toml] [--source both]
[--seeds 3]``

For every scene the protocol names (tasks and practice), the arm at the scene's sensing pose: one wrist-camera
frame goes through ``vosa.perception.perceive`` with the scene's crop and the geometric counter, once with no
offset and once with the protocol's ``[perception] intent_offset_m``. Each object present is matched one to one
to an intent (Hungarian, on distance); the error is intent minus the object's centre (its body's centre: the
footprint's centre at mid-height, where SAG's goals lie), base frame. Printed per scene: objects, how many were
counted, and for each of x, y, z the mean (signed) and the largest absolute error, in centimetres, without and
with the offset; over ``--seeds`` depth-noise seeds. Shelving is also measured after the roommate's last
delivery (the world run hands-off to 25 s).

Sources: ``sim`` renders in PyBullet (``study.worlds``; the EGL renderer when it loads); ``synthetic`` ray-casts
the same objects (cans and bottles as cylinders, boxes as boxes, no fixtures) from the same camera pose with
``vosa.synthetic`` (no simulator needed); ``both`` (default) prints both tables.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from study.protocol import load_protocol
from study.session import scene_perception_config
from vosa.counting import GeometricCounter
from vosa.perception import PerceptionConfig, perceive

ROOMMATE_DONE_S = 25.0


def matched_errors(found: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """(M, 3) intent minus centre for the one-to-one matching of least total distance (M = matched objects)."""
    if len(found) == 0 or len(centres) == 0:
        return np.zeros((0, 3))
    cost = np.linalg.norm(centres[:, None, :] - found[None, :, :], axis=2)
    rows, cols = linear_sum_assignment(cost)
    return found[cols] - centres[rows]


@dataclasses.dataclass
class Row:
    """One scene's figures: objects present, counts, and the matched errors without / with the offset (m)."""

    name: str
    objects: int = 0
    frames: int = 0
    counted_right: int = 0
    frozen: int = 0
    plain: list[np.ndarray] = dataclasses.field(default_factory=list)
    offset: list[np.ndarray] = dataclasses.field(default_factory=list)

    def add(
        self, frame: object, centres: np.ndarray, plain_cfg: PerceptionConfig, offset_cfg: PerceptionConfig
    ) -> None:
        counter = GeometricCounter()
        self.objects = len(centres)
        self.frames += 1
        plain = perceive(frame, plain_cfg, counter)
        offset = perceive(frame, offset_cfg, counter)
        self.frozen += int(plain.frozen)
        self.counted_right += int(plain.count == len(centres))
        self.plain.append(matched_errors(plain.positions, centres))
        self.offset.append(matched_errors(offset.positions, centres))


def sim_rows(protocol: object, seeds: int) -> list[Row]:
    """Figures from PyBullet frames (the world at each scene's sensing pose)."""
    from study.worlds.base import WorldCommand
    from study.worlds.pybullet_world import PyBulletWorld

    base = protocol.perception_config()
    plain_base = dataclasses.replace(base, intent_offset_m=(0.0, 0.0, 0.0))
    rows = []
    with PyBulletWorld(renderer="auto") as world:
        for name, scene in protocol.load_scenes().items():
            cases = [(Path(name).stem, 0.0)]
            if getattr(scene, "roommate", ()):
                cases.append((f"{Path(name).stem} (after the roommate)", ROOMMATE_DONE_S))
            for label, until in cases:
                row = Row(label)
                for seed in range(seeds):
                    world.reset(scene, seed=seed)
                    # Hands off: the arm stays at the sensing pose while the roommate delivers.
                    while world.time < until - 1e-9:
                        world.step(WorldCommand())
                    frame = world.render_wrist()
                    centres = np.array([st.position for st in world.ground_truth().objects.values()
                                        if st.present and not st.held])
                    row.add(frame, centres, scene_perception_config(scene, plain_base),
                            scene_perception_config(scene, base))
                rows.append(row)
    return rows


def synthetic_rows(protocol: object, seeds: int) -> list[Row]:
    """Figures from ray-cast frames of the same objects, seen from the same camera pose (no simulator)."""
    from study.worlds.pybullet_world import PyBulletWorld
    from vosa.synthetic import Box, Cylinder, DepthModel, TableScene, render

    base = protocol.perception_config()
    plain_base = dataclasses.replace(base, intent_offset_m=(0.0, 0.0, 0.0))
    rows = []
    with PyBulletWorld(renderer="tiny") as world:
        intrinsics = world.intrinsics
        for name, scene in protocol.load_scenes().items():
            world.reset(scene, seed=0)  # only for the camera's pose at the sensing pose
            pose = world.camera_pose()
            table_h = float(scene.table.height)
            shapes, centres = [], []
            for obj in scene.objects:
                if not obj.present:
                    continue
                xy = (float(obj.position[0]), float(obj.position[1]))
                size = np.asarray(obj.size, dtype=float)
                if obj.kind == "box":
                    shapes.append(Box(xy, (float(size[0]), float(size[1]), float(size[2])), float(obj.yaw)))
                else:
                    shapes.append(Cylinder(xy, float(size[0]) / 2, float(size[2])))
                centres.append((xy[0], xy[1], table_h + float(size[2]) / 2))
            synthetic = TableScene(objects=tuple(shapes), table_height=table_h)
            row = Row(Path(name).stem)
            for seed in range(seeds):
                frame = render(synthetic, intrinsics, pose, depth_model=DepthModel(), rng=np.random.default_rng(seed))
                row.add(frame, np.array(centres), scene_perception_config(scene, plain_base),
                        scene_perception_config(scene, base))
            rows.append(row)
    return rows


def print_table(title: str, rows: list[Row], offset: tuple[float, float, float]) -> None:
    print(title)
    print(f"  offset (protocol): {tuple(round(v, 4) for v in offset)} m; errors intent - centre in cm, "
          "mean (signed) / max |error|")
    header = f"  {'scene':<34} {'obj':>3} {'k ok':>5}   {'without offset: x':>18} {'y':>11} {'z':>11}" \
             f"   {'with offset: x':>15} {'y':>11} {'z':>11}"
    print(header)
    for r in rows:
        cells = []
        for errs in (r.plain, r.offset):
            e = np.concatenate(errs) * 100 if errs and any(len(x) for x in errs) else np.zeros((0, 3))
            for a in range(3):
                cells.append(f"{e[:, a].mean():+5.1f}/{np.abs(e[:, a]).max():4.1f}" if len(e) else "    -/-   ")
        counted = f"{r.counted_right}/{r.frames}" + ("F" if r.frozen else "")
        print(f"  {r.name:<34} {r.objects:>3} {counted:>5}   {cells[0]:>18} {cells[1]:>11} {cells[2]:>11}"
              f"   {cells[3]:>15} {cells[4]:>11} {cells[5]:>11}")
    plain = [e for r in rows for e in r.plain if len(e)]
    off = [e for r in rows for e in r.offset if len(e)]
    if plain and off:
        p, o = np.concatenate(plain), np.concatenate(off)
        print(f"  all objects: mean distance to the centre {np.linalg.norm(p, axis=1).mean() * 100:.1f} cm without, "
              f"{np.linalg.norm(o, axis=1).mean() * 100:.1f} cm with the offset; max "
              f"{np.linalg.norm(p, axis=1).max() * 100:.1f} / {np.linalg.norm(o, axis=1).max() * 100:.1f} cm")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--protocol", default=str(Path(__file__).resolve().parent.parent / "protocols/paper.toml"))
    parser.add_argument("--source", choices=("sim", "synthetic", "both"), default="both")
    parser.add_argument("--seeds", type=int, default=3)
    args = parser.parse_args()
    protocol = load_protocol(args.protocol)
    offset = protocol.perception.intent_offset_m
    if args.source in ("synthetic", "both"):
        print_table("synthetic front views (vosa.synthetic, the scenes' objects, no fixtures):",
                    synthetic_rows(protocol, args.seeds), offset)
    if args.source in ("sim", "both"):
        print_table("PyBullet (study.worlds, the scenes as built):", sim_rows(protocol, args.seeds), offset)


if __name__ == "__main__":
    main()
