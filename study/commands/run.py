"""``vosa-study run CODE``: run (or resume) one participant's session (SPEC 3.3).

    vosa-study run P07 --world sim --input joystick            # the PyBullet simulation, the Xbox 360 controller
    vosa-study run P07 --world sim --input keyboard --gui      # a desk without a controller, with the 3-D window
    vosa-study run P07 --input scripted --script demo.csv      # a scripted replay (every attempt plays the file)
    vosa-study run P07 --input scripted --script scripts/      # one script per task (see ``_script_for``)
    vosa-study run P07 --world kinova --kinova-ip 192.168.1.10 # the real arm (credentials: options or environment)

Every prompt reads a line from standard input, so a pipe can drive a whole session. Exit codes: 0 when the
session completed, was stopped by the experimenter (q) or the participant was aborted; 130 after Ctrl-C (the
arm stopped, the attempt kept as interrupted; run again to resume); 2 for a mistake at the command line, in a
file, or input that ended early.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from study.errors import UserError

SCRIPT_SUFFIXES = (".csv", ".txt", ".jsonl")


def register(app: typer.Typer) -> None:
    app.command("run")(run)


def _script_for(directory: Path, task: str, treatment: str) -> Path | None:
    """In a script folder: ``<task>.<treatment>.<ext>``, else ``<task>.<ext>``, else ``default.<ext>``."""
    for stem in (f"{task}.{treatment}", task, "default"):
        for suffix in SCRIPT_SUFFIXES:
            candidate = directory / f"{stem}{suffix}"
            if candidate.is_file():
                return candidate
    return None


def _scripted_factory(script: Path, protocol: Any) -> Any:
    """A device factory replaying ``script`` (a file, or a folder of per-task files), validated up front."""
    from study.inputs.scripted import ScriptedDevice, load_script

    if script.is_dir():
        cache: dict[Path, list] = {}
        pairs = [(p.name, p.treatment) for p in protocol.practice]
        pairs += [(t.name, tr) for t in protocol.tasks for tr in protocol.treatment_names]
        for task, treatment in pairs:
            path = _script_for(script, task, treatment)
            if path is None:
                raise UserError(
                    f"{script}: no script for task {task!r} under {treatment!r}; expected {task}.{treatment}.csv, "
                    f"{task}.csv or default.csv (or .txt / .jsonl) in that folder"
                )
            if path not in cache:
                cache[path] = load_script(path)

        def factory(context: Any) -> ScriptedDevice:
            path = _script_for(script, context.step.task, context.step.treatment)
            assert path is not None
            return ScriptedDevice(cache[path], name=f"script {path.name}")

        return factory
    events = load_script(script)
    return lambda context: ScriptedDevice(events, name=f"script {script.name}")


def _device_factory(kind: str, script: Path | None, protocol: Any) -> Any:
    if kind == "scripted":
        if script is None:
            raise UserError("--input scripted needs --script FILE (or a folder of per-task scripts)")
        return _scripted_factory(script, protocol)
    if script is not None:
        raise UserError(f"--script is only used with --input scripted, not with --input {kind}")
    if kind == "joystick":
        from study.inputs.joystick import JoystickDevice

        # Fail before the session starts, not at the first attempt, when no controller is plugged in.
        probe = JoystickDevice()
        probe.open()
        probe.close()
        return lambda context: JoystickDevice()
    if kind == "keyboard":
        from study.inputs.keyboard import KeyboardDevice

        if not sys.stdin.isatty():
            raise UserError("--input keyboard needs a terminal on standard input; use --input scripted for a pipe")
        return lambda context: KeyboardDevice()
    raise UserError(f"--input: expected joystick, keyboard or scripted, got {kind!r}")


def _world_factory(kind: str, gui: bool, kinova: dict[str, Any], realtime: bool = False) -> Any:
    if kind == "sim":

        def make_sim(protocol: Any) -> Any:
            from study.worlds.pybullet_world import PyBulletWorld

            return PyBulletWorld(
                control_rate_hz=protocol.control_rate_hz,
                speed_limit_m_s=protocol.speed_m_s,
                camera_width=protocol.camera.width,
                camera_height=protocol.camera.height,
                gui=gui,
                realtime=realtime,
            )

        return make_sim
    if kind == "kinova":
        if gui:
            raise UserError("--gui is for --world sim only")

        def make_kinova(protocol: Any) -> Any:
            from study.worlds.kinova import make_kinova_world

            return make_kinova_world(protocol, kinova)

        return make_kinova
    raise UserError(f"--world: expected sim or kinova, got {kind!r}")


def run(
    code: Annotated[str, typer.Argument(help="The participant's code, e.g. P07 (enrolled with vosa-study enroll).")],
    world: Annotated[str, typer.Option("--world", help="sim (PyBullet) or kinova (the real arm).")] = "sim",
    input_kind: Annotated[str, typer.Option("--input", help="joystick, keyboard or scripted.")] = "joystick",
    script: Annotated[Path | None, typer.Option("--script", help="Script file (or folder): --input scripted.")] = None,
    gui: Annotated[
        bool, typer.Option("--gui", metavar="", help="Show the simulation's 3-D window (--world sim).")
    ] = False,  # metavar "": a flag, shown as --gui, not --gui <bool>
    db: Annotated[Path | None, typer.Option("--db", help="Study database (default: the only one in data/).")] = None,
    kinova_ip: Annotated[str | None, typer.Option("--kinova-ip", help="The arm's address (or VOSA_KINOVA_IP).")] = None,
    kinova_username: Annotated[str | None, typer.Option("--kinova-username", help="Or VOSA_KINOVA_USERNAME.")] = None,
    kinova_password: Annotated[
        str | None, typer.Option("--kinova-password", help="Or VOSA_KINOVA_PASSWORD (preferred: not in ps).")
    ] = None,
    pace: Annotated[
        str | None,
        typer.Option("--pace", help="sim only: realtime (default with a joystick or keyboard) or fast (scripted)."),
    ] = None,
) -> None:
    """Run (or resume) participant CODE's session: practice, tasks, questionnaires, preferences."""
    from rich.console import Console

    from study.session import SessionEnd, run_session
    from study.storage import StudyStore, resolve_db_path
    from study.survey import TerminalIO
    from study.trial import RichStatusDisplay

    world = world.strip().lower()
    input_kind = input_kind.strip().lower()
    if world not in ("sim", "kinova"):
        raise UserError(f"--world: expected sim or kinova, got {world!r}")
    if input_kind not in ("joystick", "keyboard", "scripted"):
        raise UserError(f"--input: expected joystick, keyboard or scripted, got {input_kind!r}")
    if world == "kinova" and input_kind == "keyboard":
        # On the arm the experimenter's success / failure keys read the same terminal as the keyboard stick.
        raise UserError("--world kinova needs --input joystick (or scripted): the keyboard stick and the "
                        "experimenter's success / failure keys would share one terminal")
    pace = (pace or ("fast" if input_kind == "scripted" else "realtime")).strip().lower()
    if pace not in ("realtime", "fast"):
        raise UserError(f"--pace: expected realtime or fast, got {pace!r}")
    db_path = resolve_db_path(db)
    if not db_path.is_file():
        raise UserError(f"{db_path}: no such study database; run vosa-study init PROTOCOL --db {db_path} first")
    with StudyStore.open(db_path) as store:
        protocol = store.protocol
        store.participant(code)  # a UserError naming the code when it is not enrolled
        devices = _device_factory(input_kind, script, protocol)
        credentials = {"kinova_ip": kinova_ip, "kinova_username": kinova_username, "kinova_password": kinova_password}
        worlds = _world_factory(world, gui, credentials, realtime=pace == "realtime")
        io = TerminalIO()
        display_factory = None
        if sys.stdout.isatty():
            console = Console()
            display_factory = lambda: RichStatusDisplay(console)  # noqa: E731
        outcome = run_session(store, code, worlds, devices, io, display_factory=display_factory)
    if outcome.end is SessionEnd.INTERRUPTED:
        raise typer.Exit(130)
