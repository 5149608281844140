"""The scene builder of the PyBullet world: the lab room, the table, the fixtures and the objects.

Everything static is a box: the room (floor and four walls, as a real lab has, so that the forward wrist
view's background reads as far surfaces with valid depth instead of empty sky), the table top and the
fixtures (pedestals, the shelf cabinet). Objects are boxes or upright cylinders with the scene's mass and
friction. Frames: the robot's base frame (x forward, y left, z up), metres.

The room's walls stand beyond the perception crops of the shipped scenes (x <= 1.0 m) and the floor below
the table, so the crop keeps them out of VOSA's point cloud.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from study.scenes import Fixture, Scene, SceneObject
from study.worlds.sim_render import p

# The room, relative to the table top (m): the floor 0.75 m below it, walls 1.9 m in front of the robot's
# base, 0.9 m behind it and 1.7 m / 1.5 m to its left / right, 2.2 m high. The wrist camera at the sensing
# pose sees the front wall about 1.7 m away, within the D435i's 3 m of valid depth.
ROOM_FLOOR_BELOW_TABLE_M = 0.75
ROOM_FRONT_X_M = 1.9
ROOM_BACK_X_M = -0.9
ROOM_LEFT_Y_M = 1.7
ROOM_RIGHT_Y_M = -1.5
ROOM_HEIGHT_M = 2.2
WALL_THICKNESS_M = 0.05
WALL_COLOUR = np.array([0.86, 0.86, 0.82])
FLOOR_COLOUR = np.array([0.42, 0.42, 0.45])
TABLE_THICKNESS_M = 0.04


@dataclass
class BuiltScene:
    """Body ids of the static parts: the table, each fixture by name, the room's floor and walls."""

    table: int
    fixtures: dict[str, int] = field(default_factory=dict)
    room: list[int] = field(default_factory=list)


def static_box(client: int, size: np.ndarray, centre: np.ndarray, colour: np.ndarray) -> int:
    """A fixed box of ``size`` (3,) m centred at ``centre`` (3,) m, base frame; its body id."""
    half = (np.asarray(size, dtype=float) / 2.0).tolist()
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=client)
    vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=[*np.asarray(colour).tolist(), 1.0],
                              physicsClientId=client)
    return int(p.createMultiBody(0.0, col, vis, basePosition=np.asarray(centre, dtype=float).tolist(),
                                 physicsClientId=client))


def _room(client: int, table_height: float) -> list[int]:
    floor_z = table_height - ROOM_FLOOR_BELOW_TABLE_M
    t = WALL_THICKNESS_M
    cx, cy = (ROOM_FRONT_X_M + ROOM_BACK_X_M) / 2.0, (ROOM_LEFT_Y_M + ROOM_RIGHT_Y_M) / 2.0
    sx, sy = ROOM_FRONT_X_M - ROOM_BACK_X_M, ROOM_LEFT_Y_M - ROOM_RIGHT_Y_M
    wall_z = floor_z + ROOM_HEIGHT_M / 2.0
    parts = [
        (np.array([sx, sy, t]), np.array([cx, cy, floor_z - t / 2.0]), FLOOR_COLOUR),
        (np.array([t, sy, ROOM_HEIGHT_M]), np.array([ROOM_FRONT_X_M + t / 2.0, cy, wall_z]), WALL_COLOUR),
        (np.array([t, sy, ROOM_HEIGHT_M]), np.array([ROOM_BACK_X_M - t / 2.0, cy, wall_z]), WALL_COLOUR),
        (np.array([sx, t, ROOM_HEIGHT_M]), np.array([cx, ROOM_LEFT_Y_M + t / 2.0, wall_z]), WALL_COLOUR),
        (np.array([sx, t, ROOM_HEIGHT_M]), np.array([cx, ROOM_RIGHT_Y_M - t / 2.0, wall_z]), WALL_COLOUR),
    ]
    return [static_box(client, size, centre, colour) for size, centre, colour in parts]


def _fixture(client: int, f: Fixture, table_height: float) -> int:
    centre = np.array([f.position[0], f.position[1], table_height + f.size[2] / 2.0])
    return static_box(client, f.size, centre, f.colour)


def build_static(client: int, scene: Scene) -> BuiltScene:
    """Create the room, the table and the scene's fixtures in ``client``'s (empty) physics world."""
    th = scene.table.height
    table_size = np.array([scene.table.size[0], scene.table.size[1], TABLE_THICKNESS_M])
    table_centre = np.array([scene.table.centre[0], scene.table.centre[1], th - TABLE_THICKNESS_M / 2.0])
    table = static_box(client, table_size, table_centre, scene.table.colour)
    fixtures = {f.name: _fixture(client, f, th) for f in scene.fixtures}
    return BuiltScene(table, fixtures, _room(client, th))


def spawn_object(client: int, spec: SceneObject, xy: np.ndarray, table_height: float) -> int:
    """Stand ``spec`` upright on the table with its footprint centred at ``xy`` (2,) m; its body id."""
    sx, sy, sz = spec.size.tolist()
    rgba = [*spec.colour.tolist(), 1]
    if spec.kind == "box":
        half = [sx / 2, sy / 2, sz / 2]
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=client)
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=rgba, physicsClientId=client)
    else:
        col = p.createCollisionShape(p.GEOM_CYLINDER, radius=sx / 2, height=sz, physicsClientId=client)
        vis = p.createVisualShape(p.GEOM_CYLINDER, radius=sx / 2, length=sz, rgbaColor=rgba, physicsClientId=client)
    pos = [float(xy[0]), float(xy[1]), table_height + sz / 2.0 + 1e-4]
    orn = p.getQuaternionFromEuler([0.0, 0.0, spec.yaw])
    uid = p.createMultiBody(spec.mass, col, vis, basePosition=pos, baseOrientation=orn, physicsClientId=client)
    p.changeDynamics(uid, -1, lateralFriction=spec.friction, rollingFriction=0.0005, spinningFriction=0.001,
                     physicsClientId=client)
    return int(uid)
