"""The experimenter's command line: ``vosa-study``.

Each command lives in its own module under ``study/commands/`` and registers itself on the app; heavy
imports (pybullet, pandas, torch) happen inside the command, so ``--help`` stays fast.
Errors a person can fix (``UserError``) print one line and exit with code 2. Before any command the standard
streams are checked (``study.terminal.check_streams``); every line is printed as written, never as rich markup
(``study.terminal.console``); a standard output that fails mid-command is reported as a lost report, the work
kept, and a reader that stops reading (``| head``) ends the command quietly with status 0.
"""

from __future__ import annotations

import functools
import importlib
import signal
import sqlite3
import sys
from collections.abc import Callable
from typing import Any, NoReturn

import typer

from study import __version__
from study.errors import UserError
from study.terminal import check_streams, console, silence_stdout, stdout_failed, styled

# Modules that define commands; each exposes ``register(app: typer.Typer) -> None``.
COMMAND_MODULES: tuple[str, ...] = (
    "study.commands.demo",
    "study.commands.analyze",
    "study.commands.run",
    "study.commands.admin",
    "study.commands.check",
    "study.commands.pilot",
    "study.commands.snapshot",
    "study.commands.power",
    "study.commands.backup",
    "study.commands.sweep",
    "study.commands.calibrate",
    "study.commands.check_db",
)

app = typer.Typer(
    name="vosa-study",
    help="Run and analyse shared-autonomy user studies (Teleop, SAG, VOSA) in simulation or on a Kinova Gen3.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"vosa-study {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version."),
) -> None:
    """Run and analyse shared-autonomy user studies."""


class OutputLost(UserError):
    """Standard output failed while a command ran (a reader that went away, a full disk): what the command
    confirmed is saved; only its report is lost. ``quiet`` for a reader that simply stopped reading."""

    def __init__(self, exc: OSError) -> None:
        self.quiet = isinstance(exc, BrokenPipeError)
        super().__init__(f"standard output could not be written ({exc.strerror or exc}): what the command did is "
                         "saved, only its report is lost; look with `vosa-study status` before running it again")


def _guarded(command: Callable[..., Any]) -> Callable[..., Any]:
    """``command`` with standard output's failures turned into ``OutputLost``: click's own handler would make
    a closed pipe exit 1 and a full one "run it again" (which would do the work twice)."""

    @functools.wraps(command)
    def run(*args: Any, **kwargs: Any) -> Any:
        try:
            return command(*args, **kwargs)
        except OSError as exc:
            if stdout_failed(exc):
                raise OutputLost(exc) from None
            raise

    return run


for _name in COMMAND_MODULES:
    importlib.import_module(_name).register(app)
for _info in app.registered_commands:
    if _info.callback is not None:
        _info.callback = _guarded(_info.callback)


def main() -> None:
    """Console entry point: run the app, turning a ``UserError`` into one line and exit code 2.

    The environment's failures that no command foresaw (a full disk, a read-only folder, a damaged database
    met mid-command) are one line too, naming the file and the cause, exit code 2.
    """
    from study.errors import environment_error
    from study.signals import terminate_as_interrupt

    previous = terminate_as_interrupt()
    try:
        check_streams()
        app()
    except OutputLost as exc:
        silence_stdout()
        if exc.quiet:
            sys.exit(0)  # `vosa-study status | head -1`: the reader had what it wanted
        _fail(exc)
    except UserError as exc:
        _fail(exc)
    except (OSError, sqlite3.Error) as exc:
        _fail(environment_error(exc))
    finally:
        signal.signal(signal.SIGTERM, previous)  # an embedding process (a test runner) gets its own back
        _flush_stdout()


def _flush_stdout() -> None:
    """Flush standard output now, so a reader gone away is met here, not in Python's flush at exit."""
    try:
        sys.stdout.flush()
    except (OSError, ValueError):
        silence_stdout()


def _fail(exc: UserError) -> NoReturn:
    console(stderr=True).print(styled("error:", "bold red", str(exc)))
    sys.exit(exc.exit_code)


if __name__ == "__main__":
    main()
