"""``vosa-study backup DEST``: a consistent copy of the study database, safe while a session runs.

    vosa-study backup /media/usb/                  # an existing folder -> /media/usb/<study>-<UTC time>.db
    vosa-study backup backups/vosapaper-day3.db    # that exact new .db file, in an existing folder

The copy goes through SQLite's online backup API, so it holds every committed row, including those still in
the ``-wal`` file after a crash; a file copy of the ``.db`` alone can miss them.

A backup is never reported for a copy that is not where the experimenter asked: a folder that does not exist
(a USB stick not mounted, so ``/media/usb/`` is missing) is refused, never taken for a file name; a file name
must end in ``.db`` and its folder must exist (nothing is created). A destination on the same disk as the
study (e.g. an empty mount point whose stick is not mounted) is backed up but named in a warning.
"""

from __future__ import annotations

import datetime as dt
import os
from pathlib import Path
from typing import Annotated

import typer

from study.errors import UserError


def register(app: typer.Typer) -> None:
    app.command("backup")(backup)


def backup_target(dest: str, db_path: Path, now: dt.datetime | None = None) -> Path:
    """Where the copy of ``db_path`` goes for the command line's ``dest`` (the text as typed).

    An existing folder gets ``<db stem>-<UTC date and time>.db``; anything else must name a new ``.db`` file in
    an existing folder. UserError (one line, nothing written) for a folder that does not exist, a name ending
    in a path separator that is not a folder, or a file name without ``.db``.
    """
    if not dest.strip():
        raise UserError("backup: expected a folder or a new .db file, got an empty destination")
    path = Path(dest)
    if path.is_dir():
        stamp = (now or dt.datetime.now(dt.UTC)).strftime("%Y%m%dT%H%M%SZ")
        return path / f"{db_path.stem}-{stamp}.db"
    separators = (os.sep, os.altsep) if os.altsep else (os.sep,)
    if dest.endswith(separators):
        raise UserError(f"{dest}: no such folder (is the disk mounted?); nothing was written")
    if path.suffix != ".db":
        raise UserError(f"{dest}: no such folder, and not a .db file name (is the disk mounted?): expected an "
                        "existing folder or a new file ending in .db; nothing was written")
    if not path.parent.is_dir():
        raise UserError(f"{dest}: the folder {path.parent} does not exist (is the disk mounted?); create it "
                        "first; nothing was written")
    return path


def restore_steps(copy: Path, db_path: Path) -> list[str]:
    """The guide's whole restore procedure for ``copy`` of the study at ``db_path``, one line per step."""
    return [
        "To restore this copy, with no session running:",
        f"  1. move {db_path} together with {db_path}-wal and {db_path}-shm (where present) into another folder "
        "(never one without the others; keep them for inspection);",
        f"  2. copy {copy} to {db_path};",
        "  3. run vosa-study status: sessions after the backup must be run again.",
    ]


def disk_of(path: Path) -> int | None:
    """The id of the file system (the disk) ``path`` lives on; None when it cannot be read."""
    try:
        return os.stat(path).st_dev
    except OSError:
        return None


def _same_disk(target: Path, db_path: Path) -> bool:
    disk = disk_of(target.parent)
    return disk is not None and disk == disk_of(db_path)


def backup(
    dest: Annotated[str, typer.Argument(help="An existing folder (a dated name is chosen), or a new .db file in "
                                        "an existing folder.")],
    db: Annotated[Path | None, typer.Option("--db", help="Study database (default: the only study *.db under "
                                            "data/, pilots skipped).")] = None,
) -> None:
    """Copy the study database to DEST consistently (SQLite's online backup), even while a session runs."""
    from study.storage import StudyStore, resolve_db_path

    path = resolve_db_path(db)
    with StudyStore.open(path, verify=False) as store:
        target = store.backup(backup_target(dest, path))
    with StudyStore.open(target, verify=False) as copy:  # the copy passes the same gate as the study
        counts = copy.connection.execute(
            "SELECT (SELECT count(*) FROM participants), (SELECT count(*) FROM attempts)"
        ).fetchone()
    typer.echo(f"Backed up {path} to {target}: {counts[0]} participants, {counts[1]} attempts.")
    if _same_disk(target, path):
        typer.echo(f"warning: {target.parent} is on the same disk as {path} (a stick that is not mounted?): "
                   "copy the backup onto another disk as well.", err=True)
    for line in restore_steps(target, path):
        typer.echo(line)
