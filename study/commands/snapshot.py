"""``vosa-study snapshot``: lay out a task's scene and save what the robot sees, with the intents marked.

    vosa-study snapshot --task pick_and_place --out pick.png [--protocol protocols/paper.toml | --scene F] [--gui]

The PNG shows a fixed overview camera (left) beside the wrist camera's view at the sensing pose (right, the
frame VOSA perceives, enlarged 2x). On both: VOSA's perceived intents (green circles, ``V1``...), SAG's oracle
goals (magenta crosses, ``S1``...) and the placement intents (orange squares, ``P1``...), projected from the
base frame into each camera. NAME is a scene name from ``protocols/scenes/`` when no protocol is given, else a
task or practice task of the protocol. ``--gui`` also opens PyBullet's window (needs a display).

``--participant-view`` writes instead what the participant's window shows at the start of an attempt (``run
--gui``): the view from the protocol's ``[viewer]`` (the default viewer without ``--protocol``) with the
heads-up display, the keyboard's keys at the bottom.
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import numpy as np
import typer

from study.errors import UserError

if TYPE_CHECKING:
    from study.scenes import Scene
    from study.worlds.pybullet_world import PyBulletWorld
    from vosa.perception import PerceptionConfig

GREEN = (40, 200, 60)
MAGENTA = (220, 40, 200)
ORANGE = (255, 150, 20)


def register(app: typer.Typer) -> None:
    app.command("snapshot")(snapshot)


def _resolve_scene(task: str, protocol: Path | None, scene_file: Path | None) -> Scene:
    from study.scenes import available_scenes, load_scene, scene_path

    if protocol is not None and scene_file is not None:
        raise UserError("--protocol and --scene: give one of them, not both")
    if scene_file is not None:
        return load_scene(scene_file)
    if protocol is not None:
        from study.protocol import load_protocol

        proto = load_protocol(protocol)
        tasks = {t.name: t for t in (*proto.tasks, *proto.practice)}
        if task not in tasks:
            raise UserError(f"--task: {task!r} is not a task of {protocol}; expected one of {', '.join(tasks)}")
        loaded: Scene = tasks[task].load_scene()
        return loaded
    names = available_scenes()
    if task not in names:
        raise UserError(f"--task: no scene {task!r} in protocols/scenes/; expected one of {', '.join(names)}")
    return load_scene(scene_path(task))


def _mark(image: np.ndarray, pixels: np.ndarray, colour: tuple[int, int, int], shape: str, prefix: str) -> None:
    import cv2

    h, w = image.shape[:2]
    for i, (u, v) in enumerate(pixels):
        if not (np.isfinite(u) and np.isfinite(v)) or not (-20 <= u < w + 20 and -20 <= v < h + 20):
            continue
        c = (round(float(u)), round(float(v)))
        if shape == "circle":
            cv2.circle(image, c, 9, colour, 2, cv2.LINE_AA)
        elif shape == "cross":
            cv2.drawMarker(image, c, colour, cv2.MARKER_TILTED_CROSS, 16, 2, cv2.LINE_AA)
        else:
            cv2.drawMarker(image, c, colour, cv2.MARKER_SQUARE, 16, 2, cv2.LINE_AA)
        cv2.putText(image, f"{prefix}{i + 1}", (c[0] + 10, c[1] - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.45, colour, 1,
                    cv2.LINE_AA)


def render_snapshot(
    world: PyBulletWorld, scene: Scene, seed: int = 0, perception: PerceptionConfig | None = None
) -> tuple[np.ndarray, str]:
    """The snapshot image (H, W, 3) RGB uint8 for ``scene`` laid out in ``world``, and a one-line summary of
    what was perceived. ``perception``: the protocol's ``PerceptionConfig`` (its intent offset;
    ``Protocol.perception_config()``), with the scene's crop on top; None: the defaults."""
    import cv2

    from study.scenes import scene_perception_config
    from study.worlds.sim_render import project_points
    from vosa.camera import CameraIntrinsics
    from vosa.counting import GeometricCounter
    from vosa.perception import perceive

    world.reset(scene, seed=seed)
    frame = world.render_wrist()
    overview, over_pose, over_intr = world.render_overview(640, 480)
    intents = perceive(frame, scene_perception_config(scene, perception), GeometricCounter())
    wrist = cv2.resize(frame.rgb, (2 * frame.intrinsics.width, 2 * frame.intrinsics.height),
                       interpolation=cv2.INTER_NEAREST)
    fi = frame.intrinsics
    wrist_intr = CameraIntrinsics(2 * fi.width, 2 * fi.height, 2 * fi.fx, 2 * fi.fy, 2 * fi.cx, 2 * fi.cy)
    overview = np.ascontiguousarray(overview)
    wrist = np.ascontiguousarray(wrist)
    groups = [
        (intents.positions, GREEN, "circle", "V"),
        (scene.oracle_goals, MAGENTA, "cross", "S"),
        (scene.placement_intents, ORANGE, "square", "P"),
    ]
    for points, colour, shape, prefix in groups:
        if len(points) == 0:
            continue
        _mark(overview, project_points(over_pose, over_intr, points), colour, shape, prefix)
        _mark(wrist, project_points(frame.base_T_camera, wrist_intr, points), colour, shape, prefix)
    if wrist.shape[0] != overview.shape[0]:
        wrist = cv2.resize(wrist, (int(wrist.shape[1] * overview.shape[0] / wrist.shape[0]), overview.shape[0]))
    image = np.concatenate([overview, wrist], axis=1)
    if intents.frozen:
        vosa_text = f"VOSA frozen: {intents.reason}"
    else:
        vosa_text = f"VOSA {len(intents.intents)} intents (geometric count {intents.count})"
    summary = (
        f"{scene.name}: {vosa_text}; SAG oracle {scene.oracle.kind} ({len(scene.oracle_goals)}); "
        f"{len(scene.placement_intents)} placement intents; renderer {world.renderer_name}"
    )
    banner = np.full((28, image.shape[1], 3), 255, dtype=np.uint8)
    cv2.putText(banner, summary[:160], (8, 19), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (20, 20, 20), 1, cv2.LINE_AA)
    return np.concatenate([banner, image], axis=0), summary


def _participant_view(
    world: PyBulletWorld, scene: Scene, task: str, protocol: Path | None, seed: int
) -> tuple[np.ndarray, str]:
    """The participant's window at the start of an attempt of ``scene``, and a one-line summary."""
    from study.inputs.keyboard import KEY_LEGEND
    from study.protocol import Viewer, load_protocol
    from study.screen.hud import HudState
    from study.screen.still import participant_still

    viewer, instructions, limit = Viewer(), "", float(scene.time_limit_s)
    if protocol is not None:
        proto = load_protocol(protocol)
        viewer = proto.viewer
        source = next(t for t in (*proto.tasks, *proto.practice) if t.name == task)
        instructions, limit = source.instructions, source.time_limit_s
    world.reset(scene, seed=seed)
    state = HudState(label="Treatment I", time_limit_s=limit, instructions=instructions, keys=KEY_LEGEND,
                     waiting=False)  # fmt: skip
    image = participant_still(world, viewer, state)
    eye = ", ".join(f"{v:g}" for v in viewer.eye)
    return image, f"{scene.name}: the participant's window from ({eye}) m, {viewer.width}x{viewer.height} pixels"


def write_png(image_rgb: np.ndarray, out: Path) -> None:
    """Write ``image_rgb`` as a PNG at ``out`` atomically (a temporary file renamed), so nothing is half-written."""
    import cv2

    ok, data = cv2.imencode(".png", cv2.cvtColor(image_rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise UserError(f"--out: {out}: could not encode the PNG")
    fd, tmp = tempfile.mkstemp(prefix=".snapshot_", suffix=".png", dir=out.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data.tobytes())
        os.replace(tmp, out)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def snapshot(
    task: Annotated[str, typer.Option("--task", help="Scene name (protocols/scenes/NAME.toml) or protocol task.")],
    out: Annotated[Path, typer.Option("--out", help="The PNG file to write.")],
    protocol: Annotated[Path | None, typer.Option("--protocol", help="Use this protocol's task scene.")] = None,
    scene: Annotated[Path | None, typer.Option("--scene", help="Use this scene file instead.")] = None,
    gui: Annotated[bool, typer.Option("--gui", help="Also open PyBullet's window (needs a display).")] = False,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of the depth noise (>= 0).")] = 0,
    participant_view: Annotated[
        bool, typer.Option("--participant-view", metavar="", help="Write the participant's window instead (run --gui).")
    ] = False,
) -> None:
    """Render a task's scene: overview and wrist camera, with VOSA's intents, SAG's oracle and placements."""
    if out.suffix.lower() != ".png":
        raise UserError(f"--out: {out}: expected a file name ending in .png")
    if not out.parent.is_dir():
        raise UserError(f"--out: {out}: the folder {out.parent} does not exist")
    the_scene = _resolve_scene(task, protocol, scene)
    from study.worlds.pybullet_world import PyBulletWorld

    world = PyBulletWorld(gui=gui, seed=seed)
    with world:
        if participant_view:
            image, summary = _participant_view(world, the_scene, task, protocol, seed)
        else:
            # VOSA's intents as a session would perceive them: the protocol's settings (its intent offset).
            base = None
            if protocol is not None:
                from study.protocol import load_protocol

                base = load_protocol(protocol).perception_config()
            image, summary = render_snapshot(world, the_scene, seed=seed, perception=base)
        write_png(image, out)
        typer.echo(f"{out}: {summary}")
        if gui and sys.stdin.isatty():
            input("The PyBullet window shows the scene; press Enter to close it.")
