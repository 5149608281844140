"""The task judge decides success and failure from object states alone: no simulator in these tests."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from study.scenes import load_scene, scene_path
from study.worlds.base import TaskState
from study.worlds.task_judge import (
    PLACED_TOLERANCE_M,
    TIP_LIMIT_DEG,
    ObjectState,
    TaskJudge,
    tilt_from_quaternion,
)

UPRIGHT = np.array([0.0, 0.0, 0.0, 1.0])


def _tilted(deg: float) -> np.ndarray:
    half = math.radians(deg) / 2.0
    return np.array([math.sin(half), 0.0, 0.0, math.cos(half)])  # about x


def _state(name: str, position, *, tilt: float = 0.0, held: bool = False, present: bool = True) -> ObjectState:
    return ObjectState(name, "can", np.asarray(position, dtype=float), _tilted(tilt), tilt, present, held)


def _on(scene, placement: str, name: str, dz: float = 0.0, dxy=(0.0, 0.0)) -> list[float]:
    pl = scene.placement(placement)
    z = scene.placement_surface(pl) + scene.object(name).height / 2.0 + dz
    return [pl.position[0] + dxy[0], pl.position[1] + dxy[1], z]


@pytest.fixture(scope="module")
def pick():
    return load_scene(scene_path("pick_and_place"))


def _judge(scene, states, starts=None, t=1.0, limit=100.0):
    starts = starts or {n: s.position for n, s in states.items()}
    return TaskJudge(scene).judge(states, starts, t, limit)


def test_world_judge_needs_no_simulator():
    code = "import sys, study.worlds.task_judge; print('pybullet' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_world_judge_each_object_on_its_own_pedestal(pick):
    can_start, drink_start = [0.627, 0.314, 0.05], [0.606, 0.488, 0.05]
    running = {"soup_can": _state("soup_can", can_start), "sports_drink": _state("sports_drink", drink_start)}
    assert _judge(pick, running).state is TaskState.RUNNING
    done = {
        "soup_can": _state("soup_can", _on(pick, "pedestal_right", "soup_can")),
        "sports_drink": _state("sports_drink", _on(pick, "pedestal_front", "sports_drink", dxy=(0.03, -0.03))),
    }
    assert _judge(pick, done).state is TaskState.SUCCESS
    # Both on the same pedestal is not success; nor one still held, tilted past 20 degrees or hovering.
    same = dict(done, sports_drink=_state("sports_drink", _on(pick, "pedestal_right", "sports_drink", dxy=(0.02, 0))))
    assert _judge(pick, same).state is TaskState.RUNNING
    held = dict(done, soup_can=_state("soup_can", _on(pick, "pedestal_right", "soup_can"), held=True))
    assert _judge(pick, held).state is TaskState.RUNNING
    leaning = dict(done, soup_can=_state("soup_can", _on(pick, "pedestal_right", "soup_can"), tilt=25.0))
    assert _judge(pick, leaning).state is TaskState.RUNNING
    hovering = dict(done, soup_can=_state("soup_can", _on(pick, "pedestal_right", "soup_can",
                                                          dz=PLACED_TOLERANCE_M + 0.005)))
    assert _judge(pick, hovering).state is TaskState.RUNNING
    off = dict(done, soup_can=_state("soup_can", _on(pick, "pedestal_right", "soup_can", dxy=(0.06, 0.0))))
    assert _judge(pick, off).state is TaskState.RUNNING


def test_world_judge_failures_tipped_out_of_workspace_and_time(pick):
    base = {"soup_can": _state("soup_can", [0.627, 0.314, 0.05]),
            "sports_drink": _state("sports_drink", [0.606, 0.488, 0.05])}
    tipped = dict(base, sports_drink=_state("sports_drink", [0.606, 0.488, 0.035], tilt=TIP_LIMIT_DEG + 1))
    st = _judge(pick, tipped)
    assert st.state is TaskState.FAILURE and st.reason == "tipped: sports_drink 46 deg"
    # A held object turned past 45 degrees has not tipped over.
    carried = dict(base, sports_drink=_state("sports_drink", [0.6, 0.4, 0.2], tilt=60.0, held=True))
    assert _judge(pick, carried).state is TaskState.RUNNING
    gone = dict(base, soup_can=_state("soup_can", [0.44, 0.9, 0.05]))
    st = _judge(pick, gone)
    assert st.state is TaskState.FAILURE and st.reason == "out of workspace: soup_can at (0.44, 0.90, 0.05) m"
    assert _judge(pick, base, t=99.0).state is TaskState.RUNNING
    st = _judge(pick, base, t=100.0)
    assert st.state is TaskState.FAILURE and st.reason == "time limit 100 s reached"
    # An absent object (the roommate has not brought it) is neither out of the workspace nor tipped.
    absent = dict(base, soup_can=_state("soup_can", [np.nan] * 3, present=False))
    assert _judge(pick, absent).state is TaskState.RUNNING


def test_world_judge_grasp_and_lift():
    dg = load_scene(scene_path("deceptive_grasping"))
    start = np.array([0.72, 0.37, 0.05])
    others = {"decoy_bottle": _state("decoy_bottle", [0.613, 0.258, 0.116]),
              "decoy_box": _state("decoy_box", [0.613, 0.482, 0.071])}
    starts = {"target_can": start, **{n: s.position for n, s in others.items()}}
    lifted = {**others, "target_can": _state("target_can", start + np.array([0, 0, 0.051]), held=True)}
    assert _judge(dg, lifted, starts).state is TaskState.SUCCESS
    short = {**others, "target_can": _state("target_can", start + np.array([0, 0, 0.049]), held=True)}
    assert _judge(dg, short, starts).state is TaskState.RUNNING
    dropped = {**others, "target_can": _state("target_can", start + np.array([0, 0, 0.08]))}
    assert _judge(dg, dropped, starts).state is TaskState.RUNNING


def test_world_tilt_from_quaternion():
    assert tilt_from_quaternion(UPRIGHT) == pytest.approx(0.0)
    assert tilt_from_quaternion(_tilted(30.0)) == pytest.approx(30.0)
    assert tilt_from_quaternion(_tilted(120.0)) == pytest.approx(120.0)
    # A turn about z alone keeps it upright.
    assert tilt_from_quaternion([0.0, 0.0, math.sin(0.6), math.cos(0.6)]) == pytest.approx(0.0, abs=1e-6)


def _read_only(state: ObjectState) -> ObjectState:
    for array in (state.position, state.orientation):
        array.flags.writeable = False
    return state


def test_world_judge_keeps_a_verdict_only_for_the_very_state_it_was_given_and_only_if_it_cannot_change(pick):
    judge = TaskJudge(pick)
    drink = _read_only(_state("sports_drink", _on(pick, "pedestal_front", "sports_drink")))
    # A writable state changed in place between two ticks (as a test may): judged anew, not remembered.
    can = _state("soup_can", _on(pick, "pedestal_right", "soup_can"))
    states = {"soup_can": can, "sports_drink": drink}
    assert judge.judge(states, {}, 1.0, 300.0).state is TaskState.SUCCESS
    can.position[2] += 0.1
    assert judge.judge(states, {}, 1.1, 300.0).state is TaskState.RUNNING
    can.position[0] = 5.0
    assert judge.judge(states, {}, 1.2, 300.0).reason.startswith("out of workspace: soup_can")
    # A read-only state is remembered while it is that object; another one with new values is judged anew.
    resting = _read_only(_state("soup_can", _on(pick, "pedestal_right", "soup_can")))
    states = {"soup_can": resting, "sports_drink": drink}
    assert judge.judge(states, {}, 1.3, 300.0).state is TaskState.SUCCESS
    assert judge.judge(states, {}, 1.4, 300.0).state is TaskState.SUCCESS
    tipped = _read_only(_state("soup_can", _on(pick, "pedestal_right", "soup_can"), tilt=TIP_LIMIT_DEG + 5))
    assert judge.judge({"soup_can": tipped, "sports_drink": drink}, {}, 1.5, 300.0).reason.startswith("tipped")
    # The time limit still decides on a tick whose states were all seen before.
    running = {"soup_can": _read_only(_state("soup_can", [0.627, 0.314, 0.05])), "sports_drink": drink}
    assert judge.judge(running, {}, 2.0, 300.0).state is TaskState.RUNNING
    assert judge.judge(running, {}, 300.0, 300.0).reason == "time limit 300 s reached"
