"""Design 1.6: the phase machine through whole tasks."""

from __future__ import annotations

import numpy as np
import pytest

from vosa.phases import Phase, PhaseConfig, PhaseObservation, PhaseState, initial_state, placement_goals, transition

HOME = (0.35, 0.0, 0.45)
PEDESTALS = ((0.57, 0.072, 0.107), (0.816, -0.312, 0.09))


class Driver:
    """Feeds observations one tick at a time and keeps the phases seen."""

    def __init__(self, config: PhaseConfig) -> None:
        self.config = config
        self.state: PhaseState = initial_state(config)
        self.homes = 0

    def tick(
        self,
        ee: tuple[float, float, float],
        closed: bool = False,
        homing: bool = False,
        active: bool = False,
        y: bool = False,
    ) -> Phase:
        self.state = transition(self.state, PhaseObservation(ee, closed, homing, active, y), self.config)
        self.homes += self.state.request_home
        return self.state.phase

    def home(self) -> Phase:
        """The world's homing motion: two ticks moving, then at the sensing pose."""
        self.tick((0.5, 0.0, 0.3), homing=True)
        self.tick((0.4, 0.0, 0.4), homing=True)
        return self.tick(HOME)


def test_whole_pick_and_place_uses_up_both_placement_intents() -> None:
    d = Driver(PhaseConfig(placement_intents=PEDESTALS))
    assert d.tick(HOME) is Phase.OBJECT_SENSING
    assert d.state.sensing_position == HOME
    assert d.tick((0.36, 0.0, 0.45), active=True) is Phase.OBJECT_SENSING  # 1 cm: still sensing
    assert d.tick((0.50, 0.2, 0.2), active=True) is Phase.GRASPING
    assert d.tick((0.627, 0.314, 0.05)) is Phase.GRASPING
    assert d.tick((0.627, 0.314, 0.05), closed=True) is Phase.PLACING
    assert d.state.changed and d.state.gripper_changed and d.state.grasps == 1
    goals, idx = placement_goals(d.state, d.config)
    assert idx == (0, 1)
    np.testing.assert_allclose(goals, PEDESTALS)
    d.tick((0.6, 0.1, 0.2), closed=True)
    # Released 3 cm beside the first pedestal and 10 cm above it: used up (measured horizontally).
    assert d.tick((0.59, 0.094, 0.21), closed=False) is Phase.ACTIVE_SENSING
    assert d.state.request_home and d.homes == 1
    assert d.state.placement_used == (True, False)
    assert d.tick((0.59, 0.094, 0.21)) is Phase.ACTIVE_SENSING and not d.state.request_home
    assert d.home() is Phase.OBJECT_SENSING
    goals, idx = placement_goals(d.state, d.config)
    assert idx == (1,)
    np.testing.assert_allclose(goals, [PEDESTALS[1]])
    d.tick((0.5, 0.45, 0.2), active=True)
    assert d.state.phase is Phase.GRASPING
    assert d.tick((0.606, 0.488, 0.05), closed=True) is Phase.PLACING
    assert d.tick((0.80, -0.29, 0.2), closed=False) is Phase.ACTIVE_SENSING
    assert d.state.placement_used == (True, True)
    assert placement_goals(d.state, d.config)[0].shape == (0, 3)
    assert d.home() is Phase.OBJECT_SENSING
    assert d.homes == 2 and len(d.state.release_positions) == 2


def test_a_release_far_from_every_intent_uses_none() -> None:
    d = Driver(PhaseConfig(placement_intents=PEDESTALS))
    d.tick(HOME)
    d.tick((0.6, 0.3, 0.05), closed=True)
    d.tick((0.7, 0.0, 0.1))
    assert d.state.placement_used == (False, False)
    strict = Driver(PhaseConfig(placement_intents=PEDESTALS, release_distance_3d=True))
    strict.tick(HOME)
    strict.tick((0.6, 0.3, 0.05), closed=True)
    strict.tick((0.57, 0.072, 0.2))  # right above, 9 cm up: not within 5 cm in 3-D
    assert strict.state.placement_used == (False, False)


def test_grasp_height_rule_sets_the_placement_goals_height() -> None:
    d = Driver(PhaseConfig(placement_intents=PEDESTALS, grasp_placement_lift_m=0.08))
    d.tick(HOME)
    d.tick((0.627, 0.314, 0.05), closed=True)
    assert d.state.placement_height == pytest.approx(0.13)
    goals, _ = placement_goals(d.state, d.config)
    np.testing.assert_allclose(goals[:, 2], [0.13, 0.13])
    np.testing.assert_allclose(goals[:, :2], np.array(PEDESTALS)[:, :2])
    d.tick((0.57, 0.072, 0.13))  # at the lifted goal, 3-D distance 0
    assert d.state.placement_used == (True, False) and d.state.placement_height is None


def test_deceptive_grasping_ends_at_the_grasp() -> None:
    d = Driver(PhaseConfig(has_placing=False))
    d.tick(HOME)
    d.tick((0.5, 0.3, 0.2), active=True)
    assert d.tick((0.7, 0.37, 0.08), closed=True) is Phase.DONE
    assert d.tick((0.7, 0.37, 0.13), closed=True, active=True) is Phase.DONE  # the human lifts
    assert d.homes == 0
    # A missed grasp: the gripper opens again and the task goes on.
    assert d.tick((0.7, 0.37, 0.13), closed=False) is Phase.GRASPING


def test_teleop_without_auto_return_waits_for_y() -> None:
    d = Driver(PhaseConfig(placement_intents=PEDESTALS, auto_return=False))
    d.tick(HOME)
    d.tick((0.627, 0.314, 0.05), closed=True)
    assert d.tick((0.57, 0.07, 0.2)) is Phase.ACTIVE_SENSING and d.homes == 0
    d.tick((0.57, 0.07, 0.2), y=True)
    assert d.homes == 1 and d.state.request_home
    assert d.home() is Phase.OBJECT_SENSING


def test_without_a_return_the_next_stick_input_goes_for_the_next_object() -> None:
    d = Driver(PhaseConfig(placement_intents=PEDESTALS, auto_return=False))
    d.tick(HOME)
    d.tick((0.627, 0.314, 0.05), closed=True)
    d.tick((0.57, 0.07, 0.2))
    assert d.tick((0.57, 0.07, 0.22), active=True) is Phase.GRASPING


def test_y_only_with_the_gripper_open() -> None:
    d = Driver(PhaseConfig(placement_intents=PEDESTALS))
    d.tick(HOME)
    d.tick((0.6, 0.3, 0.05), closed=True)
    assert d.tick((0.6, 0.3, 0.1), closed=True, y=True) is Phase.PLACING and d.homes == 0
    d2 = Driver(PhaseConfig())
    d2.tick(HOME)
    d2.tick((0.5, 0.2, 0.2), active=True)
    assert d2.tick((0.5, 0.2, 0.2), y=True) is Phase.ACTIVE_SENSING and d2.homes == 1


def test_a_world_that_homes_within_one_tick_is_followed() -> None:
    d = Driver(PhaseConfig(placement_intents=PEDESTALS))
    d.tick(HOME)
    d.tick((0.6, 0.3, 0.05), closed=True)
    d.tick((0.57, 0.07, 0.2))
    assert d.tick(HOME) is Phase.OBJECT_SENSING  # homing never reported, but the arm is back


def test_an_unrequested_homing_motion_is_followed_and_sets_the_sensing_pose() -> None:
    d = Driver(PhaseConfig())
    d.tick(HOME)
    d.tick((0.5, 0.2, 0.2), active=True)
    assert d.tick((0.45, 0.1, 0.3), homing=True) is Phase.ACTIVE_SENSING and d.homes == 0
    assert d.tick((0.3, 0.0, 0.5)) is Phase.OBJECT_SENSING
    assert d.state.sensing_position == (0.3, 0.0, 0.5)


def test_first_tick_with_the_gripper_closed_is_not_a_grasp() -> None:
    d = Driver(PhaseConfig(placement_intents=PEDESTALS))
    assert d.tick(HOME, closed=True) is Phase.OBJECT_SENSING and d.state.grasps == 0
