"""The experimenter's command line: ``vosa-study``.

Each command lives in its own module under ``study/commands/`` and registers itself on the app; heavy
imports (pybullet, pandas, torch) happen inside the command, so ``--help`` stays fast.
Errors a person can fix (``UserError``) print one line and exit with code 2.
"""

from __future__ import annotations

import importlib
import signal
import sqlite3
import sys
from typing import NoReturn

import typer
from rich.console import Console

from study import __version__
from study.errors import UserError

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
)

app = typer.Typer(
    name="vosa-study",
    help="Run and analyse shared-autonomy user studies (Teleop, SAG, VOSA) in simulation or on a Kinova Gen3.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
err_console = Console(stderr=True)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"vosa-study {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version."),
) -> None:
    """Run and analyse shared-autonomy user studies."""


for _name in COMMAND_MODULES:
    importlib.import_module(_name).register(app)


def main() -> None:
    """Console entry point: run the app, turning a ``UserError`` into one line and exit code 2.

    The environment's failures that no command foresaw (a full disk, a read-only folder, a damaged database
    met mid-command) are one line too, naming the file and the cause, exit code 2.
    """
    from study.errors import environment_error
    from study.signals import terminate_as_interrupt

    previous = terminate_as_interrupt()
    try:
        app()
    except UserError as exc:
        _fail(exc)
    except (OSError, sqlite3.Error) as exc:
        _fail(environment_error(exc))
    finally:
        signal.signal(signal.SIGTERM, previous)  # an embedding process (a test runner) gets its own back


def _fail(exc: UserError) -> NoReturn:
    err_console.print(f"[bold red]error:[/] {exc}", highlight=False, soft_wrap=True)
    sys.exit(exc.exit_code)


if __name__ == "__main__":
    main()
