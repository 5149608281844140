"""A backend that runs each call in this process at once: the calibration's logic without worker start-up."""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Future
from typing import Any

from study.pilot import ParticipantJob
from study.sweeps.backends import Backend


class InlineBackend(Backend):
    description = "in this process"

    def __init__(self) -> None:
        self.calls = 0

    def submit(self, job: ParticipantJob) -> Future[Any]:
        raise NotImplementedError("a calibration submits simulations through call()")

    def call(self, fn: Callable[..., Any], *args: Any) -> Future[Any]:
        self.calls += 1
        future: Future[Any] = Future()
        future.set_result(fn(*args))
        return future

    def capacity(self) -> int:
        return 1

    def close(self) -> None:
        pass
