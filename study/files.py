"""The one check of a file the user names for reading: it must be a regular file.

Opening a named pipe (FIFO) for reading blocks until some other process writes to it, and a character device
(``/dev/zero``, a terminal) never ends: either would hang a command with no message. Every reader of a file
the user names (a tidy CSV or preference CSV, ``--protocol``, ``run --script``) calls ``check_regular`` before
it opens the file; protocols and scenes (``study.config_file.read_toml``) and study databases
(``study.storage.gate``) refuse anything but a regular file themselves.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from study.errors import UserError

_KINDS = ((stat.S_ISFIFO, "a named pipe (FIFO)"), (stat.S_ISSOCK, "a socket"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"))


def check_regular(path: Path | str, what: str) -> None:
    """UserError naming ``what`` (an option or a file's role) when ``path`` exists but is not a regular file or a
    folder; a missing path is left to the reader, whose message says what was expected."""
    try:
        mode = os.stat(path).st_mode
    except (OSError, ValueError):
        return
    for test, kind in _KINDS:
        if test(mode):
            raise UserError(f"{what} {path}: {kind}, which would block or never end; expected a regular file")
