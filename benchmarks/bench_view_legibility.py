"""How well the participant's window shows the gripper's offset from each object along x, y and z.

    .venv/bin/python benchmarks/bench_view_legibility.py

For every object of the paper's tasks, at its middle (where the gripper closes on it), the screen motion of a
1 cm move along each axis that no move along the other two axes can imitate (``study.screen.legibility``), in
pixels of a 960 x 640 window, for each combination of pictures: the main view alone, with the drop line's spot,
with the second view from above or from the side, and the old view (beside the arm, before issue 22). No
rendering for that: the cameras' projections only. Prints a Markdown table (minimum and median over the
objects) and each view's angle between the screen directions of x and z (0: forward and up look the same), and how far
an object's top shows from its foot in the view from above, from 1.45 m and from 20 m (the default).

Then what the projections cannot say: whether the gripper is in sight. The simulated arm is driven to just in
front of each object, at its mid-height, and each view is rendered; the share of 27 points around the gripper's
centre (a 4 x 4 x 3 cm box) that the view shows (nothing nearer the camera at their pixel) is printed.
"""

from __future__ import annotations

import numpy as np

from study.protocol import Viewer
from study.scenes import Scene, load_scene, scene_path
from study.screen.hud import inset_size, view_size
from study.screen.legibility import AXES, Picture, axis_angle_deg, separable_px_per_cm
from study.screen.view import INSETS, VIEW_FAR_M, VIEW_NEAR_M, inset_camera, viewer_camera
from study.worlds.base import WorldCommand
from study.worlds.pybullet_world import PyBulletWorld
from study.worlds.sim_render import look_at, project_points
from vosa.camera import CameraIntrinsics

SCENES = ("practice_teleop_grasp", "pick_and_place", "deceptive_grasping", "shelving")
OLD_VIEWER = Viewer(eye=(0.0, -1.25, 0.70), target=(0.45, 0.10, 0.10), fov_deg=40.0, inset="none", depth_cues=False)


def object_points() -> list[np.ndarray]:
    points = []
    for name in SCENES:
        for obj in load_scene(scene_path(name)).objects:
            points.append(np.array([*obj.position[:2], obj.size[2] / 2.0]))
    return points


def objects() -> list[tuple[np.ndarray, float]]:
    """(footprint centre (2,) m, height m) of every object of ``SCENES``."""
    return [(np.asarray(o.position[:2], float), float(o.size[2])) for name in SCENES
            for o in load_scene(scene_path(name)).objects]  # fmt: skip


def look_at_top(height_m: float, size: tuple[int, int]) -> tuple[np.ndarray, CameraIntrinsics]:
    """A view straight down from ``height_m`` over the table's middle, framing what the default does."""
    eye, target = np.array([0.60, 0.10, height_m]), np.array([0.60, 0.10, 0.0])
    # The same span of table: the focal length scales with the height.
    focal = (size[1] / 2.0) / np.tan(np.radians(INSETS["top"].fov_deg) / 2.0) * height_m / INSETS["top"].eye[2]
    intrinsics = CameraIntrinsics(size[0], size[1], focal, focal, size[0] / 2.0, size[1] / 2.0)
    return look_at(eye, target, (1.0, 0.0, 0.0)), intrinsics


def parallax_cm(picture: Picture, obj: tuple[np.ndarray, float]) -> float:
    """How far, in cm on the table, an object's top centre shows from its foot's (the drop line's spot lands
    on the table: aligned with the top, it is off by this much)."""
    (x, y), height = obj
    foot, top = project_points(picture.pose, picture.intrinsics, np.array([[x, y, 0.0], [x, y, height]]))
    ahead = project_points(picture.pose, picture.intrinsics, np.array([[x + 0.01, y, 0.0]]))[0]
    return float(np.linalg.norm(top - foot) / np.linalg.norm(ahead - foot))


def main() -> None:
    viewer = Viewer()
    w, h = viewer.width, viewer.height
    main_view = Picture(*viewer_camera(viewer, *view_size(w, h, True)))
    spot = Picture(main_view.pose, main_view.intrinsics, (1.0, 1.0, 0.0))
    top = Picture(*inset_camera("top", *inset_size(w, h)))
    side = Picture(*inset_camera("side", *inset_size(w, h)))
    old = Picture(*viewer_camera(OLD_VIEWER, *view_size(w, h, False)))
    combos = {
        "old view (beside the arm), alone": [old],
        "main view alone": [main_view],
        "main view + drop line's spot": [main_view, spot],
        "main view + view from above": [main_view, top],
        "main view + view from the side": [main_view, side],
        "main view + spot + view from above (default)": [main_view, spot, top],
        "main view + spot + view from the side": [main_view, spot, side],
    }
    points = object_points()
    print(f"{len(points)} objects of {', '.join(SCENES)}; pixels of a {w} x {h} window per cm that only that axis "
          "draws: min / median over the objects\n")
    print("| pictures | " + " | ".join(AXES) + " |")
    print("|---|" + "---|" * len(AXES))
    for label, pictures in combos.items():
        values = np.array([separable_px_per_cm(pictures, point) for point in points])
        cells = [f"{values[:, a].min():.1f} / {np.median(values[:, a]):.1f}" for a in range(3)]
        print(f"| {label} | " + " | ".join(cells) + " |")
    print()
    for label, picture in (("old view", old), ("main view", main_view)):
        angles = [axis_angle_deg(picture, point, 0, 2) for point in points]
        print(f"{label}: x-z screen angle {min(angles):.0f}-{max(angles):.0f} degrees")
    print()
    near_top = Picture(*look_at_top(1.45, inset_size(w, h)))
    for label, picture in (("view from above, from 1.45 m", near_top), ("view from above, from 20 m (default)", top)):
        worst = max(parallax_cm(picture, obj) for obj in objects())
        print(f"{label}: an object's top off its foot by up to {worst:.1f} cm")
    print()
    near_far = (VIEW_NEAR_M, VIEW_FAR_M)
    visibility({"old view": (old, near_far), "main view": (main_view, near_far),
                "view from above": (top, (INSETS["top"].near_m, INSETS["top"].far_m)),
                "view from the side": (side, near_far)})  # fmt: skip


def _drive_to(world: PyBulletWorld, target: np.ndarray) -> None:
    """Move the TCP to ``target`` (m) at up to 5 cm/s."""
    for _ in range(400):
        offset = target - world.arm.tcp_pose()[0]
        if np.linalg.norm(offset) < 0.004:
            return
        world.step(WorldCommand(velocity=0.05 * offset / max(float(np.linalg.norm(offset)), 0.05)))


def visibility(cameras: dict[str, tuple[Picture, tuple[float, float]]]) -> None:
    """Print, per view, the share of the box around the gripper in sight in front of each object."""
    import itertools

    box = np.array(list(itertools.product((-0.02, 0, 0.02), (-0.02, 0, 0.02), (-0.015, 0, 0.015))))
    shares: dict[str, list[float]] = {name: [] for name in cameras}
    with PyBulletWorld() as world:
        for name in SCENES:
            scene: Scene = load_scene(scene_path(name))
            for obj in scene.objects:
                world.reset(scene)
                front = np.array([obj.position[0] - obj.size[0] / 2.0 - 0.03, obj.position[1], obj.size[2] / 2.0])
                _drive_to(world, front)
                points = world.arm.tcp_pose()[0] + box
                for label, (pic, (near, far)) in cameras.items():
                    depth = world.render_view(pic.pose, pic.intrinsics, near=near, far=far).depth
                    px = project_points(pic.pose, pic.intrinsics, points)
                    along = ((points - pic.pose[:3, 3]) @ pic.pose[:3, :3])[:, 2]
                    seen = 0
                    for (u, v), z in zip(px, along, strict=True):
                        iu, iv = int(u), int(v)
                        inside = 0 <= iu < pic.intrinsics.width and 0 <= iv < pic.intrinsics.height
                        seen += bool(inside and depth[iv, iu] >= z - 0.03)
                    shares[label].append(seen / len(points))
    for label, values in shares.items():
        print(f"{label}: the gripper in sight at the {len(values)} objects: min {min(values):.0%}, "
              f"mean {np.mean(values):.0%}")


if __name__ == "__main__":
    main()
