"""A study scene as a ray-cast table scene (``vosa.synthetic``): perception tests and benchmarks on the
scenes' own objects without PyBullet."""

from __future__ import annotations

import numpy as np

from study.scenes import Scene
from vosa.synthetic import Box, Cylinder, TableScene


def synthetic_scene(scene: Scene, with_fixtures: bool = False, **table: float) -> tuple[TableScene, np.ndarray]:
    """The scene's present objects (and, ``with_fixtures``, its fixtures as boxes) as ray-cast shapes, and the
    objects' centres (K, 3), metres in the base frame. ``table``: further ``TableScene`` fields (``wall_x``)."""
    shapes: list[Box | Cylinder] = []
    centres = []
    table_h = float(scene.table.height)
    for obj in scene.objects:
        if not obj.present:
            continue
        xy = (float(obj.position[0]), float(obj.position[1]))
        size = np.asarray(obj.size, dtype=float)
        if obj.kind == "box":
            shapes.append(Box(xy, (float(size[0]), float(size[1]), float(size[2])), float(obj.yaw)))
        else:
            shapes.append(Cylinder(xy, float(size[0]) / 2, float(size[2])))
        centres.append((xy[0], xy[1], table_h + float(size[2]) / 2))
    if with_fixtures:
        for fixture in scene.fixtures:
            size = np.asarray(fixture.size, dtype=float)
            shapes.append(Box((float(fixture.position[0]), float(fixture.position[1])),
                              (float(size[0]), float(size[1]), float(size[2])), color=(200, 160, 110)))
    return TableScene(objects=tuple(shapes), table_height=table_h, **table), np.array(centres)
