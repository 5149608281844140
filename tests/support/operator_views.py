"""Driving a ``SimulatedOperator`` by hand in unit tests: an operator with one sub-goal (grasp "can") and the
snapshots it sees, tick by tick, without a world."""

from __future__ import annotations

import numpy as np

from study.simulated import OperatorParams, SimulatedOperator, SubGoal
from study.simulated.view import Snapshot
from study.worlds.gripper import GEN3_GRIPPER


def can_operator(params: OperatorParams) -> SimulatedOperator:
    """An operator of ``params`` (seed 1) at the start of an attempt whose one sub-goal is to grasp "can"."""
    op = SimulatedOperator(params, 1, GEN3_GRIPPER)
    op.begin_attempt([SubGoal("can", None)], "k")
    return op


def see(op: SimulatedOperator, t: float, ee: np.ndarray, objects: dict[str, np.ndarray]) -> Snapshot:
    """At ``t`` (s) it sees the tool at ``ee`` (m, base frame), the gripper open, and ``objects``; its own last
    push is the snapshot's command."""
    op.clock.now = t
    snap = Snapshot(t, ee.copy(), False, False, objects, op.stick.last_command.copy())
    op.view.add(snap)
    return snap
