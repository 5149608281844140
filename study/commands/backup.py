"""``vosa-study backup DEST``: a consistent copy of the study database, safe while a session runs.

    vosa-study backup /media/usb/                  # -> /media/usb/<study>-<UTC time>.db
    vosa-study backup backups/vosapaper-day3.db    # that exact (new) file

The copy goes through SQLite's online backup API, so it holds every committed row, including those still in
the ``-wal`` file after a crash; a file copy of the ``.db`` alone can miss them.
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path
from typing import Annotated

import typer


def register(app: typer.Typer) -> None:
    app.command("backup")(backup)


def backup(
    dest: Annotated[Path, typer.Argument(help="A new .db file, or an existing folder (a dated name is chosen).")],
    db: Annotated[Path | None, typer.Option("--db", help="Study database (default: the only *.db under data/).")]
    = None,
) -> None:
    """Copy the study database to DEST consistently (SQLite's online backup), even while a session runs."""
    from study.storage import StudyStore, resolve_db_path

    path = resolve_db_path(db)
    with StudyStore.open(path, verify=False) as store:
        target = dest
        if dest.is_dir():
            stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%SZ")
            target = dest / f"{path.stem}-{stamp}.db"
        store.backup(target)
    with StudyStore.open(target, verify=False) as copy:  # the copy passes the same gate as the study
        counts = copy.connection.execute(
            "SELECT (SELECT count(*) FROM participants), (SELECT count(*) FROM attempts)"
        ).fetchone()
    typer.echo(f"Backed up {path} to {target}: {counts[0]} participants, {counts[1]} attempts; restore by copying "
               f"it back to {path} while no session runs.")
