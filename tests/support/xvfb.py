"""A virtual X display (Xvfb) with its framebuffer in a file, for the tests and benchmarks that need a real
window and read back what it shows."""

from __future__ import annotations

import shutil
import subprocess
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def free_display_number(first: int = 90, last: int = 200) -> int:
    """An X display number no server holds (neither its socket nor its lock file exists)."""
    for n in range(first, last):
        if not Path(f"/tmp/.X11-unix/X{n}").exists() and not Path(f"/tmp/.X{n}-lock").exists():
            return n
    raise RuntimeError(f"no free X display number in {first}-{last - 1}")


@contextmanager
def virtual_display(width: int, height: int, wait_s: float = 5.0) -> Iterator[tuple[str, Path]]:
    """Run ``Xvfb`` with one ``width`` x ``height`` 24-bit screen; yields (its DISPLAY name, the XWD file of
    its framebuffer, for ``tests.screen.frames.read_xwd``). The server is stopped and the file removed after."""
    fbdir = Path(tempfile.mkdtemp(prefix="xvfb_"))
    number = free_display_number()
    command = ["Xvfb", f":{number}", "-screen", "0", f"{width}x{height}x24", "-fbdir", str(fbdir),
               "-nolisten", "tcp"]
    xvfb = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + wait_s
        while not (fbdir / "Xvfb_screen0").exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        yield f":{number}", fbdir / "Xvfb_screen0"
    finally:
        xvfb.terminate()
        xvfb.wait()
        shutil.rmtree(fbdir, ignore_errors=True)
