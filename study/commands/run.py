"""``vosa-study run CODE``: run (or resume) one participant's session (design 3.3).

    vosa-study run P07 --world sim --input joystick            # the PyBullet simulation, the Xbox 360 controller
    vosa-study run P07 --world sim --input keyboard --gui      # a desk without a controller; the participant's window
    vosa-study run P07 --input scripted --script demo.csv      # a scripted replay (every attempt plays the file)
    vosa-study run P07 --input scripted --script scripts/      # one script per task (see ``_script_for``)
    vosa-study run P07 --world kinova --kinova-ip 192.168.1.10 # the real arm (credentials: options or environment)

``--gui`` opens the participant's window (``study.screen``): in simulation a third-person view of the table
from the protocol's ``[viewer]`` with the heads-up display; on the real arm the heads-up display alone.

Every prompt reads a line from standard input, so a pipe can drive a whole session. Exit codes: 0 when the
session completed, was stopped by the experimenter (q) or the participant was aborted; 130 after Ctrl-C or an
interruption that is not the participant's (an unplugged controller; on the arm a fault, the emergency stop, a
lost link or camera): the arm stopped, the attempt kept as interrupted, run again to resume; 2 for a mistake at
the command line, in a file, or input that ended early.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from study.errors import UserError
from study.terminal import console as terminal_console
from study.terminal import require_input

if TYPE_CHECKING:
    from study.protocol import Protocol
    from study.screen.screen import ParticipantScreen
    from study.session import AttemptContext, DeviceFactory, WorldFactory
    from study.worlds.base import World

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


def _scripted_factory(script: Path, protocol: Protocol) -> DeviceFactory:
    """A device factory replaying ``script`` (a file, or a folder of per-task files), validated up front."""
    from study.inputs.scripted import ScriptedDevice, ScriptEvent, load_script

    if script.is_dir():
        cache: dict[Path, list[ScriptEvent]] = {}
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

        def factory(context: AttemptContext) -> ScriptedDevice:
            # An attempt always runs under a treatment (only a preference step has none); every pair was
            # checked above to have its script.
            assert context.step.treatment is not None
            path = _script_for(script, context.step.task, context.step.treatment)
            assert path is not None
            return ScriptedDevice(cache[path], name=f"script {path.name}")

        return factory
    events = load_script(script)
    return lambda context: ScriptedDevice(events, name=f"script {script.name}")


def _device_factory(
    kind: str, script: Path | None, protocol: Protocol, screen: ParticipantScreen | None = None
) -> DeviceFactory:
    """Each attempt's input device; the keyboard reads ``screen``'s window while it is up, else the terminal."""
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

        if screen is None and not sys.stdin.isatty():
            raise UserError("--input keyboard needs a terminal on standard input (or --gui, whose window takes "
                            "the keys); use --input scripted for a pipe")  # fmt: skip

        def keyboard(context: AttemptContext) -> KeyboardDevice:
            # The participant's window takes the keys while it is up (exact key-down / key-up); a lost window
            # leaves the terminal's keys. The legend at every attempt's start: the keys in front of them.
            window = screen if screen is not None and screen.reads_keys else None
            return KeyboardDevice(speed_m_s=protocol.speed_m_s, legend_to=sys.stdout, window=window)

        return keyboard
    raise UserError(f"--input: expected joystick, keyboard or scripted, got {kind!r}")


def _world_factory(
    kind: str, screen: ParticipantScreen | None, kinova: dict[str, str | None], realtime: bool = False
) -> WorldFactory:
    """The session's world factory; ``screen`` (a ``ParticipantScreen`` or None) follows a simulated world."""
    if kind == "sim":

        def make_sim(protocol: Protocol) -> World:
            from study.worlds.from_protocol import simulated_world

            # Headless even with --gui: the participant's window renders a mirror of it in its own process.
            world = simulated_world(protocol, realtime=realtime)
            return world if screen is None else screen.follow(world)

        return make_sim
    if kind == "kinova":

        def make_kinova(protocol: Protocol) -> World:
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
        bool,
        # metavar "": a flag takes no value; without it the help shows "--gui <bool>".
        typer.Option("--gui", metavar="", help="Open the participant's window: the 3-D view and the heads-up "
                     "display (sim), the heads-up display alone (kinova). Needs a display."),
    ] = False,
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
    from study.session import SessionEnd, run_session, task_of, terminal_experimenter
    from study.storage import StudyStore, resolve_db_path
    from study.survey import TerminalIO
    from study.trial import DisplayGroup, RichStatusDisplay, StatusDisplay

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
    require_input("every prompt of the session")
    db_path = resolve_db_path(db)
    if not db_path.is_file():
        raise UserError(f"{db_path}: no such study database; run vosa-study init PROTOCOL --db {db_path} first")
    with StudyStore.open(db_path) as store:
        protocol = store.protocol
        store.participant(code)  # a UserError naming the code when it is not enrolled
        credentials = {"kinova_ip": kinova_ip, "kinova_username": kinova_username, "kinova_password": kinova_password}
        io = TerminalIO()
        screen = None
        if gui:
            from study.inputs.keyboard import KEY_LEGEND
            from study.screen.screen import ParticipantScreen

            screen = ParticipantScreen(protocol.viewer, keys=KEY_LEGEND if input_kind == "keyboard" else "",
                                       hud_only=world == "kinova", notify=io.say)  # fmt: skip
            screen.open()
        console = terminal_console() if sys.stdout.isatty() else None

        def display_factory() -> Any:
            displays: list[StatusDisplay] = [RichStatusDisplay(console)] if console is not None else []
            if screen is not None:
                displays.append(screen.attempt_display())
            return DisplayGroup(*displays) if displays else None

        try:
            devices = _device_factory(input_kind, script, protocol, screen)
            worlds = _world_factory(world, screen, credentials, realtime=pace == "realtime")
            experimenter = None
            if screen is not None:
                from study.screen.screen import SceneWhileWaiting

                experimenter = SceneWhileWaiting(terminal_experimenter(store, code, io), screen,
                                                 lambda step: protocol.scene_for(task_of(protocol, step)),
                                                 lambda step: task_of(protocol, step).instructions)  # fmt: skip
            outcome = run_session(store, code, worlds, devices, io, experimenter=experimenter,
                                  display_factory=display_factory)  # fmt: skip
        finally:
            if screen is not None:
                screen.close()
    if outcome.end is SessionEnd.INTERRUPTED:
        raise typer.Exit(130)
