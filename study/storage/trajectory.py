"""Trajectory samples and intent sets written from a background thread, so the control loop never waits on
the disk."""

from __future__ import annotations

import json
import math
import queue
import sqlite3
import threading
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy.typing as npt

from study.storage.gate import (
    connect,
    transaction,
)
from study.storage.values import plain, to_json
from vosa.intents import Intent, IntentSet

# What a perception update is logged from: a whole IntentSet, or (tests, replays) its intents or positions.
Intents = IntentSet | Sequence[Intent | npt.ArrayLike]


class _Stop:
    pass


_STOP = _Stop()


def _vec3(value: Any) -> tuple[float | None, float | None, float | None]:
    if value is None:
        return (None, None, None)
    return (float(value[0]), float(value[1]), float(value[2]))


_SAMPLE_KEYS = frozenset((
    "time", "ee_position", "u_h", "u_r", "u", "alpha", "predicted_index", "predicted_goal", "confidences", "goals",
    "phase", "mode", "gripper_closed", "homing",
))


def _flag(value: Any) -> int | None:
    return None if value is None else int(bool(value))


def _sample_row(attempt_id: int, seq: int, s: Mapping[str, Any]) -> tuple[Any, ...]:
    extra = {k: v for k, v in s.items() if k not in _SAMPLE_KEYS}
    alpha = s.get("alpha")
    pred = s.get("predicted_index")
    conf = s.get("confidences")
    goals = s.get("goals")
    phase = s.get("phase")
    mode = s.get("mode")
    return (
        attempt_id,
        seq,
        float(s["time"]),
        *_vec3(s.get("ee_position")),
        *_vec3(s.get("u_h")),
        *_vec3(s.get("u_r")),
        *_vec3(s.get("u")),
        None if alpha is None else float(alpha),
        None if pred is None or pred < 0 else int(pred),
        *_vec3(s.get("predicted_goal")),
        None if conf is None else _json_floats(conf),
        None if goals is None else to_json(goals),
        None if phase is None else str(plain(phase)),
        None if mode is None else str(plain(mode)),
        _flag(s.get("gripper_closed")),
        _flag(s.get("homing")),
        to_json(extra) if extra else None,
    )


def _json_floats(values: Any) -> str:
    """A JSON array of floats, fast: the per-tick confidences are plain finite numbers (clipped to [0, 1])."""
    seq = values.tolist() if hasattr(values, "tolist") else list(values)
    if all(isinstance(v, float) and math.isfinite(v) for v in seq):
        return json.dumps(seq, separators=(",", ":"))
    return to_json(seq)


def intents_row(attempt_id: int, seq: int, t: float, intents: Intents) -> tuple[Any, ...]:
    """An IntentSet (vosa.intents) or a sequence of Intents or of (3,) positions (metres) -> one intents row."""
    frozen, reason, count = False, None, None
    items: Sequence[Intent | npt.ArrayLike]
    if isinstance(intents, IntentSet):
        frozen, reason, count = intents.frozen, intents.reason or None, intents.count
        items = intents.intents
    else:
        items = intents
    out = []
    for it in items:
        if isinstance(it, Intent):
            out.append({
                "position": plain(it.position),
                "point_count": int(it.point_count),
                "extent": plain(it.extent),
                "top_height": float(it.top_height),
            })
        else:
            out.append({"position": plain(it)})
    return (attempt_id, seq, float(t), int(frozen), reason, count, to_json(out))


_INSERT_SAMPLE = f"INSERT INTO trajectory VALUES ({', '.join('?' * 27)})"


INSERT_INTENTS = "INSERT INTO intents VALUES (?, ?, ?, ?, ?, ?, ?)"


class TrajectoryWriter:
    """Writes one attempt's trajectory samples from a background thread with its own connection.

    ``append(sample)`` only puts the sample on a queue (a few microseconds), so the control loop never waits
    on the disk. The thread commits batches at least every ``flush_interval_s`` seconds, whenever
    ``batch_size`` samples are waiting, on ``flush()`` and on ``close()``. Sample keys (all but ``time``
    optional): time (s, world clock), ee_position (3,) m, u_h, u_r, u (3,) (u_h, u unitless stick / command
    directions; u_r the unit direction to the predicted goal), alpha, predicted_index (int; None or -1 for
    none), predicted_goal (3,) m, confidences (K,), goals (K, 3) m (the goals the confidences belong to),
    phase (str), mode ("xy" / "z"), gripper_closed, homing (bools); any other key is kept as JSON in ``extra``.
    Arrays are read by the thread later: pass values the caller will not modify (the policies' frozen
    diagnostics are). A write error is raised by the next ``append``, ``flush`` or ``close``.
    """

    def __init__(
        self,
        db_path: Path,
        attempt_id: int,
        flush_interval_s: float = 0.5,
        batch_size: int = 1000,
        on_close: Any = None,
    ) -> None:
        self.attempt_id = attempt_id
        self.flush_interval_s = flush_interval_s
        self.batch_size = batch_size
        self._queue: queue.SimpleQueue[Any] = queue.SimpleQueue()
        # The thread sleeps on this between commits instead of blocking on the queue, so an append never
        # hands the GIL to a woken thread: the control loop pays for a queue put only.
        self._wake = threading.Event()
        self._error: BaseException | None = None
        self._closed = False
        self._on_close = on_close
        self.committed = 0
        self.batches = 0
        # Made here so a bad path fails in the caller; from then on only the writer thread uses it.
        conn = connect(db_path, check_same_thread=False)
        try:
            # Continue numbering after samples already stored for this attempt (a writer reopened on it).
            row = conn.execute("SELECT max(seq) FROM trajectory WHERE attempt_id = ?", (attempt_id,)).fetchone()
            self._seq = 0 if row[0] is None else row[0] + 1
            row = conn.execute("SELECT max(seq) FROM intents WHERE attempt_id = ?", (attempt_id,)).fetchone()
            self._intent_seq = 0 if row[0] is None else row[0] + 1
        except BaseException:
            conn.close()
            raise
        self._thread = threading.Thread(target=self._run, args=(conn,), name=f"trajectory-{attempt_id}", daemon=True)
        self._thread.start()

    def __enter__(self) -> TrajectoryWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _check(self) -> None:
        if self._error is not None:
            raise RuntimeError(
                f"trajectory writer for attempt {self.attempt_id} failed: {self._error}"
            ) from self._error
        if self._closed:
            raise RuntimeError(f"trajectory writer for attempt {self.attempt_id} is closed")

    def append(self, sample: Mapping[str, Any]) -> None:
        """Queue one sample (a mapping with at least ``time``); returns at once."""
        if self._error is not None or self._closed:
            self._check()
        if "time" not in sample:
            raise KeyError("a trajectory sample needs 'time' (seconds, world clock)")
        self._queue.put(("s", sample))
        if self._queue.qsize() >= self.batch_size:
            self._wake.set()

    def append_intents(self, time_s: float, intents: Intents) -> None:
        """Queue the intent set (an IntentSet, Intents or positions) that holds from ``time_s`` on."""
        self._check()
        self._queue.put(("i", (time_s, intents)))

    def flush(self, timeout: float | None = 10.0) -> None:
        """Block until every sample appended so far is committed (or raise the writer's error)."""
        self._check()
        done = threading.Event()
        self._queue.put(done)
        self._wake.set()
        if not done.wait(timeout):
            raise TimeoutError(f"trajectory writer for attempt {self.attempt_id} did not flush in {timeout} s")
        if self._error is not None:
            self._check()

    def close(self) -> None:
        """Commit what is queued, stop the thread and close its connection. Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._queue.put(_STOP)
        self._wake.set()
        self._thread.join()
        if self._on_close is not None:
            self._on_close(self)
        if self._error is not None:
            raise RuntimeError(
                f"trajectory writer for attempt {self.attempt_id} failed: {self._error}"
            ) from self._error

    def _run(self, conn: sqlite3.Connection) -> None:
        samples: list[tuple[Any, ...]] = []
        intents: list[tuple[Any, ...]] = []
        last = time.monotonic()

        def commit() -> None:
            nonlocal last
            last = time.monotonic()
            if not samples and not intents:
                return
            with transaction(conn):
                conn.executemany(_INSERT_SAMPLE, samples)
                conn.executemany(INSERT_INTENTS, intents)
            self.committed += len(samples)
            self.batches += 1
            samples.clear()
            intents.clear()

        waiting: list[threading.Event] = []
        try:
            while True:
                self._wake.wait(max(0.0, self.flush_interval_s - (time.monotonic() - last)))
                self._wake.clear()
                stop = False
                waiting.clear()
                while len(samples) < self.batch_size:
                    try:
                        item = self._queue.get_nowait()
                    except queue.Empty:
                        break
                    if item is _STOP:
                        stop = True
                    elif isinstance(item, threading.Event):
                        waiting.append(item)
                    elif item[0] == "s":
                        samples.append(_sample_row(self.attempt_id, self._seq, item[1]))
                        self._seq += 1
                    else:
                        intents.append(intents_row(self.attempt_id, self._intent_seq, *item[1]))
                        self._intent_seq += 1
                full = len(samples) >= self.batch_size
                if full:
                    self._wake.set()  # more may be queued: drain on without sleeping
                if stop or waiting or full or time.monotonic() - last >= self.flush_interval_s:
                    commit()
                for event in waiting:
                    event.set()
                if stop:
                    return
        except BaseException as exc:
            self._error = exc
            # Release whoever waits on a flush; later items are dropped, the error is raised to the caller.
            for event in waiting:
                event.set()
            while True:
                try:
                    item = self._queue.get_nowait()
                except queue.Empty:
                    break
                if isinstance(item, threading.Event):
                    item.set()
        finally:
            conn.close()
