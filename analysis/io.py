"""Writing output files so that none is ever left half-written: a temporary file (or folder), then a rename."""

from __future__ import annotations

import os
import shutil
import uuid
from collections.abc import Collection, Mapping
from pathlib import Path

from study.errors import UserError


def write_atomic(path: str | Path, content: str | bytes) -> Path:
    """Write ``content`` (text as UTF-8, or bytes) to ``path`` through a temporary file in the same folder,
    flushed to disk and renamed over ``path``: a reader sees the old file or the whole new one, never part."""
    path = Path(path)
    data = content.encode("utf-8") if isinstance(content, str) else content
    # Not mkstemp: its files are private (0600); a plain exclusive open keeps the user's umask.
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        with open(tmp, "xb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def check_output_folder(out: str | Path, ours: Collection[str]) -> Path:
    """``out`` as a folder the command may fill: new, empty, or holding only files named in ``ours`` (an
    earlier run's outputs, which are replaced). Anything else is refused with a one-line ``UserError``: the
    command never mixes its files with, or deletes, files it did not write."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: exists and is not a directory; expected a directory for the outputs")
    if out.is_dir():
        foreign = sorted(p.name for p in out.iterdir() if p.name not in ours)
        if foreign:
            shown = ", ".join(foreign[:3]) + (", ..." if len(foreign) > 3 else "")
            raise UserError(f"--out {out}: holds files this command did not write ({shown}); expected a new or "
                            "empty folder, or one of its earlier outputs")
    return out


def replace_folder(out: str | Path, files: Mapping[str, str | bytes], ours: Collection[str]) -> list[Path]:
    """Write ``files`` (name -> text or bytes) as the folder ``out``: into a temporary folder beside it, each
    file flushed to disk, then renamed into place (an earlier run's folder is swapped out and removed). A
    reader sees the old folder or the whole new one; an error leaves the old one as it was. ``out`` is
    checked with ``check_output_folder`` first."""
    out = check_output_folder(out, ours)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    old = out.parent / f".{out.name}.old-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    tmp.mkdir()
    try:
        for name, content in files.items():
            write_atomic(tmp / name, content)
        if out.exists():
            os.rename(out, old)
            try:
                os.rename(tmp, out)
            except BaseException:
                os.rename(old, out)
                raise
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.rename(tmp, out)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return [out / name for name in files]
