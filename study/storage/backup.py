"""A consistent copy of the study database while a session writes (``StudyStore.backup``)."""

from __future__ import annotations

import contextlib
import os
import sqlite3
from pathlib import Path

from study.errors import UserError
from study.storage.base import StoreBase
from study.storage.gate import refusal
from study.storage.values import display_path

BACKUP_TMP_SUFFIX = ".backup-tmp"


def _remove_stale_backups(dest: Path) -> None:
    """Delete what a killed ``backup`` to ``dest`` left beside it (``.NAME.PID.backup-tmp`` and its -journal,
    -wal, -shm), only where process PID is gone: a copy still being written by a live backup is kept."""
    from study.signals import process_alive

    prefix = f".{dest.name}."
    with contextlib.suppress(OSError):
        for entry in dest.parent.iterdir():
            name = entry.name
            if not name.startswith(prefix):
                continue
            rest = name[len(prefix):]
            pid, _, tail = rest.partition(".")
            if pid.isdigit() and ("." + tail).startswith(BACKUP_TMP_SUFFIX) and not process_alive(int(pid)):
                with contextlib.suppress(OSError):
                    entry.unlink()



class Backups(StoreBase):
    """The online backup of the store's database."""

    def backup(self, dest: Path | str, pages_per_step: int = 256) -> Path:
        """A consistent copy of the study database at ``dest`` (a new file), safe while a session writes.

        SQLite's online backup API copies the database as one snapshot, including what is committed but still
        in the ``-wal`` file (a plain file copy of the ``.db`` alone misses it). The copy is written under a
        temporary name beside ``dest``, checked (``quick_check``), flushed to disk and renamed into place, so
        ``dest`` is the whole copy or absent. UserError when ``dest`` exists or cannot be written.
        """
        dest = Path(dest)
        shown = display_path(dest)
        if dest.exists() or dest.is_symlink():
            raise UserError(f"{shown} already exists: a backup never replaces a file; choose a new name")
        if not dest.parent.is_dir():
            raise UserError(f"{display_path(dest.parent)} is not an existing folder: create it first")
        _remove_stale_backups(dest)
        tmp = dest.with_name(f".{dest.name}.{os.getpid()}{BACKUP_TMP_SUFFIX}")
        try:
            copy = sqlite3.connect(str(tmp), isolation_level=None)
            try:
                # Pages are copied in steps; a writer committing between steps restarts the copy from a fresh
                # snapshot (SQLite's rule for a source written by another connection), so the result is consistent.
                self.connection.backup(copy, pages=pages_per_step)
                problems = [r[0] for r in copy.execute("PRAGMA quick_check(1)")]
                if problems != ["ok"]:
                    raise UserError(f"{shown}: the copy failed its check ({problems[0]}); nothing was kept")
                # One self-contained file: nothing of the copy may live in a -wal beside it.
                copy.execute("PRAGMA journal_mode = DELETE")
            finally:
                copy.close()
            with open(tmp, "rb+") as handle:
                os.fsync(handle.fileno())
            os.link(tmp, dest)  # refuses to replace a file that appeared meanwhile
        except FileExistsError:
            raise UserError(f"{shown} already exists: a backup never replaces a file; choose a new name") from None
        except sqlite3.Error as exc:
            raise refusal(shown, exc) from None
        finally:
            for suffix in ("", "-journal", "-wal", "-shm"):
                with contextlib.suppress(OSError):
                    os.unlink(f"{tmp}{suffix}")
        return dest
