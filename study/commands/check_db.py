"""``vosa-study check-db [--db PATH]``: what is damaged in a study database, one line per finding.

Runs SQLite's full ``integrity_check`` (every page, index and constraint; slower than the ``quick_check``
every command runs on open) and ``foreign_key_check``, and checks every frozen protocol and scene text against
its stored sha256 and the protocol hash (``study.storage.integrity``). Reads only: nothing in the database is
changed. Exit code 0 when sound, 1 when something is damaged, 2 when the file is not a study database at all.
"""

from __future__ import annotations

import sqlite3
from pathlib import Path
from typing import Annotated

import typer

from study.errors import UserError


def register(app: typer.Typer) -> None:
    app.command("check-db")(check_db)


def check_db(
    db: Annotated[Path | None, typer.Option("--db", help="Study database (default: the only *.db under data/).")]
    = None,
) -> None:
    """Check a study database fully (SQLite's integrity_check and the frozen files' hashes); one line each."""
    from study.storage import resolve_db_path
    from study.storage.gate import remove_unused_companions
    from study.storage.integrity import database_findings
    from study.storage.values import display_path

    path = resolve_db_path(db)
    shown = display_path(path)
    if not path.is_file():
        raise UserError(f"{shown}: no such study database; expected a file made by `vosa-study init`")
    with open(path, "rb") as f:
        if f.read(16) != b"SQLite format 3\x00":
            raise UserError(f"{shown} is not an SQLite database: expected a vosa-study database")
    companions = [Path(f"{path}{suffix}") for suffix in ("-wal", "-shm")]
    made = [p for p in companions if not p.exists()]
    try:
        # Read-only: a checker changes nothing (SQLite may still make the -wal / -shm it reads through).
        conn = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True)
        try:
            findings = database_findings(conn)
        finally:
            conn.close()
    except sqlite3.Error as exc:
        findings = [f"sqlite cannot read it: {exc}"]
    finally:
        remove_unused_companions(made)
    if not findings:
        typer.echo(f"{shown}: ok (sqlite integrity_check, foreign keys, the frozen protocol's and scenes' hashes)")
        return
    for finding in findings:
        typer.echo(f"{shown}: {finding}")
    typer.echo(f"{shown}: {len(findings)} finding(s): restore the latest backup (`vosa-study backup DEST` makes one) "
               "and keep this file for inspection", err=True)
    raise typer.Exit(1)
