"""Whether a scene can exist: the one check of a scene's geometry and physics, after its file is read.

``study.scenes.load_scene_text`` reads each key and its own bounds; this module checks the scene as a whole,
so that a scene no attempt could succeed in is refused at ``init`` (and in every sweep cell, whose shifted
scenes go through the same loader) rather than failing every attempt within seconds:

* sizes and masses a table-top task can have (``OBJECT_SIZE_M``, ``OBJECT_MASS_KG``, ``FIXTURE_SIZE_M``,
  ``TABLE_SIZE_M``): a 1 cm table, a 100 m fixture or 1e30 kg are mistakes of units or typing;
* every object and fixture stands on the table top (footprint inside the table's rectangle), the fixtures
  inside the workspace;
* no two footprints overlap: an object standing inside a pedestal, two objects at one spot, two fixtures in
  one another; nor does the roommate put an object into a fixture;
* each object is targeted once, and a complete or inaccurate SAG oracle lists at least one position.

Footprints are the objects' and fixtures' outlines on the table (x-y, metres, base frame): a box's rectangle
turned by its yaw, a cylinder's circle (as a 32-gon). Two footprints overlap when they share more than
``OVERLAP_TOLERANCE_M`` (touching is allowed).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from study.errors import ConfigError

if TYPE_CHECKING:
    from study.scenes import Scene, SceneObject

OBJECT_SIZE_M = (0.005, 0.5)  # each side of an object: the gripper's 0.085 m opening caps the footprint too
OBJECT_MASS_KG = (0.001, 4.0)  # the Gen3's payload is 4 kg
FIXTURE_SIZE_M = (0.01, 2.0)
TABLE_SIZE_M = (0.2, 10.0)
OVERLAP_TOLERANCE_M = 0.001
_CIRCLE_SIDES = 32


def _rectangle(centre: np.ndarray, size: np.ndarray, yaw: float = 0.0) -> np.ndarray:
    """(4, 2) corners of a ``size`` (sx, sy) rectangle at ``centre`` turned by ``yaw`` rad."""
    hx, hy = float(size[0]) / 2.0, float(size[1]) / 2.0
    corners = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    c, s = math.cos(yaw), math.sin(yaw)
    turned: np.ndarray = corners @ np.array([[c, s], [-s, c]]) + np.asarray(centre[:2], dtype=float)
    return turned


def _circle(centre: np.ndarray, diameter: float) -> np.ndarray:
    angles = np.linspace(0.0, 2.0 * math.pi, _CIRCLE_SIDES, endpoint=False)
    return np.asarray(centre[:2], dtype=float) + (diameter / 2.0) * np.stack([np.cos(angles), np.sin(angles)], 1)


def object_footprint(obj: SceneObject, position: np.ndarray | None = None) -> np.ndarray:
    """(N, 2) m: the outline of ``obj`` standing at ``position`` (default: its start) on the table."""
    at = obj.position if position is None else np.asarray(position)
    return _circle(at, float(obj.size[0])) if obj.kind != "box" else _rectangle(at, obj.size, obj.yaw)


def penetration(a: np.ndarray, b: np.ndarray) -> float:
    """How deep two convex outlines (N, 2) overlap, in metres (0 when apart or touching): the smallest
    overlap of their projections on the edge normals of either (the separating axis theorem)."""
    depth = math.inf
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.stack([-edges[:, 1], edges[:, 0]], 1)
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        pa, pb = a @ normals.T, b @ normals.T
        overlap = np.minimum(pa.max(0), pb.max(0)) - np.maximum(pa.min(0), pb.min(0))
        depth = min(depth, float(overlap.min()))
        if depth <= 0.0:
            return 0.0
    return depth


def _outside(outline: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """How far (m) ``outline`` reaches beyond the rectangle lo..hi (x-y); 0 when inside."""
    return float(max(0.0, (lo[:2] - outline.min(0)).max(), (outline.max(0) - hi[:2]).max()))


def _sizes(file: str, key: str, size: np.ndarray, bounds: tuple[float, float], what: str) -> None:
    low, high = bounds
    if np.any(size < low) or np.any(size > high):
        raise ConfigError(file, key, f"each side of {what} from {low:g} to {high:g} m", size.tolist())


def check_geometry(scene: Scene) -> None:
    """Refuse (ConfigError naming the file and the dotted key) a scene that cannot exist (module docstring)."""
    file = scene.source or scene.name
    table = scene.table
    _sizes(file, "table.size", table.size, TABLE_SIZE_M, "the table")
    table_lo, table_hi = table.centre - table.size / 2.0, table.centre + table.size / 2.0
    outlines: list[tuple[str, str, np.ndarray]] = []  # (key, what, outline) of everything standing at the start
    fixtures = []
    for i, f in enumerate(scene.fixtures):
        key = f"fixtures[{i}]"
        _sizes(file, f"{key}.size", f.size, FIXTURE_SIZE_M, "a fixture")
        outline = _rectangle(f.position, f.size)
        if _outside(outline, scene.workspace_min, scene.workspace_max) > 0.0:
            raise ConfigError(file, f"{key}.position", "a fixture inside the workspace "
                              f"{scene.workspace_min[:2].tolist()}..{scene.workspace_max[:2].tolist()} (x-y)",
                              f.position.tolist())
        fixtures.append((key, f"fixture {f.name}", outline))
    for i, o in enumerate(scene.objects):
        key = f"objects[{i}]"
        _sizes(file, f"{key}.size", o.size, OBJECT_SIZE_M, "an object")
        low, high = OBJECT_MASS_KG
        if not low <= o.mass <= high:
            raise ConfigError(file, f"{key}.mass", f"a mass from {low:g} to {high:g} kg (the arm's payload)", o.mass)
        if o.present:
            outlines.append((key, f"object {o.name}", object_footprint(o)))
    for key, what, outline in [*fixtures, *outlines]:
        off = _outside(outline, table_lo, table_hi)
        if off > OVERLAP_TOLERANCE_M:
            raise ConfigError(file, f"{key}.position", f"{what} standing on the table "
                              f"({table_lo.tolist()}..{table_hi.tolist()}), not {off:.3f} m beyond its edge")
    standing = [*fixtures, *outlines]
    for n, (key, what, outline) in enumerate(standing):
        for other_key, other, other_outline in standing[n + 1:]:
            depth = penetration(outline, other_outline)
            if depth > OVERLAP_TOLERANCE_M:
                raise ConfigError(file, f"{other_key}.position", f"{other} clear of {what} ({key}), not "
                                  f"{depth:.3f} m inside it")
    for k, event in enumerate(scene.roommate):
        outline = object_footprint(scene.object(event.object), event.position)
        for key, what, fixture_outline in fixtures:
            depth = penetration(outline, fixture_outline)
            if depth > OVERLAP_TOLERANCE_M:
                raise ConfigError(file, f"roommate[{k}].position", f"a free spot on the table for {event.object}, "
                                  f"clear of {what} ({key}), not {depth:.3f} m inside it", event.position.tolist())
        if _outside(outline, table_lo, table_hi) > OVERLAP_TOLERANCE_M:
            raise ConfigError(file, f"roommate[{k}].position", f"a spot on the table for {event.object}",
                              event.position.tolist())
    seen: dict[str, int] = {}
    for i, t in enumerate(scene.targets):
        if t.object in seen:
            raise ConfigError(file, f"targets[{i}].object", f"each object targeted once ({t.object} is already "
                              f"targets[{seen[t.object]}])", t.object)
        seen[t.object] = i
    if scene.oracle.kind in ("complete", "inaccurate") and len(scene.oracle.positions) == 0:
        raise ConfigError(file, "oracle.positions", f"at least one position for a {scene.oracle.kind} oracle (SAG's "
                          "goals: where the objects are)", [])
