"""The experimenter's terminal: the one safe way to print text that holds user input, and the one check of the
standard streams.

Printing. Every rich ``Console`` of the CLI comes from ``console()``: markup, emoji codes and highlighting are
off, so a protocol titled "Study [/] one", a code ``[p01]`` or a path ``[/]dir`` prints as written (rich would
read them as style tags, drop them or raise ``MarkupError``), tables' titles and cells included. A styled word
("note:", "error:") is added with ``styled``, which styles only the word, never the text after it.

Streams. ``check_streams`` runs before any command: a standard stream that is closed (``>&-``, ``<&-``) gets
``/dev/null`` in its place, so nothing else ever sees ``sys.stdout is None`` and no file the command opens
takes descriptor 0, 1 or 2; a closed or unwritable standard output (``>/dev/full``, a full disk, a stream
opened read-only) is refused with one line before any work, because the report of what the command did would
be lost and the user, told to run it again, would do the work twice. A closed standard input is refused only
by the commands that read it (``require_input``).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import stat
import sys
from dataclasses import dataclass

from rich.console import Console
from rich.text import Text

from study.errors import UserError


class _PlainConsole(Console):
    """rich's Console with a closed pipe left to the CLI (rich's own handler exits with status 1)."""

    def on_broken_pipe(self) -> None:
        self.quiet = True
        raise BrokenPipeError(errno.EPIPE, "Broken pipe")


def console(stderr: bool = False, width: int | None = None) -> Console:
    """A rich Console that prints text as written (no markup, emoji codes nor highlighting); ``width`` None
    lets rich measure the terminal. Made at call time, so redirections and COLUMNS are those of the call. A
    reader gone away raises ``BrokenPipeError`` (``study.cli`` ends quietly with status 0)."""
    return _PlainConsole(stderr=stderr, markup=False, emoji=False, highlight=False, soft_wrap=True, width=width)


def styled(label: str, style: str, text: str = "") -> Text:
    """``label`` in ``style`` followed by ``text`` as written (``styled("note:", "yellow", message)``)."""
    return Text.assemble((label, style), (f" {text}" if text else ""))


@dataclass
class StreamState:
    """What ``check_streams`` found: which standard streams were closed when the command started."""

    stdin_closed: bool = False
    stdout_closed: bool = False
    stderr_closed: bool = False


STATE = StreamState()


def _closed(fd: int) -> bool:
    try:
        os.fstat(fd)
    except OSError:
        return True
    return False


def _fill(fd: int, flags: int) -> None:
    """Open /dev/null onto the closed descriptor ``fd`` (0, 1 or 2)."""
    null = os.open(os.devnull, flags)
    if null != fd:
        os.dup2(null, fd)
        os.close(null)


def _unwritable(fd: int) -> str | None:
    """Why output to ``fd`` would fail, or None: opened read-only, /dev/full, or a file on a full disk."""
    try:
        if fcntl.fcntl(fd, fcntl.F_GETFL) & os.O_ACCMODE == os.O_RDONLY:
            return "it is open for reading only"
        info = os.fstat(fd)
        if stat.S_ISCHR(info.st_mode):
            with contextlib.suppress(OSError):
                if info.st_rdev == os.stat("/dev/full").st_rdev:
                    return "it is /dev/full (every write fails: the disk is full)"
        elif stat.S_ISREG(info.st_mode):
            fs = os.fstatvfs(fd)
            if fs.f_bavail == 0 and os.geteuid() != 0:
                return "the disk it is on is full"
    except OSError:
        return None
    return None


def check_streams() -> StreamState:
    """Check the standard streams before a command runs (see the module docstring); UserError for a closed
    or unwritable standard output."""
    global STATE
    state = StreamState(_closed(0), _closed(1), _closed(2))
    for fd, closed, flags in ((0, state.stdin_closed, os.O_RDONLY), (1, state.stdout_closed, os.O_WRONLY),
                              (2, state.stderr_closed, os.O_WRONLY)):
        if closed:
            _fill(fd, flags)
    if state.stdin_closed:
        sys.stdin = open(os.devnull, encoding="utf-8")  # noqa: SIM115 - it stays open for the process
    if state.stderr_closed:
        sys.stderr = open(os.devnull, "w", encoding="utf-8")  # noqa: SIM115
    STATE = state
    if state.stdout_closed:
        sys.stdout = open(os.devnull, "w", encoding="utf-8")  # noqa: SIM115
        raise UserError("standard output is closed: vosa-study reports there what it did; give it a terminal, "
                        "a file or a pipe (nothing was done)")
    why = _unwritable(1)
    if why is not None:
        raise UserError(f"standard output cannot be written ({why}): vosa-study reports there what it did; give "
                        "it a terminal, a file with room or a pipe (nothing was done)")
    return state


def require_input(what: str) -> None:
    """Refuse (UserError) a command that reads standard input when it was closed: ``what`` says what it reads."""
    if STATE.stdin_closed or sys.stdin is None:
        raise UserError(f"standard input is closed: {what} is read from it; give it a terminal, a file or a pipe "
                        "(nothing was done)")


def stdout_failed(exc: BaseException) -> bool:
    """Whether ``exc`` (an OSError met while the command ran) is standard output failing: a reader that went
    away (EPIPE) or a stream that cannot take more (ENOSPC, EIO), not a file the command writes."""
    if not isinstance(exc, OSError) or exc.filename is not None:
        return False
    if isinstance(exc, BrokenPipeError):
        return True
    if exc.errno not in (errno.ENOSPC, errno.EIO, errno.EDQUOT, errno.EFBIG):
        return False
    try:
        sys.stdout.flush()  # what failed is still buffered: it fails again when stdout is the culprit
    except OSError:
        return True
    return False


def silence_stdout() -> None:
    """Point standard output at /dev/null (after it failed), so Python's own flush at exit does not fail too."""
    with contextlib.suppress(OSError, ValueError):
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, 1)
        os.close(null)
    with contextlib.suppress(Exception):
        sys.stdout = open(os.devnull, "w", encoding="utf-8")  # noqa: SIM115
