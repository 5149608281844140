"""VOSA's intents against the objects' centres, with and without an intent offset, per scene.

Run: ``.venv/bin/python benchmarks/bench_intent_offset.py [--protocol protocols/paper.toml] [--source both]
[--seeds 3]``

For every scene the protocol names (tasks and practice), the arm at the scene's sensing pose: one wrist-camera
frame goes through ``vosa.perception.perceive`` with the scene's crop and the geometric counter, once with no
offset, then scored with no offset, with the authors' (0.025, -0.01, 0) and with the protocol's
``[perception] intent_offset_m`` when it differs (an offset only translates the intents). Each object present
is matched one to one to an intent (Hungarian, on distance); the error is intent minus the object's centre (its
body's centre: the footprint's centre at mid-height, where SAG's goals lie), base frame. Printed per scene:
objects, how many were counted, and per variant and axis the mean (signed) and the largest absolute error, in
centimetres; over ``--seeds`` depth-noise seeds. Shelving is also measured after the roommate's last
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
from study.scenes import scene_perception_config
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


AUTHORS_OFFSET = (0.025, -0.01, 0.0)


@dataclasses.dataclass
class Row:
    """One scene's figures: objects present, frames, counts, and per offset variant the matched errors (m)."""

    name: str
    offsets: dict[str, tuple[float, float, float]]
    objects: int = 0
    frames: int = 0
    counted_right: int = 0
    frozen: int = 0
    errors: dict[str, list[np.ndarray]] = dataclasses.field(default_factory=dict)

    def add(self, frame: object, centres: np.ndarray, config: PerceptionConfig) -> None:
        """Perceive ``frame`` with no offset (``config``'s is ignored); score every offset variant on it (an
        offset only translates the intents)."""
        result = perceive(frame, dataclasses.replace(config, intent_offset_m=(0.0, 0.0, 0.0)), GeometricCounter())
        self.objects = len(centres)
        self.frames += 1
        self.frozen += int(result.frozen)
        self.counted_right += int(result.count == len(centres))
        for label, offset in self.offsets.items():
            found = result.positions + np.asarray(offset) if len(result.positions) else result.positions
            self.errors.setdefault(label, []).append(matched_errors(found, centres))


def sim_rows(protocol: object, seeds: int, offsets: dict[str, tuple[float, float, float]]) -> list[Row]:
    """Figures from PyBullet frames (the world at each scene's sensing pose)."""
    from study.worlds.base import WorldCommand
    from study.worlds.pybullet_world import PyBulletWorld

    base = protocol.perception_config()
    rows = []
    with PyBulletWorld(renderer="auto") as world:
        for name, scene in protocol.load_scenes().items():
            cases = [(Path(name).stem, 0.0)]
            if scene.roommate:
                cases.append((f"{Path(name).stem} (after the roommate)", ROOMMATE_DONE_S))
            for label, until in cases:
                row = Row(label, offsets)
                for seed in range(seeds):
                    world.reset(scene, seed=seed)
                    # Hands off: the arm stays at the sensing pose while the roommate delivers.
                    while world.time < until - 1e-9:
                        world.step(WorldCommand())
                    frame = world.render_wrist()
                    centres = np.array([st.position for st in world.ground_truth().objects.values()
                                        if st.present and not st.held])
                    row.add(frame, centres, scene_perception_config(scene, base))
                rows.append(row)
    return rows


def synthetic_rows(protocol: object, seeds: int, offsets: dict[str, tuple[float, float, float]]) -> list[Row]:
    """Figures from ray-cast frames of the same objects, seen from the same camera pose (no simulator)."""
    from study.worlds.pybullet_world import PyBulletWorld
    from tests.support.synthetic_scene import synthetic_scene
    from vosa.synthetic import DepthModel, render

    base = protocol.perception_config()
    rows = []
    with PyBulletWorld(renderer="tiny") as world:
        intrinsics = world.intrinsics
        for name, scene in protocol.load_scenes().items():
            world.reset(scene, seed=0)  # only for the camera's pose at the sensing pose
            pose = world.camera_pose()
            synthetic, centres = synthetic_scene(scene)
            row = Row(Path(name).stem, offsets)
            for seed in range(seeds):
                frame = render(synthetic, intrinsics, pose, depth_model=DepthModel(), rng=np.random.default_rng(seed))
                row.add(frame, centres, scene_perception_config(scene, base))
            rows.append(row)
    return rows


def print_table(title: str, rows: list[Row]) -> None:
    print(title)
    labels = list(rows[0].offsets) if rows else []
    for label in labels:
        print(f"  {label:<9} offset {tuple(round(v, 4) for v in rows[0].offsets[label])} m")
    print("  errors: intent - centre, cm, mean (signed) / max |error|, per axis")
    head = "".join(f"   {label + ': x':>13} {'y':>10} {'z':>10}" for label in labels)
    print(f"  {'scene':<30} {'obj':>3} {'k ok':>5}{head}")
    for r in rows:
        cells = []
        for label in labels:
            errs = [e for e in r.errors.get(label, []) if len(e)]
            e = np.concatenate(errs) * 100 if errs else np.zeros((0, 3))
            for a in range(3):
                cells.append(f"{e[:, a].mean():+5.1f}/{np.abs(e[:, a]).max():4.1f}" if len(e) else "    -/-   ")
        counted = f"{r.counted_right}/{r.frames}" + ("F" if r.frozen else "")
        body = "".join(f"   {cells[3 * i]:>13} {cells[3 * i + 1]:>10} {cells[3 * i + 2]:>10}"
                       for i in range(len(labels)))
        print(f"  {r.name:<30} {r.objects:>3} {counted:>5}{body}")
    for label in labels:
        errs = [e for r in rows for e in r.errors.get(label, []) if len(e)]
        if errs:
            e = np.concatenate(errs) * 100
            dist = np.linalg.norm(e, axis=1)
            mean = ", ".join(f"{a} {m:+.2f}" for a, m in zip("xyz", e.mean(axis=0), strict=True))
            print(f"  all objects, {label}: mean error {mean} cm; distance to the centre mean {dist.mean():.1f} cm, "
                  f"max {dist.max():.1f} cm")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--protocol", default=str(Path(__file__).resolve().parent.parent / "protocols/paper.toml"))
    parser.add_argument("--source", choices=("sim", "synthetic", "both"), default="both")
    parser.add_argument("--seeds", type=int, default=3)
    args = parser.parse_args()
    protocol = load_protocol(args.protocol)
    offsets = {"none": (0.0, 0.0, 0.0), "authors'": AUTHORS_OFFSET}
    if tuple(protocol.perception.intent_offset_m) not in offsets.values():
        offsets["protocol"] = tuple(protocol.perception.intent_offset_m)
    if args.source in ("synthetic", "both"):
        print_table("synthetic front views (vosa.synthetic, the scenes' objects, no fixtures):",
                    synthetic_rows(protocol, args.seeds, offsets))
    if args.source in ("sim", "both"):
        print_table("PyBullet (study.worlds, the scenes as built):", sim_rows(protocol, args.seeds, offsets))


if __name__ == "__main__":
    main()
