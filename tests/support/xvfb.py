"""A virtual X display (Xvfb) with its framebuffer in a file, for the tests and benchmarks that need a real
window and read back what it shows."""

from __future__ import annotations

import os
import select
import shutil
import subprocess
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def virtual_display(width: int, height: int, wait_s: float = 10.0) -> Iterator[tuple[str, Path]]:
    """Run ``Xvfb`` with one ``width`` x ``height`` 24-bit screen; yields (its DISPLAY name, the XWD file of
    its framebuffer, for ``tests.screen.frames.read_xwd``). The server is stopped and the file removed after.

    Xvfb picks a free display number itself (``-displayfd``) and says which once it accepts clients, so two
    test workers starting one at the same moment never race for a number."""
    fbdir = Path(tempfile.mkdtemp(prefix="xvfb_"))
    ready_r, ready_w = os.pipe()
    command = ["Xvfb", "-displayfd", str(ready_w), "-screen", "0", f"{width}x{height}x24", "-fbdir", str(fbdir),
               "-nolisten", "tcp"]  # fmt: skip
    xvfb = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, pass_fds=(ready_w,))
    os.close(ready_w)
    try:
        number = b""
        deadline = time.monotonic() + wait_s
        while not number.endswith(b"\n") and time.monotonic() < deadline:
            if select.select([ready_r], [], [], 0.1)[0]:
                chunk = os.read(ready_r, 16)
                if not chunk:
                    break
                number += chunk
        if not number.strip():
            raise RuntimeError(f"Xvfb did not start within {wait_s:g} s")
        while not (fbdir / "Xvfb_screen0").exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        yield f":{int(number)}", fbdir / "Xvfb_screen0"
    finally:
        os.close(ready_r)
        xvfb.terminate()
        xvfb.wait()
        shutil.rmtree(fbdir, ignore_errors=True)
