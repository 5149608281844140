"""Prediction + arbitration per control tick (design 5: under 50 microseconds for 10 goals), and SAG's whole step.

Run: ``.venv/bin/python benchmarks/bench_assistance.py``. Prints median and p99 in microseconds per tick over
a moving end effector with changing human input, so no call sees the same numbers twice.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from vosa.arbitration import blend, make_alpha_function
from vosa.assistance import AssistanceConfig, AssistanceInput, make_policy
from vosa.joystick import HumanCommand
from vosa.prediction import predict

N_GOALS = 10
TICKS = 20_000
TARGET_US = 50.0


def _inputs(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    ees = rng.uniform([0.3, -0.3, 0.05], [0.8, 0.6, 0.6], size=(n, 3))
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    u[rng.random(n) < 0.3] = 0.0  # the stick released on some ticks
    return ees, u


def _time_each(fn: Callable[[int], object], n: int) -> np.ndarray:
    for i in range(min(n, 1000)):  # warm-up
        fn(i)
    out = np.empty(n)
    clock = time.perf_counter_ns
    for i in range(n):
        t0 = clock()
        fn(i)
        out[i] = clock() - t0
    return out / 1e3


def main() -> None:
    rng = np.random.default_rng(0)
    goals = rng.uniform([0.4, -0.4, 0.0], [0.9, 0.6, 0.2], size=(N_GOALS, 3))
    ees, u_hs = _inputs(rng, TICKS)
    memory = np.array([1.0, 0.0, 0.0])
    alpha = make_alpha_function("piecewise")

    def predict_and_blend(i: int) -> object:
        p = predict(goals, ees[i], memory)
        return blend(u_hs[i], p.u_r, p.confidence, alpha)

    policy = make_policy("sag", AssistanceConfig(), oracle_goals=goals, placement_intents=goals[:2])
    commands = [HumanCommand(direction=u) for u in u_hs]
    steps = [AssistanceInput(0.1 * i, ees[i], False, False, commands[i]) for i in range(TICKS)]

    def sag_step(i: int) -> object:
        return policy.step(steps[i])

    rows = [
        (f"prediction + arbitration, {N_GOALS} goals", _time_each(predict_and_blend, TICKS)),
        (f"prediction only, {N_GOALS} goals", _time_each(lambda i: predict(goals, ees[i], memory), TICKS)),
        (f"SagPolicy.step, {N_GOALS} goals (phases, diagnostics)", _time_each(sag_step, TICKS)),
    ]
    print(f"assistance per control tick, {TICKS} ticks each (microseconds)")
    print(f"{'what':<52} {'median':>8} {'p99':>8}")
    for name, us in rows:
        print(f"{name:<52} {np.median(us):8.1f} {np.percentile(us, 99):8.1f}")
    med = float(np.median(rows[0][1]))
    verdict = "meets" if med < TARGET_US else "MISSES"
    print(f"target: prediction + arbitration under {TARGET_US:.0f} us a tick: {verdict} ({med:.1f} us median)")


if __name__ == "__main__":
    main()
