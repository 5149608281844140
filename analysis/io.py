"""Writing output files so that none is ever left half-written: a temporary file, then a rename. (Whole output
folders: ``study.outputs``.)"""

from __future__ import annotations

import os
import uuid
from pathlib import Path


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
