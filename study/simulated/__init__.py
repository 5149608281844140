"""The simulated participant's operator model, one module a question (docs/simulated-participants.md).

| to find or change | open |
|---|---|
| who the participants are: the population, a participant's parameters, the seeds | ``population.py`` |
| the task as it was told: the sub-goals of a scene | ``plan.py`` |
| what it sees: the delayed view, the arm's velocity as it judges it | ``view.py`` |
| its hand on the controller: stick, triggers, buttons, the stick's angular error | ``stick.py`` |
| when it lets the robot drive, probes, fights a robot that pulls elsewhere | ``trust.py`` |
| the stages of a sub-goal and how it moves between them | ``stages.py`` |
| the level grasp from the front (line up, reach in, close) | ``grasp.py`` |
| lift, carry, place, release, the robot's return | ``carry.py`` |
| what it does when something goes wrong (collisions, failed grasps, slips, ...) | ``recovery.py`` |
| what the attempt felt like (the questionnaire's input) | ``experience.py`` |
| the operator that composes them (an ``InputDevice``) | ``operator.py`` |
"""

from study.simulated.experience import AttemptExperience
from study.simulated.operator import SimulatedOperator
from study.simulated.plan import ObjectTruth, SubGoal, object_positions, plan_from_scene
from study.simulated.population import (
    LET_GO_CONCENTRATION,
    LET_GO_MEAN,
    PARAMETER_DISTRIBUTIONS,
    OperatorParams,
    Population,
    draw_params,
    practice_factor,
    stable_seed,
)

__all__ = [
    "LET_GO_CONCENTRATION",
    "LET_GO_MEAN",
    "PARAMETER_DISTRIBUTIONS",
    "AttemptExperience",
    "ObjectTruth",
    "OperatorParams",
    "Population",
    "SimulatedOperator",
    "SubGoal",
    "draw_params",
    "object_positions",
    "plan_from_scene",
    "practice_factor",
    "stable_seed",
]
