"""Errors shown to the experimenter as one line, with exit code 2."""

from __future__ import annotations

import errno
import sqlite3


class UserError(Exception):
    """A mistake the person at the keyboard can fix: shown as one line, exit code 2, nothing written."""

    exit_code = 2


class ConfigError(UserError):
    """A protocol or scene file with a wrong key or value.

    The message names the file, the key (dotted path) and what was expected, e.g.
    ``protocols/paper.toml: tasks.shelving.time_limit_s: expected a positive number, got "ten"``.
    """

    def __init__(self, file: str, key: str, expected: str, got: object = None) -> None:
        self.file, self.key, self.expected, self.got = file, key, expected, got
        detail = f"expected {expected}" if got is None else f"expected {expected}, got {got!r}"
        super().__init__(f"{file}: {key}: {detail}")


_ERRNO_ADVICE = {
    errno.ENOSPC: "the disk is full: free some space and run the command again",
    errno.EDQUOT: "the disk quota is used up: free some space and run the command again",
    errno.EROFS: "the storage is read-only: use writable storage",
    errno.EACCES: "permission denied: check the file's and its folder's permissions",
    errno.EPERM: "not permitted: check the file's and its folder's permissions",
    errno.ELOOP: "too many symbolic links (a link loop?)",
    errno.ENAMETOOLONG: "the path is too long",
    errno.ENOENT: "no such file or folder",
    errno.ENOTDIR: "a part of the path is not a folder",
    errno.EISDIR: "it is a folder, not a file",
    errno.EIO: "the storage failed to read or write: check the disk",
}


def environment_error(exc: BaseException, file: object = None) -> UserError:
    """One line for a failure of the machine rather than of the input: an ``OSError`` (disk full, read-only
    media, permissions, odd paths) or an ``sqlite3.Error``, naming the file (``file``, else the error's own)
    and the cause. What was confirmed before the failure stays where it was written."""
    if isinstance(exc, UserError):
        return exc
    if isinstance(exc, OSError):
        name = file if file is not None else (exc.filename if exc.filename is not None else "a file")
        cause = _ERRNO_ADVICE.get(exc.errno or 0, exc.strerror or str(exc))
        return UserError(f"{name}: {cause} ({exc.strerror or exc}); nothing more was written")
    if isinstance(exc, sqlite3.Error):
        return UserError(f"{file or 'the study database'}: sqlite: {exc}; nothing more was written")
    return UserError(f"{file or 'a file'}: {exc}")
