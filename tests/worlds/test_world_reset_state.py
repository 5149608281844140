"""reset() restores a fresh world, and the Cartesian controller carries a payload at the commanded speed.

A session keeps one world for practice and nine task attempts, so whatever an attempt leaves behind (a held
object, a closed gripper, a homing motion cut off, an arm pushed into a joint limit, the controller's
integral) must not change the next attempt by a single bit.
"""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest

from study.scenes import load_scene, scene_path
from study.worlds.base import GripperCommand, TaskState, WorldCommand
from study.worlds.pybullet_world import PyBulletWorld
from study.worlds.sim_arm import INTEGRAL_LIMIT
from tests.support.scripted_operator import ScriptedOperator

# The study's set-up: the protocol's 5 cm/s is also the world's speed cap (study/commands/run.py).
SPEED = 0.05


def _scene(name: str):
    return load_scene(scene_path(name))


def _scripted(world: PyBulletWorld, name: str, seed: int = 0, max_ticks: int | None = None) -> np.ndarray:
    """One scripted attempt: (ticks, 3 + 7) TCP positions and joint angles; the world is stopped after."""
    scene = _scene(name)
    obs = world.reset(scene, seed=seed)
    op = ScriptedOperator(scene)
    rows = []
    while world.status().state is TaskState.RUNNING and not op.done:
        if max_ticks is not None and len(rows) >= max_ticks:
            break
        obs = world.step(op.command(obs))
        rows.append(np.concatenate([obs.ee_position, obs.joint_positions]))
    world.stop()
    return np.array(rows)


def _wear(world: PyBulletWorld) -> None:
    """Earlier attempts of a session, each ended in a different state."""
    _scripted(world, "deceptive_grasping")  # ends with the target held
    assert world.held_object is not None
    _scripted(world, "pick_and_place", max_ticks=250)  # cut off mid-task
    scene = _scene("shelving")
    obs = world.reset(scene, seed=4)
    op = ScriptedOperator(scene)
    while world.held_object is None:
        obs = world.step(op.command(obs))
    for _ in range(150):  # a held bottle pushed up into the edge of the level gripper's workspace
        world.step(WorldCommand(velocity=np.array([0.0, 0.0, SPEED])))
    world.stop()
    world.reset(_scene("practice_teleop_grasp"), seed=9)
    world.step(WorldCommand(gripper=GripperCommand.CLOSE))  # closed on nothing
    for _ in range(20):
        world.step(WorldCommand(velocity=np.array([SPEED, -SPEED, -SPEED])))
    world.step(WorldCommand(go_home=True))  # homing cut off by the end of the attempt
    world.step(WorldCommand())
    world.render_wrist()
    world.stop()


def _attempt_state(world: PyBulletWorld) -> dict[str, object]:
    """Everything an attempt can change, Python side and physics side, as comparable values."""
    c = world.client
    skip = {"client", "_tmpdir", "_urdf", "_finalizer", "_renders", "_render_sizes", "scene", "_judge"}
    state: dict[str, object] = {}
    for key, value in vars(world).items():
        if key in skip:
            continue
        if key == "_bodies":
            value = {n: (b.uid, None if b.start_position is None else b.start_position.tolist())
                     for n, b in value.items()}
        elif key == "_rng":
            value = value.bit_generator.state
        elif key == "arm":  # the arm controller's whole state
            value = {k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in vars(value).items() if k != "client"}
        elif key == "_kinematic" and value is not None:  # the quiet ticks' state (objects' rest counts)
            value = {k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in vars(value).items()
                     if k not in ("client", "arm")}
        elif isinstance(value, np.ndarray):
            value = value.tolist()
        state[key] = value
    state["bodies"] = [
        (p.getBasePositionAndOrientation(u, physicsClientId=c), p.getBaseVelocity(u, physicsClientId=c))
        for u in range(p.getNumBodies(physicsClientId=c))
    ]
    state["joints"] = p.getJointStates(world.robot, list(range(p.getNumJoints(world.robot, physicsClientId=c))),
                                       physicsClientId=c)
    state["constraints"] = p.getNumConstraints(physicsClientId=c)
    return state


@pytest.fixture(scope="module")
def worn_world():
    w = PyBulletWorld(renderer="tiny", speed_limit_m_s=SPEED)
    _wear(w)
    yield w
    w.close()


def test_world_reset_leaves_nothing_of_earlier_attempts(worn_world):
    with PyBulletWorld(renderer="tiny", speed_limit_m_s=SPEED) as fresh:
        for name in ("shelving", "pick_and_place"):
            fresh.reset(_scene(name), seed=0)
            worn_world.reset(_scene(name), seed=0)
            a, b = _attempt_state(fresh), _attempt_state(worn_world)
            assert a.keys() == b.keys()
            for key in a:
                assert a[key] == b[key], (name, key)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["shelving", "pick_and_place"])
def test_world_scripted_attempt_identical_in_fresh_and_used_world(worn_world, name):
    with PyBulletWorld(renderer="tiny", speed_limit_m_s=SPEED) as fresh:
        expected = _scripted(fresh, name)
        assert fresh.status().state is TaskState.SUCCESS
    got = _scripted(worn_world, name)
    assert worn_world.status().state is TaskState.SUCCESS
    assert got.shape == expected.shape and np.array_equal(got, expected)


def _hold_drink(world: PyBulletWorld):
    scene = _scene("shelving")
    obs = world.reset(scene, seed=0)
    op = ScriptedOperator(scene)
    while world.held_object is None:
        obs = world.step(op.command(obs))
    for _ in range(3):
        obs = world.step(WorldCommand())
    return obs


def test_world_held_bottle_rises_at_the_commanded_speed_and_stops_at_the_workspace_edge(worn_world):
    world = worn_world
    obs = _hold_drink(world)
    assert world.held_object == "drink_a"
    up = np.array([0.0, 0.0, SPEED])
    for _ in range(5):  # into the motion
        obs = world.step(WorldCommand(velocity=up))
    start, t0 = obs.ee_position, obs.time
    for _ in range(20):
        obs = world.step(WorldCommand(velocity=up))
    v = (obs.ee_position - start) / (obs.time - t0)
    assert np.linalg.norm(v - up) < 0.1 * SPEED, v  # carried at 5 cm/s, no sideways drift
    # On up to where the level gripper can reach (a joint at its limit), then 15 s more of +z: it stops there.
    for _ in range(60):
        obs = world.step(WorldCommand(velocity=up))
    top = obs.ee_position
    lowest, far = top[2], 0.0
    for _ in range(150):
        obs = world.step(WorldCommand(velocity=up))
        lowest = min(lowest, obs.ee_position[2])
        far = max(far, float(np.linalg.norm(obs.ee_position[:2] - top[:2])))
    assert top[2] > 0.45
    assert lowest > top[2] - 0.01 and far < 0.01, (top, lowest, far)  # it sank 17 cm and slid before
    assert world.held_object == "drink_a"
    assert np.linalg.norm(world.arm._integral) <= INTEGRAL_LIMIT + 1e-12
    # Nothing wound up: the arm answers a reversal at once and at the commanded speed.
    at = obs.ee_position
    for _ in range(3):
        obs = world.step(WorldCommand(velocity=-up))
    assert at[2] - obs.ee_position[2] > 0.6 * 3 * world.dt * SPEED
    start, t0 = obs.ee_position, obs.time
    for _ in range(20):
        obs = world.step(WorldCommand(velocity=-up))
    v = (obs.ee_position - start) / (obs.time - t0)
    assert np.linalg.norm(v + up) < 0.1 * SPEED, v


def test_world_held_bottle_holds_still_when_let_go(worn_world):
    world = worn_world
    obs = _hold_drink(world)
    for _ in range(10):
        obs = world.step(WorldCommand(velocity=np.array([0.0, 0.0, SPEED])))
    world.stop()
    here = obs.ee_position
    for _ in range(100):  # 10 s with no input
        obs = world.step(WorldCommand())
    assert np.linalg.norm(obs.ee_position - here) < 3e-3
