"""Shared helpers for the operator tests: run one attempt of a kinematic-double scene through the real trial loop."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytest

from study.simulated import AttemptExperience, OperatorParams, SimulatedOperator, SubGoal, draw_params, stable_seed
from study.trial import AttemptResult, run_attempt
from study.worlds.kinematic import HALF_WIDTH_M, KinematicScene, KinematicWorld
from vosa.assistance import make_policy
from vosa.joystick import JoystickState


@dataclass
class Run:
    result: AttemptResult
    experience: AttemptExperience
    states: list[JoystickState] = field(default_factory=list)
    world: KinematicWorld | None = None


class RecordingOperator(SimulatedOperator):
    """The operator, keeping every state it produced (to compare two runs)."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self.states: list[JoystickState] = []

    def read(self, now: float | None = None) -> JoystickState:
        state = super().read(now)
        self.states.append(state)
        return state


def run_double(scene: KinematicScene, treatment: str, code: str = "P01", pilot_seed: int = 1,
               oracle: np.ndarray | None = None, time_limit_s: float = 240.0, key: str = "attempt",
               params: OperatorParams | None = None) -> Run:
    """One attempt of ``scene`` in the kinematic double under ``treatment`` (the real policy and trial loop), by
    participant ``code`` of ``pilot_seed`` (``params``: that participant's seed with these parameters)."""
    world = KinematicWorld()
    params = draw_params(pilot_seed, code) if params is None else params
    operator = RecordingOperator(params, stable_seed(pilot_seed, code), world.gripper)
    operator.begin_attempt(scene.plan, key)
    policy = make_policy(
        treatment,
        oracle_goals=scene.oracle_goals if oracle is None else oracle,
        placement_intents=scene.placement_intents,
        has_placing=scene.has_placing,
    )
    with operator:
        result = run_attempt(world, operator, policy, scene, control_rate_hz=10.0, perception_rate_hz=2.0,
                             time_limit_s=time_limit_s, on_sample=lambda row: None, on_intents=lambda t, s: None)
    return Run(result, operator.experience(), operator.states, world)


def goal(name: str, place_at: np.ndarray | None = None, half_height_m: float = 0.05) -> SubGoal:
    """A sub-goal for one of the double's objects (all HALF_WIDTH_M wide either side of the centre)."""
    return SubGoal(name, place_at, half_width_m=HALF_WIDTH_M, half_height_m=half_height_m)


@pytest.fixture
def pick_and_place() -> KinematicScene:
    return KinematicScene(
        objects={"can": np.array([0.63, 0.31, 0.05]), "drink": np.array([0.61, 0.49, 0.06])},
        plan=[goal("can", np.array([0.57, 0.07, 0.10])), goal("drink", np.array([0.82, -0.31, 0.09]), 0.06)],
    )


@pytest.fixture
def grasp_behind_decoys() -> KinematicScene:
    """The target between and behind two decoys; SAG will be told only the decoys (incomplete oracle)."""
    return KinematicScene(
        objects={
            "decoy_a": np.array([0.55, 0.25, 0.06]),
            "decoy_b": np.array([0.55, 0.47, 0.06]),
            "target": np.array([0.66, 0.36, 0.06]),
        },
        plan=[goal("target", half_height_m=0.06)],
    )
