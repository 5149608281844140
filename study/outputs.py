"""Output folders that never lose a file of the user's: what ``export`` and ``analyze`` write into.

A command may write into a folder that is new, empty, or holds only what vosa-study wrote there before. Each
output folder carries a manifest (``.vosa-study-files.json``: the tool that wrote it and every file it wrote);
a file the manifest does not list, or a folder without a manifest that is not empty, is refused before anything
is written, so nothing of the user's (notes, a copied database) is ever deleted. A sub-folder that is itself a
vosa-study output (the pilot's ``export/`` inside its analysis folder) is kept as it is.

Writing: the whole output is built in a temporary folder beside the target (``.<name>.tmp-<pid>``), then the
old output is moved aside, the new one renamed into place, and the old one's listed files deleted. A kill at
any moment leaves the old output or the whole new one in place (never a half-written mix); the next run of any
command writing there finishes or undoes what the killed one left (``.<name>.tmp-<pid>`` / ``.old-<pid>`` of a
process that is gone).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from study.errors import UserError, environment_error
from study.signals import process_alive

MANIFEST = ".vosa-study-files.json"
_MARK = ".vosa-study-building"  # inside a temporary folder: proof that it is ours to delete


@dataclass(frozen=True)
class OutputFolder:
    """A folder checked for writing: ``path``, the ``tool`` writing it ("export", "analysis"), the files its
    manifest listed (relative POSIX paths) and the sub-folders that are other vosa-study outputs."""

    path: Path
    tool: str
    previous: tuple[str, ...]
    nested: tuple[str, ...]


def _read_manifest(folder: Path) -> dict[str, Any] | None:
    try:
        data = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or not isinstance(data.get("files"), list):
        return None
    return data


def _siblings(path: Path, kind: str) -> list[tuple[Path, int]]:
    """Temporary folders of ``path`` (kind "tmp" or "old") left by processes that are gone."""
    out = []
    prefix = f".{path.name}.{kind}-"
    with contextlib.suppress(OSError):
        for entry in path.parent.iterdir():
            if entry.name.startswith(prefix) and entry.name[len(prefix):].isdigit():
                pid = int(entry.name[len(prefix):])
                if pid != os.getpid() and not process_alive(pid):
                    out.append((entry, pid))
    return out


def clean_stale(path: Path) -> None:
    """Finish or undo what a killed writer of ``path`` left: its temporary build folder is deleted (only when
    it holds our building mark); an old output moved aside is put back when ``path`` is missing, else its
    listed files are deleted as the killed run would have done."""
    for tmp, _ in _siblings(path, "tmp"):
        if (tmp / _MARK).exists():
            shutil.rmtree(tmp, ignore_errors=True)
    for old, _ in _siblings(path, "old"):
        if not path.exists():
            os.rename(old, path)
        else:
            manifest = _read_manifest(old) or {"files": []}
            _retire(old, path, [str(f) for f in manifest["files"]])


def _article(word: str) -> str:
    return f"an {word}" if word[:1].lower() in "aeiou" else f"a {word}"


def claim(path: Path | str, tool: str, what: str, owned: tuple[str, ...] = ()) -> OutputFolder:
    """Check that ``path`` may receive ``tool``'s output (see the module docstring); UserError (one line)
    otherwise, before anything is written. ``what`` names the option in messages (e.g. "export DIR").
    ``owned``: sub-folders whose whole content the tool writes (a sweep's ``cells``), listed in its manifest by
    their name with a trailing slash."""
    if str(path).strip() in ("", ".", "/") or Path(path).name in ("", ".."):
        raise UserError(f"{what} {str(path)!r}: expected the name of an output folder (new, empty or an earlier "
                        f"{tool} output), not the current folder or a parent; nothing was written")
    path = Path(path)
    try:
        clean_stale(path)
        if path.is_symlink() and not path.exists():
            raise UserError(f"{what} {path}: a broken symbolic link; expected a folder")
        if not path.exists():
            return OutputFolder(path, tool, (), ())
        if not path.is_dir():
            raise UserError(f"{what} {path}: a file, not a folder; expected a new, empty or earlier {tool} folder")
        entries = sorted(p for p in path.rglob("*"))
    except OSError as exc:
        raise environment_error(exc, path) from None
    except ValueError as exc:  # a NUL byte in the path
        raise UserError(f"{what} {str(path)!r}: not a usable path ({exc})") from None
    if not entries:
        return OutputFolder(path, tool, (), ())
    nested = sorted(e.name for e in entries if e.is_dir() and e.parent == path and _read_manifest(e) is not None)
    manifest = _read_manifest(path)
    if manifest is not None and manifest.get("tool") != tool:
        raise UserError(f"{what} {path}: holds a vosa-study {manifest.get('tool')!r} output, not {_article(tool)}; "
                        "choose another folder")
    listed = {str(f) for f in manifest["files"]} if manifest is not None else set()
    mine = {d for d in owned if f"{d}/" in listed}
    for entry in entries:
        rel = entry.relative_to(path)
        if rel.parts[0] in nested or rel.as_posix() == MANIFEST or entry.is_dir() or \
                rel.as_posix().startswith(f".{MANIFEST}."):
            continue
        if len(rel.parts) > 1 and rel.parts[0] in mine:
            continue
        if manifest is None:
            raise UserError(f"{what} {path}: not empty and holds no earlier vosa-study {tool} (no {MANIFEST}); "
                            "choose a new or empty folder (nothing was written, nothing of yours is touched)")
        if rel.as_posix() not in listed:
            raise UserError(f"{what} {path}: holds {rel.as_posix()}, which vosa-study did not write; move it away "
                            "or choose another folder (nothing was written)")
    return OutputFolder(path, tool, tuple(sorted(listed)), tuple(nested))


def record(folder: OutputFolder, files: list[str]) -> OutputFolder:
    """For a tool that fills its folder over time (a sweep): write the folder's manifest now, listing
    ``files`` (relative POSIX paths; ``name/`` for a sub-folder the tool owns whole) with what it listed
    before, before the files themselves are written; the folder is made when missing."""
    listed = sorted({*folder.previous, *files})
    manifest = {"tool": folder.tool, "written_by": _version(), "files": listed}
    try:
        folder.path.mkdir(parents=True, exist_ok=True)
        tmp = folder.path / f".{MANIFEST}.{os.getpid()}.tmp"
        tmp.write_text(json.dumps(manifest, indent=1) + "\n", encoding="utf-8")
        os.replace(tmp, folder.path / MANIFEST)
    except OSError as exc:
        raise environment_error(exc) from None
    return OutputFolder(folder.path, folder.tool, tuple(listed), folder.nested)


def publish(folder: OutputFolder, build: Callable[[Path], None]) -> list[Path]:
    """Build the output with ``build(tmp)`` in a temporary folder, then put it in place of ``folder``'s old
    output (see the module docstring); the files written, as paths under ``folder.path``.

    Any failure (a full disk, a read-only folder) leaves the old output as it was and no temporary folder;
    an ``OSError`` becomes one line naming the file and the cause.
    """
    out = folder.path
    tmp = out.parent / f".{out.name}.tmp-{os.getpid()}"
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        if tmp.exists():
            shutil.rmtree(tmp)
        tmp.mkdir()
        (tmp / _MARK).touch()
        build(tmp)
        (tmp / _MARK).unlink()
        files = sorted(p.relative_to(tmp).as_posix() for p in tmp.rglob("*") if p.is_file())
        manifest = {"tool": folder.tool, "written_by": _version(), "files": files}
        (tmp / MANIFEST).write_text(json.dumps(manifest, indent=1) + "\n", encoding="utf-8")
        _fsync_tree(tmp)
        if out.exists():
            old = out.parent / f".{out.name}.old-{os.getpid()}"
            os.rename(out, old)
            try:
                os.rename(tmp, out)
            except BaseException:
                os.rename(old, out)
                raise
            _retire(old, out, list(folder.previous))
        else:
            os.rename(tmp, out)
    except OSError as exc:
        raise environment_error(exc) from None
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return [out / f for f in files]


def _retire(old: Path, out: Path, listed: list[str]) -> None:
    """Empty the old output moved aside: nested vosa-study outputs go back into ``out``, the files the old
    manifest listed are deleted, and the folder is removed when nothing else is left (else it stays, and
    nothing in it is lost)."""
    for entry in sorted(old.iterdir()):
        if entry.is_dir() and _read_manifest(entry) is not None and not (out / entry.name).exists():
            os.rename(entry, out / entry.name)
    for rel in [*listed, MANIFEST]:
        with contextlib.suppress(FileNotFoundError, IsADirectoryError):
            (old / rel).unlink()
    for d in sorted((p for p in old.rglob("*") if p.is_dir()), key=lambda p: len(p.parts), reverse=True):
        with contextlib.suppress(OSError):
            d.rmdir()
    with contextlib.suppress(OSError):
        old.rmdir()


def _fsync_tree(folder: Path) -> None:
    for p in folder.rglob("*"):
        if p.is_file():
            with open(p, "rb") as handle:
                os.fsync(handle.fileno())


def _version() -> str:
    from study import __version__

    return f"vosa-study {__version__}"
