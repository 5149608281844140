"""Pieces shared by the hardware backends (Kinova Gen3, RealSense D435i) and ``vosa-study check``.

- ``import_optional``: import a vendor module only when its backend is chosen, with a one-line install hint.
- Kortex poses: Kinova reports a pose as x, y, z (metres) and theta_x, theta_y, theta_z (degrees), Euler angles
  about the *fixed* base axes x, then y, then z (R = Rz(theta_z) Ry(theta_y) Rx(theta_x)); ``kortex_pose_matrix``
  and ``matrix_kortex_pose`` convert to and from 4x4 transforms.
- The hand-eye transform ``flange_T_camera`` (camera optical frame, OpenCV axes, in the arm's interface/flange
  frame): ``AUTHORS_FLANGE_T_CAMERA`` is the authors' mount, the documented example.
- ``Watchdog``: stops the arm when the control loop stops ticking.
- Experimenter keys: ``TaskKeys`` (the protocol), ``TerminalTaskKeys`` (non-blocking single keys on a TTY).
"""

from __future__ import annotations

import importlib
import logging
import os
import select
import sys
import threading
import time
from collections.abc import Callable
from types import ModuleType
from typing import Any, Protocol, TextIO

import numpy as np
from scipy.spatial.transform import Rotation

from study.errors import UserError

log = logging.getLogger(__name__)

Clock = Callable[[], float]
Sleep = Callable[[float], None]

# The authors' D435i mount on the Gen3 (their public code): camera axes flipped in x and y about the flange's
# z axis, the optical centre offset by (38.0, 56.39, 31.95) mm. Measure your own mount; see docs/hardware.md.
AUTHORS_FLANGE_T_CAMERA = np.array(
    [
        [-1.0, 0.0, 0.0, 0.038],
        [0.0, -1.0, 0.0, 0.05639],
        [0.0, 0.0, 1.0, 0.03195],
        [0.0, 0.0, 0.0, 1.0],
    ]
)


def import_optional(module: str, hint: str) -> ModuleType:
    """Import ``module`` (e.g. ``"kortex_api"``), or raise a one-line ``UserError`` that says how to install it.

    Any failure while importing counts as missing: vendor wheels break at import time for reasons the user
    fixes the same way (e.g. ``kortex_api`` with a protobuf it was not built for).
    """
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise UserError(f"{module} is not installed: {hint}") from exc
    except Exception as exc:  # any import-time failure of a vendor wheel is reported the same way
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise UserError(f"{module} failed to import ({type(exc).__name__}: {first}): {hint}") from exc


def kortex_pose_matrix(x: float, y: float, z: float, theta_x: float, theta_y: float, theta_z: float) -> np.ndarray:
    """The 4x4 transform of a Kortex pose: position in metres, Euler angles in degrees (fixed axes x, y, z)."""
    t = np.eye(4)
    t[:3, :3] = Rotation.from_euler("xyz", [theta_x, theta_y, theta_z], degrees=True).as_matrix()
    t[:3, 3] = (x, y, z)
    return t


def matrix_kortex_pose(t: np.ndarray) -> tuple[float, float, float, float, float, float]:
    """Inverse of ``kortex_pose_matrix``: (x, y, z) metres and (theta_x, theta_y, theta_z) degrees."""
    angles = Rotation.from_matrix(np.asarray(t)[:3, :3]).as_euler("xyz", degrees=True)
    return (float(t[0, 3]), float(t[1, 3]), float(t[2, 3]), float(angles[0]), float(angles[1]), float(angles[2]))


def parse_transform(text: str, where: str) -> np.ndarray:
    """A 4x4 rigid transform from 16 numbers (row-major) or 6 numbers ``x,y,z,rx,ry,rz`` (metres, degrees, fixed
    axes x-y-z as Kortex writes them), separated by commas or spaces. ``where`` names the option in errors."""
    parts = text.replace(",", " ").split()
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise UserError(f"{where}: expected 6 numbers (x y z rx ry rz) or 16 (a 4x4 matrix), got {text!r}") from None
    if len(values) == 6:
        return kortex_pose_matrix(*values)
    if len(values) == 16:
        t = np.array(values).reshape(4, 4)
        r = t[:3, :3]
        rigid = np.allclose(r @ r.T, np.eye(3), atol=1e-4) and np.linalg.det(r) > 0
        if not rigid or not np.allclose(t[3], [0, 0, 0, 1]):
            raise UserError(f"{where}: the 4x4 matrix is not a rigid transform (rotation must be orthonormal, det +1)")
        return t
    raise UserError(f"{where}: expected 6 numbers (x y z rx ry rz) or 16 (a 4x4 matrix), got {len(values)}")


class Watchdog:
    """Calls ``on_stall`` once when the control loop has not ticked for ``timeout_s`` seconds while armed.

    ``kick()`` each tick that commands motion (arms it), ``disarm()`` once the arm is stopped. A background thread
    polls ``check()`` every ``poll_s`` seconds of real time; tests may call ``check()`` directly with an
    injected clock. ``trips`` counts the times it fired.
    """

    def __init__(self, timeout_s: float, on_stall: Callable[[float], None], clock: Clock = time.monotonic,
                 poll_s: float | None = None) -> None:
        if timeout_s <= 0:
            raise ValueError("watchdog timeout must be positive")
        self.timeout_s = float(timeout_s)
        self._on_stall = on_stall
        self._clock = clock
        self._poll_s = poll_s if poll_s is not None else min(0.05, self.timeout_s / 4.0)
        self._lock = threading.Lock()
        self._last_kick: float | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.trips = 0

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="kinova-watchdog", daemon=True)
            self._thread.start()

    def kick(self) -> None:
        with self._lock:
            self._last_kick = self._clock()

    def disarm(self) -> None:
        with self._lock:
            self._last_kick = None

    def check(self) -> bool:
        """Fire if armed and stalled; True when it fired now."""
        with self._lock:
            if self._last_kick is None:
                return False
            stalled = self._clock() - self._last_kick
            if stalled <= self.timeout_s:
                return False
            self._last_kick = None
        try:
            self._on_stall(stalled)
        finally:
            # Counted once the stop was attempted, so a reader of ``trips`` sees its effect.
            self.trips += 1
        return True

    def _run(self) -> None:
        while not self._stop.wait(self._poll_s):
            try:
                self.check()
            except Exception:  # the watchdog thread must outlive one failed stop attempt
                log.exception("watchdog: stopping the arm failed")

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)
        self._thread = None


class TaskKeys(Protocol):
    """The experimenter's keys during an attempt on hardware: ``poll()`` returns one pressed key or None, never
    blocks. ``KinovaWorld.status`` reads ``s`` (success confirmed) and ``f`` (failure)."""

    def poll(self) -> str | None: ...


class TerminalTaskKeys:
    """Single keys from the controlling terminal, without Enter and without blocking (POSIX TTY only).

    The terminal is put in cbreak mode while open and restored on ``close`` (also on error paths via the world's
    ``close``). On a non-TTY standard input (a pipe) it reads lines instead: the first character of each line.
    ``hint`` is printed once to standard error when it opens, so the experimenter knows the keys.
    """

    def __init__(self, stream: TextIO | None = None,
                 hint: str | None = "experimenter: press s when the task is done, f to mark a failure") -> None:
        self._stream = stream if stream is not None else sys.stdin
        if hint:
            print(hint, file=sys.stderr, flush=True)
        self._saved: list[Any] | None = None
        fd: int | None
        try:
            fd = self._stream.fileno()
        except (AttributeError, OSError, ValueError):  # io.UnsupportedOperation is an OSError and a ValueError
            fd = None
        self._fd = fd
        self._tty = fd is not None and os.isatty(fd)
        if fd is not None and self._tty:
            import termios
            import tty

            self._saved = termios.tcgetattr(fd)
            tty.setcbreak(fd)

    def poll(self) -> str | None:
        if self._fd is None:
            return None
        ready, _, _ = select.select([self._fd], [], [], 0.0)
        if not ready:
            return None
        if self._tty:
            data = os.read(self._fd, 1)
            return data.decode(errors="replace") if data else None
        line = self._stream.readline()
        return line[:1] if line else None

    def close(self) -> None:
        if self._tty and self._saved is not None and self._fd is not None:
            import termios

            termios.tcsetattr(self._fd, termios.TCSADRAIN, self._saved)
            self._saved = None
