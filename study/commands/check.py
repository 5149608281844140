"""``vosa-study check``: exercise the real devices before a session, and say pass or fail for each.

    vosa-study check --world kinova --camera realsense --input joystick [--move] [--sensing-pose]

- kinova: connects (address and credentials from --kinova-ip / --kinova-username / --kinova-password or
  VOSA_KINOVA_IP / VOSA_KINOVA_USERNAME / VOSA_KINOVA_PASSWORD), reports serial, firmware, model, arm state,
  the tool transform, the tool pose, the joint angles and how far they are from the authors' sensing pose. It
  moves nothing unless asked: ``--move`` (after a prompt) jogs the tool 2 cm up and back at 1 cm/s and checks
  the displacement in the feedback; ``--sensing-pose`` (after a prompt) runs the session's way to the sensing
  pose (back-off, then the joint move) and checks the arm got there: every joint within
  ``SENSING_TOLERANCE_DEG`` of the authors' angles, and the flange where our Gen3 kinematics puts it (within
  ``FK_TOLERANCE_M``, so the tool transform and the kinematics agree with the arm); it prints the camera's
  position there.
- realsense: opens the D435i at the protocol's resolution, reports serial and firmware, the colour intrinsics,
  the depth scale, and a live summary of the frames (rate, valid depth, median depth).
- joystick: opens the Xbox 360 controller through pygame and shows its axes and buttons live.
Each device can be skipped with ``none``. Exit code 0 when every checked device passed, 1 otherwise, 2 for bad
options.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import typer

from study.errors import UserError

if TYPE_CHECKING:
    from study.inputs.base import InputDevice
    from study.worlds.realsense import RealSenseConfig

WORLDS = ("kinova", "none")
CAMERAS = ("realsense", "none")
INPUTS = ("joystick", "none")
JOG_DISTANCE_M = 0.02
JOG_SPEED_M_S = 0.01
JOG_TOLERANCE_M = 0.005
SENSING_TOLERANCE_DEG = 0.5
FK_TOLERANCE_M = 0.005


@dataclass(frozen=True)
class CheckResult:
    """One device's verdict: ``detail`` is one line (identity on a pass, the reason on a fail)."""

    device: str
    ok: bool
    detail: str


def guarded(device: str, run: Callable[[], CheckResult]) -> CheckResult:
    """``run()``'s verdict, or a FAIL naming the error in one line: a device that fails in an unforeseen way
    (Kortex's KServerException or KClientException, an RPC that timed out, a driver error) must not hide the
    other devices' checks behind a traceback."""
    try:
        return run()
    except UserError as exc:
        return CheckResult(device, False, str(exc))
    except TimeoutError as exc:
        return CheckResult(device, False, f"no answer in time (RPC time-out{': ' + _flat(exc) if str(exc) else ''}); "
                                          "check the cable and the device's power")
    except Exception as exc:  # the vendor APIs raise their own types; each is one line here
        return CheckResult(device, False, f"{type(exc).__name__}: {_flat(exc)}")


def _flat(exc: BaseException) -> str:
    return " ".join(str(exc).split())[:300] or type(exc).__name__


def _choice(value: str, choices: tuple[str, ...], option: str) -> str:
    if value not in choices:
        raise UserError(f"{option}: expected one of {', '.join(choices)}, got {value!r}")
    return value


def _joint_gap_deg(q_rad: np.ndarray) -> float:
    """The largest joint difference (degrees, wrapped) from the authors' sensing pose."""
    from study.worlds.kinova_motion import AUTHORS_SENSING_JOINTS_DEG

    gap = (np.degrees(q_rad) - np.asarray(AUTHORS_SENSING_JOINTS_DEG) + 180.0) % 360.0 - 180.0
    return float(np.max(np.abs(gap)))


def check_sensing_pose(world: Any, echo: Callable[[str], None]) -> CheckResult:
    """Drive ``world`` (a ``KinovaWorld``) to the authors' sensing pose and check it got there (see the module doc)."""
    from study.worlds.gen3 import gen3_forward_kinematics

    world.arm.set_single_level_servoing()  # twists and joint moves are taken in that mode only
    fb = world.go_to_sensing_pose(None)
    world.stop()
    gap = _joint_gap_deg(fb.joint_positions)
    ours = gen3_forward_kinematics(fb.joint_positions)
    arms = world.base_T_flange(fb)
    off = float(np.linalg.norm(arms[:3, 3] - ours[:3, 3]))
    camera = (arms @ np.asarray(world.config.flange_T_camera))[:3, 3]
    echo(f"kinova: at the sensing pose: joints within {gap:.2f} deg of the authors' angles; flange "
         f"({arms[0, 3]:.3f}, {arms[1, 3]:.3f}, {arms[2, 3]:.3f}) m, {off * 1000:.1f} mm from our kinematics; "
         f"camera at ({camera[0]:.3f}, {camera[1]:.3f}, {camera[2]:.3f}) m")
    if gap > SENSING_TOLERANCE_DEG:
        return CheckResult("kinova", False, f"the arm stopped {gap:.2f} deg from the sensing pose (expected within "
                                            f"{SENSING_TOLERANCE_DEG:g}); check it in Kinova's web app")
    if off > FK_TOLERANCE_M:
        return CheckResult("kinova", False, f"the arm's flange is {off * 1000:.1f} mm from where our Gen3 kinematics "
                                            "puts it: check the tool transform in Kinova's web app (docs/hardware.md)")
    return CheckResult("kinova", True, f"sensing pose within {gap:.2f} deg, flange {off * 1000:.1f} mm from our "
                                       "kinematics")


def check_kinova(
    options: dict[str, Any],
    *,
    move: bool = False,
    sensing_pose: bool = False,
    confirm: Callable[[str], bool] = lambda q: typer.confirm(q, default=False),
    echo: Callable[[str], None] = typer.echo,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
) -> CheckResult:
    """Connect to the arm, report it, and (only with ``move`` / ``sensing_pose`` and a yes at the prompt) jog it 2 cm
    and back / drive it to the sensing pose and check it."""
    from study.worlds.base import WorldInterrupted
    from study.worlds.hardware_common import matrix_kortex_pose
    from study.worlds.kinova import KinovaConfig, KinovaConnection, KinovaWorld

    try:
        connection = KinovaConnection.from_options(options.get("kinova_ip"), options.get("kinova_username"),
                                                   options.get("kinova_password"))
        world = KinovaWorld(connection, KinovaConfig(speed_m_s=JOG_SPEED_M_S), camera=None, clock=clock, sleep=sleep,
                            api=options.get("kortex_api"))
    except UserError as exc:
        return CheckResult("kinova", False, str(exc))
    try:
        info = world.info
        echo(f"kinova: {info['model']} at {connection.ip}, serial {info['serial']}, firmware {info['firmware']}, "
             f"state {info['state']}")
        fb = world.arm.feedback()
        x, y, z, tx, ty, tz = matrix_kortex_pose(fb.base_T_tool)
        echo(f"kinova: tool pose x {x:.3f} y {y:.3f} z {z:.3f} m, theta {tx:.1f} {ty:.1f} {tz:.1f} deg")
        echo("kinova: joints " + " ".join(f"{v:.1f}" for v in np.degrees(fb.joint_positions) % 360.0) + " deg, "
             f"{_joint_gap_deg(fb.joint_positions):.1f} deg from the authors' sensing pose at most")
        tool = matrix_kortex_pose(world.arm.flange_T_tool())
        echo(f"kinova: tool transform z {tool[2]:.3f} m (set in Kinova's web app)")
        gripper = "none" if fb.gripper is None else f"{fb.gripper:.2f} (0 open, 1 closed)"
        echo(f"kinova: gripper {gripper}")
        if info["state"] == "ARMSTATE_IN_FAULT":
            return CheckResult("kinova", False, "the arm is in fault: check it, then clear the fault in Kinova's "
                                                "web app or with the controller")
        detail = f"serial {info['serial']}, firmware {info['firmware']}"
        if move:
            question = (f"Jog the tool {JOG_DISTANCE_M * 100:.0f} cm up and back at {JOG_SPEED_M_S * 100:.0f} cm/s? "
                        "Clear the workspace and keep the emergency stop at hand")
            if not confirm(question):
                echo("kinova: jog skipped")
                return CheckResult("kinova", True, detail + "; jog skipped")
            peak = world.jog(axis=2, distance_m=JOG_DISTANCE_M, speed_m_s=JOG_SPEED_M_S)
            back = float(np.linalg.norm(world.arm.feedback().base_T_tool[:3, 3] - fb.base_T_tool[:3, 3]))
            echo(f"kinova: jog peak {peak * 1000:.1f} mm, back within {back * 1000:.1f} mm")
            if abs(peak - JOG_DISTANCE_M) > JOG_TOLERANCE_M or back > JOG_TOLERANCE_M:
                return CheckResult("kinova", False, f"jog moved {peak * 1000:.1f} mm (expected "
                                                    f"{JOG_DISTANCE_M * 1000:.0f}) and came back within "
                                                    f"{back * 1000:.1f} mm")
            detail += f"; jog {peak * 1000:.1f} mm and back"
        if sensing_pose:
            question = ("Move the arm to the sensing pose (back off 3 s toward -x and +z, then the joint move)? "
                        "Clear the workspace and keep the emergency stop at hand")
            if not confirm(question):
                echo("kinova: sensing pose skipped")
                return CheckResult("kinova", True, detail + "; sensing pose skipped")
            pose = check_sensing_pose(world, echo)
            if not pose.ok:
                return pose
            detail += f"; {pose.detail}"
        return CheckResult("kinova", True, detail)
    except (UserError, WorldInterrupted) as exc:
        return CheckResult("kinova", False, str(exc))
    finally:
        world.close()


def check_realsense(
    config: RealSenseConfig,
    *,
    seconds: float = 3.0,
    echo: Callable[[str], None] = typer.echo,
    clock: Callable[[], float] = time.monotonic,
) -> CheckResult:
    """Open the camera, report it, and summarise the frames that arrive in ``seconds``."""
    from study.worlds.base import WorldInterrupted
    from study.worlds.realsense import RealSenseCamera

    camera = RealSenseCamera(config, clock=clock)
    try:
        camera.open()
    except UserError as exc:
        return CheckResult("realsense", False, str(exc))
    try:
        k = camera.intrinsics
        assert k is not None
        echo(f"realsense: {camera.info['name']}, serial {camera.info['serial']}, firmware {camera.info['firmware']}"
             + (f", USB {camera.info['usb']}" if "usb" in camera.info else ""))
        echo(f"realsense: colour intrinsics {k.width}x{k.height} fx {k.fx:.1f} fy {k.fy:.1f} cx {k.cx:.1f} "
             f"cy {k.cy:.1f} px, distortion {camera.distortion} (undone); depth scale "
             f"{camera.depth_scale_m * 1000:.3f} mm/unit")
        start = clock()
        frames, first, last = 0, None, None
        valid_fraction, median = 0.0, 0.0
        while True:
            capture = camera.latest()
            frames += 1
            first = capture if first is None else first
            last = capture
            valid = capture.depth > 0
            valid_fraction = float(valid.mean())
            median = float(np.median(capture.depth[valid])) if valid.any() else 0.0
            echo(f"realsense: frame {capture.frame_number} at {capture.device_time_s:.3f} s: valid depth "
                 f"{valid_fraction * 100:.0f} %, median {median:.3f} m, mean colour "
                 f"{capture.rgb.reshape(-1, 3).mean(axis=0).round().astype(int).tolist()}")
            if clock() - start >= seconds:
                break
        assert first is not None and last is not None
        span = last.device_time_s - first.device_time_s
        n = last.frame_number - first.frame_number
        rate = f"{n / span:.1f} fps" if span > 0 and n > 0 else "one frame"
        if valid_fraction < 0.05:
            return CheckResult("realsense", False, f"frames arrive ({rate}) but almost no valid depth "
                                                   f"({valid_fraction * 100:.1f} %): uncover the lens, check the range")
        detail = (f"serial {camera.info['serial']}, firmware {camera.info['firmware']}, {rate}, "
                  f"valid depth {valid_fraction * 100:.0f} %, median {median:.2f} m")
        return CheckResult("realsense", True, detail)
    except (UserError, WorldInterrupted) as exc:
        return CheckResult("realsense", False, str(exc))
    finally:
        camera.close()


def check_joystick(
    device: InputDevice,
    *,
    seconds: float = 3.0,
    echo: Callable[[str], None] = typer.echo,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
) -> CheckResult:
    """Open the controller (a ``study.inputs.InputDevice``) and show its axes and buttons for ``seconds``."""
    try:
        device.open()
    except UserError as exc:
        return CheckResult("joystick", False, str(exc))
    try:
        echo(f"joystick: {device.name}")
        start = clock()
        while True:
            state = device.read(clock() - start)
            if not state.connected:
                return CheckResult("joystick", False, f"{device.name} disconnected during the check")
            axes = " ".join(f"{a:+.2f}" for a in state.axes)
            pressed = ",".join(str(i) for i, b in enumerate(state.buttons) if b) or "-"
            echo(f"joystick: axes {axes} buttons {pressed}")
            if clock() - start >= seconds:
                break
            sleep(0.25)
        return CheckResult("joystick", True, f"{device.name}, {len(state.axes)} axes, {len(state.buttons)} buttons")
    finally:
        device.close()


def _default_joystick(index: int) -> InputDevice:
    from study.inputs.joystick import JoystickDevice

    return JoystickDevice(index)


# Tests replace this to hand in a controller double; the default opens the real one through pygame.
JOYSTICK_FACTORY: Callable[[int], InputDevice] = _default_joystick


def check(
    world: str = typer.Option("kinova", "--world", help="Arm to check: kinova or none."),
    camera: str = typer.Option("realsense", "--camera", help="Camera to check: realsense or none."),
    input_device: str = typer.Option("joystick", "--input", help="Input device to check: joystick or none."),
    kinova_ip: str | None = typer.Option(None, "--kinova-ip", help="The arm's address (or env VOSA_KINOVA_IP)."),
    kinova_username: str | None = typer.Option(None, "--kinova-username", help="Or env VOSA_KINOVA_USERNAME."),
    kinova_password: str | None = typer.Option(None, "--kinova-password", help="Or env VOSA_KINOVA_PASSWORD."),
    move: bool = typer.Option(False, "--move", help="Jog the tool 2 cm up and back at 1 cm/s (asks first)."),
    sensing_pose: bool = typer.Option(False, "--sensing-pose",
                                      help="Drive the arm to the sensing pose and check it (asks first)."),
    width: int = typer.Option(640, "--width", help="Camera image width in pixels."),
    height: int = typer.Option(480, "--height", help="Camera image height in pixels."),
    fps: int = typer.Option(30, "--fps", help="Camera frame rate."),
    camera_serial: str | None = typer.Option(None, "--camera-serial", help="Pick a camera by serial number."),
    joystick_index: int = typer.Option(0, "--joystick-index", help="Which controller SDL lists (0 = first)."),
    seconds: float = typer.Option(3.0, "--seconds", help="How long to show live frames and axes."),
) -> None:
    """Check the Kinova Gen3, the RealSense D435i and the Xbox controller before a session."""
    _choice(world, WORLDS, "--world")
    _choice(camera, CAMERAS, "--camera")
    _choice(input_device, INPUTS, "--input")
    if seconds < 0 or width <= 0 or height <= 0 or fps <= 0:
        raise UserError("--seconds, --width, --height and --fps must be positive")
    results: list[CheckResult] = []
    if world == "kinova":
        arm = {"kinova_ip": kinova_ip, "kinova_username": kinova_username, "kinova_password": kinova_password}
        results.append(guarded("kinova", lambda: check_kinova(arm, move=move, sensing_pose=sensing_pose)))
    if camera == "realsense":
        from study.worlds.realsense import RealSenseConfig

        config = RealSenseConfig(width=width, height=height, fps=fps, serial=camera_serial)
        results.append(guarded("realsense", lambda: check_realsense(config, seconds=seconds)))
    if input_device == "joystick":
        results.append(guarded("joystick", lambda: check_joystick(JOYSTICK_FACTORY(joystick_index), seconds=seconds)))
    if not results:
        raise UserError("nothing to check: every device is 'none'")
    typer.echo("")
    for r in results:
        typer.echo(f"{'PASS' if r.ok else 'FAIL'}  {r.device:<10} {r.detail}")
    if not all(r.ok for r in results):
        raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    app.command("check")(check)
